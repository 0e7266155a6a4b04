"""``robosmc run SCENARIO.toml``: one scenario, its metrics, figures and a short report.

Writes into the output folder (atomically: on failure nothing is written):

- ``metrics.json``: every metric of :func:`robosmc.metrics.summary` per joint, and the
  scenario as a dict;
- ``metrics.csv``: one row per joint;
- ``scenario.toml``: the complete scenario, defaults filled in, so the run can be
  repeated with ``robosmc run scenario.toml``;
- ``tracking.png``, ``errors.png``, ``torque.png`` (and ``estimate.png`` for a law that
  estimates the disturbance), from :func:`robosmc.plots.plot_run`;
- ``report.md``: the metrics table and the figures.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc.config import dump_toml, load_scenario
from robosmc.metrics import TABLE_METRICS, summary
from robosmc.sim.simulate import simulate

UNITS = {
    "rms": "rad",
    "l2": "rad",
    "iae": "rad s",
    "itae": "rad s²",
    "iae_sum": "rad",
    "itae_sum": "rad",
    "tau_rms": "N m",
    "tau_max": "N m",
    "chattering": "N m",
    "d_hat_error_rms": "rad/s²",
}


def _num(x: float | None) -> str:
    return "" if x is None else repr(x)


def _short(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.5g}"


def _columns(metrics: dict[str, list[float | None]]) -> list[str]:
    return [k for k in (*TABLE_METRICS, "d_hat_error_rms") if k in metrics]


def _csv_text(controller: str, metrics: dict[str, list[float | None]]) -> str:
    cols = _columns(metrics)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["controller", "joint", *cols])
    for j in range(len(metrics["rms"])):
        writer.writerow([controller, j + 1, *(_num(metrics[k][j]) for k in cols)])
    return buf.getvalue()


def _terminal_table(name: str, controller: str, metrics: dict[str, list[float | None]]) -> str:
    cols = _columns(metrics)
    head = f"{'metric':<16} {'unit':<7}" + "".join(
        f" {'joint ' + str(j + 1):>12}" for j in range(len(metrics["rms"]))
    )
    lines = [f"{name} ({controller})", head, "-" * len(head)]
    for k in cols:
        lines.append(f"{k:<16} {UNITS[k]:<7}" + "".join(f" {_short(v):>12}" for v in metrics[k]))
    return "\n".join(lines) + "\n"


def _report(scenario, metrics: dict[str, list[float | None]], figures: list[str]) -> str:
    sim = scenario.sim
    cols = _columns(metrics)
    n = len(metrics["rms"])
    md = [
        f"# robosmc run — {scenario.name}",
        "",
        f"Law `{scenario.controller.name}`, robot model `{scenario.robot.model}`, "
        f"q(0) = {tuple(scenario.initial.q0)}, dq(0) = {tuple(scenario.initial.dq0)}, "
        f"T = {sim.t_final:g} s, dt = {sim.dt:g} s ({sim.n_steps + 1} samples). "
        "The complete scenario is in `scenario.toml` (`robosmc run scenario.toml` repeats "
        "this run); the numbers are in `metrics.json` and `metrics.csv`.",
        "",
        "| metric | unit | " + " | ".join(f"joint {j + 1}" for j in range(n)) + " |",
        "|---|---|" + "---|" * n,
    ]
    for k in cols:
        md.append(f"| {k} | {UNITS[k]} | " + " | ".join(_short(v) for v in metrics[k]) + " |")
    md += [
        "",
        "iae_sum / itae_sum are sums over samples without dt (the paper's convention); "
        f"chattering is the total variation of τ at dt = {sim.dt:g} s.",
        "",
    ]
    for name in figures:
        md += [f"![{name}]({name})", ""]
    return "\n".join(md)


def run_scenario_file(
    path: str | Path, out: str | Path, *, progress: bool = True
) -> dict[str, Any]:
    """Run one scenario TOML file and write its metrics, figures and report into ``out``.

    Parameters
    ----------
    path : str or Path
        Scenario file (see ``robosmc/experiments/paper.toml`` for every field).
    out : str or Path
        Output folder; created if needed. Files of the same name are replaced, all at
        once at the end.
    progress : bool
        A line on stderr when the run starts and ends. The metrics table goes to stdout
        either way.

    Returns
    -------
    dict
        ``scenario`` (the Scenario), ``metrics`` (metric → per-joint list), ``seconds``
        (simulation wall time) and ``paths`` (the written files, by name).

    Raises
    ------
    ConfigError
        For a missing, unparsable or invalid file — before anything is written.
    SimulationDiverged
        If the run diverges (its message names the controller, the time and the state);
        nothing is written.
    """
    scenario = load_scenario(path)
    sim = scenario.sim
    if progress:
        print(
            f"robosmc run: {scenario.name} — {scenario.controller.name}, "
            f"T = {sim.t_final:g} s, dt = {sim.dt:g} s",
            file=sys.stderr,
            flush=True,
        )
    tic = time.perf_counter()
    result = simulate(scenario)
    seconds = time.perf_counter() - tic
    # A metric with nothing to score (d_hat_error_rms before 1 s) is NaN: None in the files.
    metrics = {
        k: [float(x) if math.isfinite(x) else None for x in np.asarray(v, dtype=float)]
        for k, v in summary(result).items()
    }

    from robosmc import __version__
    from robosmc.plots import plot_run, save_figure

    with atomic_output_dir(out) as stage:
        figure_files = []
        for name, fig in plot_run(result).items():
            save_figure(fig, stage / f"{name}.png")
            figure_files.append(f"{name}.png")
        data = {
            "package": "robosmc",
            "version": __version__,
            "command": "robosmc run",
            "controller": scenario.controller.name,
            "n_samples": int(result.t.shape[0]),
            "units": {k: UNITS[k] for k in metrics},
            "metrics": metrics,
            "joints": {
                str(j + 1): {k: v[j] for k, v in metrics.items()}
                for j in range(len(metrics["rms"]))
            },
            "scenario": scenario.to_dict(),
        }
        (stage / "metrics.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        (stage / "metrics.csv").write_text(
            _csv_text(scenario.controller.name, metrics), encoding="utf-8"
        )
        (stage / "scenario.toml").write_text(dump_toml(scenario.to_dict()), encoding="utf-8")
        (stage / "report.md").write_text(
            _report(scenario, metrics, figure_files), encoding="utf-8"
        )
        written = ["metrics.json", "metrics.csv", "scenario.toml", "report.md", *figure_files]
    out = Path(out)
    if progress:
        print(f"done in {seconds:.2f} s; wrote {out}", file=sys.stderr, flush=True)
    print(_terminal_table(scenario.name, scenario.controller.name, metrics), end="", flush=True)
    return {
        "scenario": scenario,
        "metrics": metrics,
        "seconds": seconds,
        "paths": {name: out / name for name in written},
    }

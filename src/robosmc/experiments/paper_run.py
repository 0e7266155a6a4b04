"""``robosmc paper``: the paper's experiment end to end (SPEC §6).

Four laws × two starts on the physical two-link model (Table 1 masses true vs nominal,
eq. 18 disturbance, eq. 19 trajectory), then:

- ``table2.csv``: one row per start, law and joint, :data:`CSV_COLUMNS` exactly;
- ``metrics.json``: the same numbers nested start → law → joint → metric, the disturbance
  estimate's error, the dt-refinement check, the ``paper_literal`` side runs, the computed
  verdicts on the paper's claims and the full configuration of every run;
- ``fig2.png`` … ``fig9.png``: the paper's figures from the figures' start q(0) = (1.0, 1.5);
- ``report.md``: our Table 2 beside the paper's, the figures, the refinement check, and
  plain statements, computed from the numbers, of where we agree with the paper and where
  we do not.

The paper's printed numbers, the verdicts on its claims and the report's text live in
:mod:`robosmc.experiments.paper_report`; this module plans and runs the experiment and
writes its files. Everything is written through :func:`robosmc._io.atomic_output_dir`: a
failure leaves nothing half-written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc.config import Scenario, with_overrides
from robosmc.errors import SimulationDiverged
from robosmc.experiments.paper import (
    FIGURE_START,
    PAPER_CONTROLLERS,
    PAPER_STARTS,
    TABLE_START,
    paper_scenario,
)
from robosmc.experiments.paper_report import (
    PAPER_DT,
    PAPER_T_FINAL,
    PAPER_TABLE2,
    claims,
    estimate_quality,
    render_report,
    start_key,
)
from robosmc.metrics import ESTIMATE_SETTLE_TIME, TABLE_METRICS, summary
from robosmc.sim.simulate import simulate

CSV_COLUMNS: tuple[str, ...] = ("q0_1", "q0_2", "controller", "joint", *TABLE_METRICS)
FIGURE_NAMES = tuple(f"fig{k}" for k in range(2, 10))


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class _Job:
    """One planned run: what it is for and its complete scenario."""

    group: str  # "main", "refine" or "literal"
    q0: tuple[float, float]
    controller: str
    scenario: Scenario


def _plan(t_final: float, dt: float, refine: bool, refine_dt: float) -> list[_Job]:
    """Every scenario of the experiment, built (and so validated) before anything runs."""
    timing = {"sim.t_final": float(t_final), "sim.dt": float(dt)}
    jobs = [
        _Job("main", q0, c, with_overrides(paper_scenario(c, q0), timing))
        for q0 in PAPER_STARTS
        for c in PAPER_CONTROLLERS
    ]
    if refine:
        fine = {"sim.t_final": float(t_final), "sim.dt": float(refine_dt)}
        jobs += [
            _Job("refine", FIGURE_START, c, with_overrides(paper_scenario(c, FIGURE_START), fine))
            for c in PAPER_CONTROLLERS
        ]
    jobs += [
        _Job(
            "literal",
            FIGURE_START,
            c,
            with_overrides(paper_scenario(c, FIGURE_START, model="paper_literal"), timing),
        )
        for c in PAPER_CONTROLLERS
    ]
    return jobs


class _Progress:
    """One line per run on stderr, with its elapsed time."""

    def __init__(self, total: int, enabled: bool):
        self.total = total
        self.enabled = enabled
        self.done = 0

    def say(self, text: str) -> None:
        if self.enabled:
            print(text, file=sys.stderr, flush=True)

    def run(self, job: _Job, seconds: float, note: str = "") -> None:
        self.done += 1
        sim = job.scenario.sim
        self.say(
            f"[{self.done:>2}/{self.total}] {job.controller:<6} {start_key(job.q0):<15} "
            f"{job.scenario.robot.model:<13} dt={sim.dt:<7g} {seconds:6.2f} s{note}"
        )


def _plain(m: Mapping[str, np.ndarray]) -> dict[str, list[float | None]]:
    """Metric arrays as lists of floats; a non-finite value (nothing scored) becomes None."""
    return {
        k: [float(x) if math.isfinite(x) else None for x in np.asarray(v, dtype=float)]
        for k, v in m.items()
    }


def _per_joint(m: Mapping[str, list[float]]) -> dict[str, dict[str, float]]:
    n = len(next(iter(m.values())))
    return {str(j + 1): {k: v[j] for k, v in m.items()} for j in range(n)}


# --------------------------------------------------------------------------- writing


def _csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        writer.writerow(
            [row[c] if isinstance(row[c], str | int) else repr(row[c]) for c in CSV_COLUMNS]
        )
    return buf.getvalue()


def _terminal_table(rows: list[dict[str, Any]], t_final: float, dt: float) -> str:
    head = (
        f"{'q(0)':<12} {'law':<7} {'j':>1} {'RMS[rad]':>10} {'L2':>10} {'IAE(Σ)':>10} "
        f"{'ITAE(Σ)':>10} {'IAE∫[rad s]':>11} {'τ_RMS[Nm]':>10} {'τ_max[Nm]':>10} {'TV[Nm]':>10}"
    )
    lines = [
        f"Table 2 — physical model, T = {t_final:g} s, dt = {dt:g} s "
        "(IAE/ITAE(Σ): the paper's sums without dt)",
        head,
        "-" * len(head),
    ]
    for r in rows:
        lines.append(
            f"{'(' + repr(r['q0_1']) + ', ' + repr(r['q0_2']) + ')':<12} "
            f"{r['controller']:<7} {r['joint']:>1} {r['rms']:>10.4g} {r['l2']:>10.4g} "
            f"{r['iae_sum']:>10.4g} {r['itae_sum']:>10.4g} {r['iae']:>11.4g} "
            f"{r['tau_rms']:>10.4g} {r['tau_max']:>10.4g} {r['chattering']:>10.4g}"
        )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- entry point


def run_paper(
    out: str | Path,
    *,
    t_final: float = PAPER_T_FINAL,
    dt: float = PAPER_DT,
    refine: bool = True,
    refine_dt: float = 1e-5,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the paper's experiment and write its table, figures, metrics and report.

    Parameters
    ----------
    out : str or Path
        Output folder; created if needed. Files of the same name are replaced, all at
        the end; on failure nothing is written.
    t_final : float
        Horizon T [s] of every run (paper: 20).
    dt : float
        Step [s] of the main runs (paper: 1e-4).
    refine : bool
        Also rerun the four laws from the figures' start at ``refine_dt`` and report the
        change of the RMS errors (the dt-refinement check).
    refine_dt : float
        Step [s] of the refinement runs.
    progress : bool
        One line per run (with its elapsed time) on stderr. The table goes to stdout
        either way.

    Returns
    -------
    dict
        ``metrics`` (start key → law → joint → metric), ``rows`` (the CSV rows),
        ``estimate``, ``refinement``, ``paper_literal``, ``claims``, ``timing_s`` and
        ``paths`` (the written files, by name).

    Raises
    ------
    ConfigError
        For a bad ``t_final``, ``dt`` or ``refine_dt``, before anything runs.
    SimulationDiverged
        If one of the main or refinement runs diverges (a ``paper_literal`` run that
        diverges is reported, not raised).
    """
    t0 = time.perf_counter()
    jobs = _plan(t_final, dt, refine, refine_dt)
    log = _Progress(len(jobs), progress)
    log.say(
        f"robosmc paper: {len(jobs)} runs, T = {t_final:g} s, dt = {dt:g} s"
        + (f", refinement at dt = {refine_dt:g} s" if refine else ", no refinement")
    )

    metrics: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    scenarios: dict[str, dict[str, dict[str, Any]]] = {}
    estimate: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    figure_results = []
    refinement: dict[str, Any] | None = None
    literal: dict[str, Any] = {"q0": list(FIGURE_START), "dt": dt, "controllers": {}}
    literal_scenarios: dict[str, Any] = {}
    run_seconds = 0.0

    for job in jobs:
        tic = time.perf_counter()
        key = start_key(job.q0)
        if job.group == "literal":
            literal_scenarios[job.controller] = job.scenario.to_dict()
            try:
                result = simulate(job.scenario)
            except SimulationDiverged as exc:
                literal["controllers"][job.controller] = {"diverged": str(exc)}
                run_seconds += time.perf_counter() - tic
                log.run(job, time.perf_counter() - tic, "  (diverged)")
                continue
            literal["controllers"][job.controller] = {"rms": _plain(summary(result))["rms"]}
            del result
        else:
            result = simulate(job.scenario)
            m = _plain(summary(result))
            if job.group == "main":
                metrics.setdefault(key, {})[job.controller] = _per_joint(m)
                scenarios.setdefault(key, {})[job.controller] = job.scenario.to_dict()
                if result.d_hat is not None:
                    estimate[key] = estimate_quality(result, m.get("d_hat_error_rms", [None]))
                for j in range(result.q.shape[1]):
                    rows.append(
                        {
                            "q0_1": float(job.q0[0]),
                            "q0_2": float(job.q0[1]),
                            "controller": job.controller,
                            "joint": j + 1,
                            **{k: m[k][j] for k in TABLE_METRICS},
                        }
                    )
                if job.q0 == FIGURE_START:
                    figure_results.append(result)
            else:  # refine
                if refinement is None:
                    refinement = {
                        "q0": list(FIGURE_START),
                        "dt": dt,
                        "refine_dt": refine_dt,
                        "controllers": {},
                        "scenarios": {},
                    }
                coarse = metrics[start_key(FIGURE_START)][job.controller]
                n = result.q.shape[1]
                refinement["controllers"][job.controller] = {
                    name: {
                        "dt": [coarse[str(j + 1)][name] for j in range(n)],
                        "refine_dt": m[name],
                    }
                    for name in ("rms", "tau_max", "chattering")
                }
                if "d_hat_error_rms" in m:
                    refinement["controllers"][job.controller]["d_hat_error_rms"] = {
                        "dt": [coarse[str(j + 1)]["d_hat_error_rms"] for j in range(n)],
                        "refine_dt": m["d_hat_error_rms"],
                    }
                refinement["scenarios"][job.controller] = job.scenario.to_dict()
            del result
        seconds = time.perf_counter() - tic
        run_seconds += seconds
        log.run(job, seconds)

    if refinement is not None:
        refinement["max_rms_change"] = (
            max(
                abs(b / a - 1.0)
                for r in refinement["controllers"].values()
                for a, b in zip(r["rms"]["dt"], r["rms"]["refine_dt"], strict=True)
                if a > 0
            )
            if refinement["controllers"]
            else 0.0
        )
    literal["scenarios"] = literal_scenarios
    n_samples = round(t_final / dt) + 1
    verdicts = claims(metrics, estimate, refinement, n_samples, dt, t_final)

    from robosmc import __version__
    from robosmc.plots import paper_figures, save_figure

    data: dict[str, Any] = {
        "package": "robosmc",
        "version": __version__,
        "command": "robosmc paper",
        "t_final": t_final,
        "dt": dt,
        "n_samples": n_samples,
        "model": "physical",
        "starts": {"figures": list(FIGURE_START), "table_caption": list(TABLE_START)},
        "metrics_units": {
            "rms": "rad",
            "l2": "rad",
            "iae": "rad s",
            "itae": "rad s^2",
            "iae_sum": "rad (sum over samples, no dt)",
            "itae_sum": "rad (sum of k |e_k|, no dt)",
            "tau_rms": "N m",
            "tau_max": "N m",
            "chattering": f"N m (total variation at dt = {dt:g} s)",
            "d_hat_error_rms": f"rad/s^2 (after {ESTIMATE_SETTLE_TIME:g} s)",
        },
        "metrics": metrics,
        "estimate": estimate,
        "refinement": refinement,
        "paper_literal": literal,
        "paper_table2": {
            "caption_q0": list(TABLE_START),
            "note": "IAE/ITAE as printed are sums without dt: compare with iae_sum/itae_sum",
            "values": {c: {str(j): v for j, v in t.items()} for c, t in PAPER_TABLE2.items()},
        },
        "claims": verdicts,
        "scenarios": scenarios,
    }

    tic = time.perf_counter()
    with atomic_output_dir(out) as stage:
        figures = paper_figures(figure_results)
        figure_files = []
        for name, fig in figures.items():
            save_figure(fig, stage / f"{name}.png")
            figure_files.append(f"{name}.png")
        del figures, figure_results
        figure_seconds = time.perf_counter() - tic
        data["timing_s"] = {
            "simulation": run_seconds,
            "figures": figure_seconds,
        }
        (stage / "table2.csv").write_text(_csv_text(rows), encoding="utf-8")
        (stage / "metrics.json").write_text(
            json.dumps(data, indent=1, allow_nan=True) + "\n", encoding="utf-8"
        )
        (stage / "report.md").write_text(render_report(data, figure_files), encoding="utf-8")
        written = ["table2.csv", "metrics.json", "report.md", *figure_files]
    out = Path(out)
    total = time.perf_counter() - t0
    log.say(
        f"figures: {len(figure_files)} PNGs in {figure_seconds:.2f} s; wrote {out} in "
        f"{total:.2f} s"
    )
    print(_terminal_table(rows, t_final, dt), end="", flush=True)
    return {
        "metrics": metrics,
        "rows": rows,
        "estimate": estimate,
        "refinement": refinement,
        "paper_literal": literal,
        "claims": verdicts,
        "timing_s": {**data["timing_s"], "total": total},
        "out": out,
        "paths": {name: out / name for name in written},
    }

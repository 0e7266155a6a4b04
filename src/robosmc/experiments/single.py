"""``robosmc run SCENARIO.toml``: one scenario, its metrics, figures and a short report.

A scenario file may also hold ``[compare.<law>]`` gain tables: the scenario then runs under
each of those laws (e.g. ``examples/panda.toml``: the four laws on the Franka Panda), and
every output covers every law.

Writes into the output folder (atomically: on failure nothing is written):

- ``metrics.json``: every metric of :func:`robosmc.metrics.summary` per joint, and the
  scenario as a dict;
- ``metrics.csv``: one row per law and joint;
- ``scenario.toml``: the complete scenario, defaults filled in, so the run can be
  repeated with ``robosmc run scenario.toml``;
- ``tracking.png``, ``errors.png``, ``torque.png`` (and ``estimate.png`` for a law that
  estimates the disturbance), from :func:`robosmc.plots.plot_run`;
- ``animation.gif`` (with ``animate``, ``--animate``): every law's arm following the
  reference, from :func:`robosmc.animate.animate_run`;
- ``report.md``: the metrics table and the figures (and the animation).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc._version import package_version
from robosmc.animate import (
    AnimationOptions,
    animate_run,
    record_rerun,
    report_lines,
    require_rerun,
)
from robosmc.config import dump_toml, load_run_file, with_controller
from robosmc.metrics import ALL_METRICS, ESTIMATE_SETTLE_TIME, UNITS, summary
from robosmc.outdir import (
    check_before,
    check_output_file,
    input_job,
    scenario_inputs,
    temp_file,
)
from robosmc.progress import Progress
from robosmc.robots.build import robot_dof
from robosmc.sim.simulate import simulate
from robosmc.tables import Column, Table

__all__ = ["UNITS", "run_scenario_file"]

DIGITS = 5  # significant digits of the report's and the terminal's numbers
RERUN_MAGIC = b"RRF"  # how a Rerun recording starts: only such a file is replaced


def _columns(metrics: dict[str, list[float | None]]) -> list[str]:
    return [k for k in ALL_METRICS if k in metrics]


def _joint_columns(n: int) -> list[Column]:
    return [Column(f"joint {j + 1}", digits=DIGITS, align="right") for j in range(n)]


def metrics_table(per_law: dict[str, dict[str, list[float | None]]]) -> Table:
    """``metrics.csv``: one row per law and joint, a column per metric any law has."""
    cols = [k for k in ALL_METRICS if any(k in m for m in per_law.values())]
    rows = [
        [law, j + 1, *(metrics[k][j] if k in metrics else None for k in cols)]
        for law, metrics in per_law.items()
        for j in range(len(metrics["rms"]))
    ]
    return Table.build(["controller", "joint", *cols], rows)


def _by_metric(metrics: dict[str, list[float | None]]) -> Table:
    """One law's metrics: a row per metric with its unit, a column per joint."""
    n = len(metrics["rms"])
    rows = [[k, UNITS[k], *metrics[k]] for k in _columns(metrics)]
    return Table.build([Column("metric"), Column("unit"), *_joint_columns(n)], rows)


def _by_law(metrics: dict[str, dict], key: str) -> Table | None:
    """One metric of every law that has it: a row per law, a column per joint."""
    present = [law for law in metrics if key in metrics[law]]
    if not present:
        return None
    n = len(metrics[present[0]]["rms"])
    rows = [[law, *metrics[law][key]] for law in present]
    return Table.build([Column("law"), *_joint_columns(n)], rows)


def _robot_text(scenario) -> str:
    r = scenario.robot
    if r.kind == "two_link":
        return f"robot: the paper's two-link arm, model `{r.model}`"
    if r.kind == "mujoco":
        from robosmc.robots.mujoco_robot import nominal_source

        model = r.example or (Path(r.mjcf or r.urdf).name if (r.mjcf or r.urdf) else "")
        plant = f"`{model}`" if model else "the paper's two-link arm"
        return f"robot: {plant} simulated by MuJoCo, nominal model: {nominal_source(r)}"
    source = r.example if r.kind == "example" else Path(r.urdf).name
    locked = f", locked joints {', '.join(r.lock_joints)}" if r.lock_joints else ""
    nominal = {
        "scale": f"every mass and inertia × {r.mass_scale_nominal:g}",
        "random": f"seeded factors in [{r.perturbation_low:g}, {r.perturbation_high:g}]",
        "same": "no uncertainty",
    }[r.nominal]
    return (
        f"robot `{source}` ({robot_dof(r)} joints{locked}) through Pinocchio, "
        f"nominal model: {nominal}"
    )


def _report(
    scenario,
    metrics: dict[str, list[float | None]],
    figures: list[str],
    animation: tuple[str, ...] = (),
) -> str:
    sim = scenario.sim
    md = [
        f"# robosmc run — {scenario.name}",
        "",
        f"Law `{scenario.controller.name}`, {_robot_text(scenario)}, "
        f"q(0) = {tuple(scenario.initial.q0)}, dq(0) = {tuple(scenario.initial.dq0)}, "
        f"T = {sim.t_final:g} s, dt = {sim.dt:g} s ({sim.n_steps + 1} samples). "
        "The complete scenario is in `scenario.toml` (`robosmc run scenario.toml` repeats "
        "this run); the numbers are in `metrics.json` and `metrics.csv`.",
        "",
        _by_metric(metrics).to_markdown(),
    ]
    md += [
        "iae_sum / itae_sum are sums over samples without dt (the paper's convention); "
        f"chattering is the total variation of τ at dt = {sim.dt:g} s.",
        "",
    ]
    for name in figures:
        md += [f"![{name}]({name})", ""]
    md += animation
    return "\n".join(md)


def _compare_report(
    scenario,
    laws: dict[str, Any],
    metrics: dict[str, dict],
    seconds: dict,
    figures: list[str],
    animation: tuple[str, ...] = (),
) -> str:
    sim = scenario.sim
    md = [
        f"# robosmc run — {scenario.name}: {len(laws)} laws",
        "",
        f"{_robot_text(scenario)[0].upper()}{_robot_text(scenario)[1:]}; reference "
        f"`{scenario.reference.kind}`, q(0) = {tuple(round(x, 4) for x in scenario.initial.q0)}, "
        f"T = {sim.t_final:g} s, dt = {sim.dt:g} s. The complete file is in `scenario.toml`; "
        "the numbers are in `metrics.json` and `metrics.csv`.",
        "",
        "## Gains",
        "",
    ]
    for law, gains in laws.items():
        md.append(f"- `{law}`: " + ", ".join(f"{k} = {v}" for k, v in gains.as_dict().items()))
    md += ["", "## Metrics per joint", ""]
    for key in ALL_METRICS:
        table = _by_law(metrics, key)
        if table is not None:
            md += [f"**{key}** [{UNITS[key]}]", "", table.to_markdown()]
    md += [
        "iae_sum / itae_sum are sums over samples without dt (the paper's convention); "
        f"chattering is the total variation of τ at dt = {sim.dt:g} s; d_hat_error_rms is the "
        f"RMS of d̂ − d after {ESTIMATE_SETTLE_TIME:g} s.",
        "",
        "Wall time per run: " + ", ".join(f"{k} {v:.2f} s" for k, v in seconds.items()) + ".",
        "",
    ]
    for name in figures:
        md += [f"![{name}]({name})", ""]
    md += animation
    return "\n".join(md)


def _plain_metrics(result) -> dict[str, list[float | None]]:
    # A metric with nothing to score (d_hat_error_rms before 1 s) is NaN: None in the files.
    return {
        k: [float(x) if math.isfinite(x) else None for x in np.asarray(v, dtype=float)]
        for k, v in summary(result).items()
    }


def _output_names() -> tuple[str, ...]:
    """Every name a run may write into its folder (the figures of any law included)."""
    names = ["metrics.json", "metrics.csv", "scenario.toml", "report.md"]
    names += ["tracking.png", "errors.png", "torque.png", "estimate.png"]
    from robosmc.animate import FORMATS

    names += [f"animation.{fmt}" for fmt in FORMATS]
    return tuple(names)


def _record_beside(results: list, target: Path) -> Path:
    """Record the runs into a new temporary file beside ``target``; returns its path (the
    caller renames it over ``target``, which is never opened)."""
    fd, tmp = temp_file(target)
    os.close(fd)
    try:
        record_rerun(results, tmp)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return tmp


def run_scenario_file(
    path: str | Path,
    out: str | Path,
    *,
    progress: bool = True,
    animate: AnimationOptions | None = None,
    rerun: str | Path | None = None,
) -> dict[str, Any]:
    """Run one scenario TOML file and write its metrics, figures and report into ``out``.

    Parameters
    ----------
    path : str or Path
        Scenario file (see ``robosmc/experiments/paper.toml`` for every field); it may add
        ``[compare.<law>]`` gain tables to run the scenario under several laws.
    out : str or Path
        Output folder: created if needed, or this file's own folder from an earlier run
        (files of the same name are replaced, all at once at the end); a folder of another
        job or of files robosmc did not write is refused (:mod:`robosmc.outdir`).
    progress : bool
        A line on stderr when each run starts and at the end (and a bar on a terminal).
        The metrics table goes to stdout either way.
    animate : AnimationOptions, optional
        Also write an animation of every law's arm following the reference
        (``animation.gif``, :mod:`robosmc.animate`) and embed it in ``report.md``.
    rerun : str or Path, optional
        Also write a Rerun recording of the runs to this ``.rrd`` file, after the output
        folder (:func:`robosmc.animate.record_rerun`; needs the optional rerun-sdk).

    Returns
    -------
    dict
        ``scenario`` (the Scenario), ``metrics`` (metric → per-joint list; with
        ``[compare]``: law → metric → list), ``seconds`` and ``paths`` (the written files).

    Raises
    ------
    ConfigError
        For a missing, unparsable or invalid file, or an ``out`` that is not this file's
        own output folder (:mod:`robosmc.outdir`) — before anything runs or is written.
    SimulationDiverged
        If a run diverges (its message names the controller, the time and the state);
        nothing is written.
    """
    run_file = load_run_file(path)
    if rerun is not None:
        require_rerun()  # before any run: say what to install
    job = input_job("run", path, also=scenario_inputs(run_file.scenario))
    check_before(out, job)  # another job's folder, or an input inside it: before any run
    own_names = _output_names()
    rerun_path = None
    if rerun is not None:  # the recording's path: the same checks, before any run
        rerun_path = check_output_file(
            rerun,
            "--rerun",
            inputs=job.inputs,
            out=out,
            taken=own_names,
            magic=RERUN_MAGIC,
        )
        in_folder = rerun_path.parent == Path(out).resolve()
    scenario = run_file.scenario
    laws = run_file.compare or {scenario.controller.name: scenario.controller.gains}
    sim = scenario.sim
    results, seconds = {}, {}
    with Progress("robosmc run", len(laws), enabled=progress) as log:
        for law, gains in laws.items():
            sc = with_controller(scenario, law, gains)
            log.say(
                f"robosmc run: {scenario.name} — {law}, T = {sim.t_final:g} s, dt = {sim.dt:g} s"
            )
            tic = time.perf_counter()
            results[law] = simulate(sc, on_divergence="raise")
            seconds[law] = time.perf_counter() - tic
            log.advance(note=f"{law}: {seconds[law]:.2f} s")
    per_law = {law: _plain_metrics(r) for law, r in results.items()}
    single = run_file.compare is None
    metrics = per_law[scenario.controller.name] if single else per_law
    version = package_version()

    from robosmc.plots import plot_run, save_figure

    scenario_dict = scenario.to_dict()
    if not single:
        scenario_dict["compare"] = {
            law: {k: list(v) if isinstance(v, tuple) else v for k, v in g.as_dict().items()}
            for law, g in laws.items()
        }
    rerun_tmp = None
    try:
        with atomic_output_dir(out, job) as stage:
            figure_files = []
            for name, fig in plot_run(list(results.values())).items():
                save_figure(fig, stage / f"{name}.png")
                figure_files.append(f"{name}.png")
            animation: tuple[str, ...] = ()
            if animate is not None:
                anim = animate_run(list(results.values()), stage / animate.filename, animate)
                animation = ("## Animation", "", *report_lines(anim))
            n_samples = int(next(iter(results.values())).t.shape[0])
            if single:
                data = {
                    "package": "robosmc",
                    "version": version,
                    "command": "robosmc run",
                    "controller": scenario.controller.name,
                    "n_samples": n_samples,
                    "units": {k: UNITS[k] for k in metrics},
                    "metrics": metrics,
                    "joints": {
                        str(j + 1): {k: v[j] for k, v in metrics.items()}
                        for j in range(len(metrics["rms"]))
                    },
                    "scenario": scenario_dict,
                }
                report = _report(scenario, metrics, figure_files, animation)
            else:
                data = {
                    "package": "robosmc",
                    "version": version,
                    "command": "robosmc run",
                    "controllers": list(laws),
                    "n_samples": n_samples,
                    "units": {k: UNITS[k] for k in UNITS},
                    "metrics": per_law,
                    "seconds": seconds,
                    "scenario": scenario_dict,
                }
                report = _compare_report(scenario, laws, per_law, seconds, figure_files, animation)
            (stage / "metrics.json").write_text(
                json.dumps(data, indent=1) + "\n", encoding="utf-8"
            )
            (stage / "metrics.csv").write_text(metrics_table(per_law).to_csv(), encoding="utf-8")
            (stage / "scenario.toml").write_text(dump_toml(scenario_dict), encoding="utf-8")
            (stage / "report.md").write_text(report, encoding="utf-8")
            written = ["metrics.json", "metrics.csv", "scenario.toml", "report.md", *figure_files]
            if animate is not None:
                written.append(animate.filename)
            if rerun_path is not None:  # recorded before anything moves in: all or nothing
                if in_folder:
                    record_rerun(list(results.values()), stage / rerun_path.name)
                    written.append(rerun_path.name)
                else:
                    rerun_tmp = _record_beside(list(results.values()), rerun_path)
    except BaseException:
        if rerun_tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                rerun_tmp.unlink()
        raise
    out = Path(out)
    paths = {name: out / name for name in written}
    if rerun_tmp is not None:
        os.replace(rerun_tmp, rerun_path)
    if rerun_path is not None:
        paths["rerun"] = rerun_path
    Progress("robosmc run", enabled=progress).say(
        f"done in {sum(seconds.values()):.2f} s; wrote {out}"
    )
    for law, m in per_law.items():
        print(_by_metric(m).to_text(f"{scenario.name} ({law})"), end="", flush=True)
    return {
        "scenario": scenario,
        "metrics": metrics,
        "seconds": seconds[scenario.controller.name] if single else seconds,
        "paths": paths,
    }

"""``robosmc run SCENARIO.toml``: one scenario, its metrics, figures and a short report.

A scenario file may also hold ``[compare.<law>]`` gain tables: the scenario then runs under
each of those laws (e.g. ``examples/panda.toml``: the four laws on the Franka Panda), and
every output covers every law.

Writes into the output folder (atomically: on failure nothing is written):

- ``metrics.json``: every metric of :func:`robosmc.metrics.summary` per joint, the
  gravity the plant ran under (``gravity``, m/s² in its world frame), the scenario as a
  dict, the ``overrides`` and the ``versions`` of robosmc, Python, numpy, numba, Pinocchio
  and MuJoCo (:func:`robosmc._version.dependency_versions`);
- ``metrics.csv``: one row per law and joint;
- ``scenario.toml``: the complete scenario, defaults filled in, so the run can be
  repeated with ``robosmc run scenario.toml``;
- ``tracking.png``, ``errors.png``, ``torque.png`` (and ``estimate.png`` for a law that
  estimates the disturbance), from :func:`robosmc.plots.plot_run`;
- ``animation.gif`` (with ``animate``, ``--animate``): every law's arm following the
  reference, from :func:`robosmc.animate.animate_run`;
- ``trajectories.parquet`` (with ``trajectories``, ``--trajectories``): every law's
  t, q, dq, q_ref, τ and d̂ at the record rate, one row per law and sample, the units in the
  file's metadata (:func:`write_trajectories`; needs pyarrow, the ``studies`` extra);
- ``report.md``: the metrics table and the figures (and the animation).

``overrides`` (``--set PATH=VALUE``) change fields of the file by dotted path before
anything runs, validated as the file is (:func:`apply_overrides`).
"""

from __future__ import annotations

import importlib.util
import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc._version import dependency_versions, package_version
from robosmc.animate import (
    AnimationOptions,
    animate_run,
    check_rerun_path,
    record_rerun,
    report_lines,
    require_rerun,
    skeleton_of,
)
from robosmc.config import (
    RunFile,
    choice_message,
    dump_toml,
    field_paths,
    load_run_file,
    with_controller,
)
from robosmc.errors import ConfigError
from robosmc.metrics import ALL_METRICS, ESTIMATE_SETTLE_TIME, UNITS, summary
from robosmc.outdir import check_before, input_job
from robosmc.progress import Progress
from robosmc.robots.build import robot_dof, robot_gravity
from robosmc.sim.simulate import simulate
from robosmc.tables import Column, Table

__all__ = [
    "TRAJECTORY_FILE",
    "TRAJECTORY_UNITS",
    "UNITS",
    "apply_overrides",
    "run_scenario_file",
    "write_trajectories",
]

DIGITS = 5  # significant digits of the report's and the terminal's numbers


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


def _gravity_text(scenario) -> str:
    """``"gravity (0, 0, -9.8) m/s²"``: the plant's, as :func:`robot_gravity` gives it."""
    return "gravity (" + ", ".join(f"{x:g}" for x in robot_gravity(scenario.robot)) + ") m/s²"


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
        f"Law `{scenario.controller.name}`, {_robot_text(scenario)}, {_gravity_text(scenario)}, "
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
        f"{_robot_text(scenario)[0].upper()}{_robot_text(scenario)[1:]}, "
        f"{_gravity_text(scenario)}; reference "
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


# --------------------------------------------------------------------------- --set overrides


def _rename_field(exc: ConfigError, old: str, new: str) -> ConfigError:
    """``exc`` with the prefix ``old`` of its field replaced by ``new``."""
    message = str(exc)[len(exc.field) + 2 :] if exc.field else str(exc)
    return ConfigError(new + exc.field[len(old) :], message)


def _elsewhere(exc: ConfigError, scenario: Any) -> ConfigError:
    """``exc``, for an unknown key that is a field of another section, naming that field."""
    section, _, key = exc.field.partition(".")
    if "unknown key" not in str(exc) or not key:
        return exc
    paths = [
        *field_paths(scenario),
        *(f"controller.{g}" for g in scenario.controller.gains.names()),
    ]
    others = [p for p in paths if p.partition(".")[2] == key and p.partition(".")[0] != section]
    if not others:
        return exc
    message = str(exc)[len(exc.field) + 2 :]
    return ConfigError(exc.field, f"{message}; {' and '.join(others)} is a field")


def apply_overrides(run_file: RunFile, overrides: Mapping[str, Any]) -> RunFile:
    """A run file with fields replaced by dotted path, validated as the file is.

    Scenario paths (``"sim.t_final"``, ``"controller.k1"``, ``"initial.q0"``) go through
    :meth:`Scenario.replace <robosmc.config.Scenario.replace>`; ``"compare.<law>.<gain>"``
    sets a gain of one of the file's ``[compare.<law>]`` tables.

    Parameters
    ----------
    run_file : RunFile
        What :func:`robosmc.config.load_run_file` read.
    overrides : Mapping
        Dotted path -> value (a TOML value: a number, a string, an array, ...).

    Returns
    -------
    RunFile
        The run file with the overrides; ``run_file`` itself when there are none.

    Raises
    ------
    ConfigError
        Naming the path, for a path that is no field of the file, a value the field does not
        take, or ``controller.*`` in a file whose laws come from its ``[compare]`` tables.
    """
    if not overrides:
        return run_file
    compare = dict(run_file.compare) if run_file.compare is not None else None
    scenario_set = {k: v for k, v in overrides.items() if not k.startswith("compare.")}
    if compare is not None:
        for path in scenario_set:
            if path.startswith("controller."):
                key = path.partition(".")[2]
                raise ConfigError(
                    path,
                    "this file runs the laws of its [compare.<law>] tables; "
                    f"set compare.<law>.{key} instead",
                )
    try:
        scenario = run_file.scenario.replace(**scenario_set)
    except ConfigError as exc:
        raise _elsewhere(exc, run_file.scenario) from None
    by_law: dict[str, dict[str, Any]] = {}
    for path, value in overrides.items():
        if not path.startswith("compare."):
            continue
        parts = path.split(".", 2)
        law, gain = parts[1], (parts[2] if len(parts) > 2 else "")
        if compare is None:
            raise ConfigError(path, "this file has no [compare.<law>] tables")
        if law not in compare:
            raise ConfigError(f"compare.{law}", choice_message(law, compare))
        if not gain or "." in gain:
            raise ConfigError(path, "not a gain path (expected 'compare.<law>.<gain>')")
        if gain == "name":
            raise ConfigError(path, "the law is the table's name")
        by_law.setdefault(law, {})[f"controller.{gain}"] = value
    for law, gains in (compare or {}).items():
        try:
            sc = with_controller(scenario, law, gains)  # the gains' sizes on this robot
            if law in by_law:
                compare[law] = sc.replace(**by_law[law]).controller.gains
        except ConfigError as exc:
            if not exc.field.startswith("controller"):
                raise
            raise _rename_field(exc, "controller", f"compare.{law}") from None
    return RunFile(scenario, compare)


# --------------------------------------------------------------------------- trajectories

TRAJECTORY_FILE = "trajectories.parquet"
# The signals of trajectories.parquet (one column per joint: q1, q2, ...) and their units.
TRAJECTORY_UNITS: dict[str, str] = {
    "t": "s",
    "q": "rad",
    "dq": "rad/s",
    "q_ref": "rad",
    "tau": "N m",
    "d_hat": "rad/s^2",
}
PYARROW_HINT = "pip install 'robosmc[studies]' (or pip install pyarrow)"


def require_pyarrow() -> None:
    """Raise :class:`ConfigError` (``trajectories``) unless pyarrow can be imported."""
    if importlib.util.find_spec("pyarrow") is None:
        raise ConfigError(
            "trajectories", f"writing {TRAJECTORY_FILE} needs pyarrow: {PYARROW_HINT}"
        )


def write_trajectories(
    results: Mapping[str, Any],
    path: str | Path,
    *,
    every: int = 1,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write every law's recorded signals to one Parquet file (columns, one row per sample).

    Columns: ``law`` (the controller, dictionary-encoded), ``t`` [s], then per joint
    j = 1 … n ``q<j>`` [rad], ``dq<j>`` [rad/s], ``q_ref<j>`` [rad], ``tau<j>`` [N m] and
    ``d_hat<j>`` [rad/s²] (the disturbance estimate −v of ``docs/model.md §3``; null for
    a law that does not estimate it). Rows are sample ``k = 0, every, 2 every, …`` of each
    law, the laws one after another in the order of ``results``.

    The file's key-value metadata holds ``units`` (JSON: column -> unit), ``record_every``,
    ``dt`` [s], ``laws`` (JSON list) and the items of ``metadata`` (JSON text); each
    column's own metadata holds its ``unit`` too.

    Parameters
    ----------
    results : Mapping
        Law name -> :class:`~robosmc.sim.result.SimResult`, all of one scenario and grid.
    path : str or Path
        The file to write (replaced if it exists).
    every : int
        Keep every ``every``-th sample (1: every sample of the run, at ``dt``).
    metadata : Mapping, optional
        More file metadata, each value stored as its JSON text.

    Returns
    -------
    Path
        ``path``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    runs = list(results.values())
    n = int(runs[0].q.shape[1])
    laws = list(results)
    columns: dict[str, list[np.ndarray | None]] = {"t": [r.t[::every] for r in runs]}
    for signal in ("q", "dq", "q_ref", "tau", "d_hat"):
        for j in range(n):
            columns[f"{signal}{j + 1}"] = [
                None if getattr(r, signal) is None else getattr(r, signal)[::every, j]
                for r in runs
            ]
    lengths = [len(t) for t in columns["t"]]
    indices = np.repeat(np.arange(len(laws), dtype=np.int32), lengths)
    arrays = {"law": pa.DictionaryArray.from_arrays(indices, pa.array(laws, pa.string()))}
    units = {}
    for name, parts in columns.items():
        units[name] = TRAJECTORY_UNITS[name.rstrip("0123456789")]
        chunks = [
            pa.array(np.ascontiguousarray(x, dtype=np.float64))
            if x is not None
            else pa.nulls(size, pa.float64())
            for x, size in zip(parts, lengths, strict=True)
        ]
        arrays[name] = pa.concat_arrays(chunks)
    fields = [pa.field("law", arrays["law"].type, nullable=False)] + [
        pa.field(name, pa.float64(), metadata={"unit": unit}) for name, unit in units.items()
    ]
    meta = {
        "units": units,
        "record_every": every,
        "dt": float(runs[0].scenario.sim.dt),
        "laws": laws,
        **(metadata or {}),
    }
    schema = pa.schema(fields, metadata={k: json.dumps(v) for k, v in meta.items()})
    table = pa.Table.from_arrays(list(arrays.values()), schema=schema)
    pq.write_table(table, path, compression="zstd")
    return Path(path)


def run_scenario_file(
    path: str | Path,
    out: str | Path,
    *,
    progress: bool = True,
    animate: AnimationOptions | None = None,
    rerun: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    trajectories: bool = False,
    record_every: int = 1,
    started: float | None = None,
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
        folder (:func:`robosmc.animate.record_rerun`; needs the optional rerun-sdk). The
        path (:func:`robosmc.animate.check_rerun_path`) and the robot's figure
        (:func:`robosmc.animate.skeleton_of`, also for ``animate``) are checked before any
        run.
    overrides : Mapping, optional
        Dotted path -> value applied to the file before anything runs
        (:func:`apply_overrides`, ``--set``); ``scenario.toml`` holds the result.
    trajectories : bool
        Also write ``trajectories.parquet`` (:func:`write_trajectories`; needs pyarrow).
    record_every : int
        With ``trajectories``: keep every ``record_every``-th sample (1: every sample).
    started : float, optional
        The :func:`time.perf_counter` at which the command began, so that the closing
        "done in" line covers it whole (default: this call's start).

    Returns
    -------
    dict
        ``scenario`` (the Scenario), ``metrics`` (metric → per-joint list; with
        ``[compare]``: law → metric → list), ``seconds`` (per run), ``paths`` (the written
        files) and ``elapsed`` (the whole command's wall time, s).

    Raises
    ------
    ConfigError
        For a missing, unparsable or invalid file, or an ``out`` that is not this file's
        own output folder (:mod:`robosmc.outdir`) — before anything runs or is written.
    SimulationDiverged
        If a run diverges (its message names the controller, the time and the state);
        nothing is written.
    """
    started = time.perf_counter() if started is None else started
    run_file = apply_overrides(load_run_file(path), overrides or {})
    if rerun is not None:
        require_rerun()  # before any run: say what to install
        rerun = check_rerun_path(rerun, out)
    if trajectories:
        if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
            raise ConfigError("record_every", f"must be a whole number >= 1, got {record_every!r}")
        require_pyarrow()
    job = input_job("run", path)
    check_before(out, job)  # another job's folder, or the input inside it: before any run
    scenario = run_file.scenario
    skeleton = None
    if animate is not None or rerun is not None:
        # The robot's figure before any run: a robot that cannot be drawn fails here.
        skeleton = skeleton_of(scenario.robot)
        skeleton.positions(np.array(scenario.initial.q0, dtype=float))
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
    versions = dependency_versions()

    from robosmc.plots import plot_run, save_figure

    scenario_dict = scenario.to_dict()
    if not single:
        scenario_dict["compare"] = {
            law: {k: list(v) if isinstance(v, tuple) else v for k, v in g.as_dict().items()}
            for law, g in laws.items()
        }
    with atomic_output_dir(out, job) as stage:
        figure_files = []
        for name, fig in plot_run(list(results.values())).items():
            save_figure(fig, stage / f"{name}.png")
            figure_files.append(f"{name}.png")
        animation: tuple[str, ...] = ()
        if animate is not None:
            anim = animate_run(
                list(results.values()), stage / animate.filename, animate, skeleton=skeleton
            )
            animation = ("## Animation", "", *report_lines(anim))
        n_samples = int(next(iter(results.values())).t.shape[0])
        if single:
            data = {
                "package": "robosmc",
                "version": version,
                "versions": versions,
                "command": "robosmc run",
                "overrides": dict(overrides or {}),
                "controller": scenario.controller.name,
                "n_samples": n_samples,
                "gravity": list(robot_gravity(scenario.robot)),  # m/s², the plant's world frame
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
                "versions": versions,
                "command": "robosmc run",
                "overrides": dict(overrides or {}),
                "controllers": list(laws),
                "n_samples": n_samples,
                "gravity": list(robot_gravity(scenario.robot)),  # m/s², the plant's world frame
                "units": {k: UNITS[k] for k in UNITS},
                "metrics": per_law,
                "seconds": seconds,
                "scenario": scenario_dict,
            }
            report = _compare_report(scenario, laws, per_law, seconds, figure_files, animation)
        if trajectories:
            every = "every sample" if record_every == 1 else f"one sample in {record_every}"
            report += (
                f"\nThe trajectories (t, q, dq, q_ref, τ, d̂; {every}) are in "
                f"`{TRAJECTORY_FILE}`, one row per law and sample, the units in its metadata.\n"
            )
        (stage / "metrics.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        (stage / "metrics.csv").write_text(metrics_table(per_law).to_csv(), encoding="utf-8")
        (stage / "scenario.toml").write_text(dump_toml(scenario_dict), encoding="utf-8")
        (stage / "report.md").write_text(report, encoding="utf-8")
        written = ["metrics.json", "metrics.csv", "scenario.toml", "report.md", *figure_files]
        if animate is not None:
            written.append(animate.filename)
        if trajectories:
            meta = {"versions": versions, "scenario": scenario_dict}
            write_trajectories(results, stage / TRAJECTORY_FILE, every=record_every, metadata=meta)
            written.append(TRAJECTORY_FILE)
    out = Path(out)
    paths = {name: out / name for name in written}
    if rerun is not None:
        paths["rerun"] = record_rerun(list(results.values()), rerun, skeleton=skeleton)
    elapsed = time.perf_counter() - started
    Progress("robosmc run", enabled=progress).say(
        f"done in {elapsed:.2f} s (simulation {sum(seconds.values()):.2f} s); wrote {out}"
    )
    for law, m in per_law.items():
        print(_by_metric(m).to_text(f"{scenario.name} ({law})"), end="", flush=True)
    return {
        "scenario": scenario,
        "metrics": metrics,
        "seconds": seconds[scenario.controller.name] if single else seconds,
        "paths": paths,
        "elapsed": elapsed,
    }

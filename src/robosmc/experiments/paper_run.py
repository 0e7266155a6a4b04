"""``robosmc paper``: the paper's experiment end to end (docs/model.md §6).

Four laws × two starts on the physical two-link model (Table 1 masses true vs nominal,
eq. 18 disturbance, eq. 19 trajectory), then:

- ``table2.csv``: one row per start, law and joint, :data:`CSV_COLUMNS` exactly;
- ``metrics.json``: the same numbers nested start → law → joint → metric, the disturbance
  estimate's error, the dt-refinement check, the ``paper_literal`` side runs, the computed
  verdicts on the paper's claims and the full configuration of every run;
- ``fig2.png`` … ``fig9.png``: the paper's figures from the figures' start q(0) = (1.0, 1.5);
- ``animation.gif`` (with ``animate``, ``--animate``): the proposed law's run from the
  figures' start, the arm following its reference (:mod:`robosmc.animate`);
- ``report.md``: our Table 2 beside the paper's, the figures, the refinement check, and
  plain statements, computed from the numbers, of where we agree with the paper and where
  we do not.

The paper's printed numbers, the verdicts on its claims and the report's text live in
:mod:`robosmc.experiments.paper_report`; this module plans and runs the experiment and
writes its files. Everything is written through :func:`robosmc._io.atomic_output_dir`: a
failure leaves nothing half-written.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc._version import dependency_versions, package_version
from robosmc.animate import AnimationOptions, animate_run, report_lines
from robosmc.config import Scenario, with_overrides
from robosmc.control.laws import PROPOSED_LAW
from robosmc.errors import SimulationDiverged
from robosmc.experiments.claims import Claim, claims_json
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
    PaperResults,
    PaperRun,
    RunTable,
    claims,
    estimate_quality,
    literal_json,
    metrics_json,
    refinement_json,
    render_report,
    start_key,
)
from robosmc.limits import check_memory, count_text
from robosmc.metrics import METRICS, TABLE_METRICS, UNITS, summary
from robosmc.outdir import Job, check_before
from robosmc.progress import Progress
from robosmc.sim.loop import N_RECORDED
from robosmc.sim.simulate import simulate
from robosmc.tables import Column, Table

CSV_COLUMNS: tuple[str, ...] = ("q0_1", "q0_2", "controller", "joint", *TABLE_METRICS)
FIGURE_NAMES = tuple(f"fig{k}" for k in range(2, 10))
PAPER_JOB = Job("paper", "paper", label="the paper's experiment")  # its output folder's owner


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


def _plain(m: Mapping[str, np.ndarray]) -> dict[str, tuple[float | None, ...]]:
    """Metric arrays as tuples of floats; a non-finite value (nothing scored) becomes None."""
    return {
        k: tuple(float(x) if math.isfinite(x) else None for x in np.asarray(v, dtype=float))
        for k, v in m.items()
    }


def _run_note(job: _Job, done: int, total: int, seconds: float, note: str = "") -> str:
    sim = job.scenario.sim
    return (
        f"[{done:>2}/{total}] {job.controller:<6} {start_key(job.q0):<15} "
        f"{job.scenario.robot.model:<13} dt={sim.dt:<7g} {seconds:6.2f} s{note}"
    )


# --------------------------------------------------------------------------- writing


def table2(res: PaperResults) -> Table:
    """Our Table 2: one row per start, law and joint, the columns :data:`CSV_COLUMNS`."""
    cols = [
        Column("q0_1", "q(0)₁"),
        Column("q0_2", "q(0)₂"),
        Column("controller", "law"),
        Column("joint", "j", align="right"),
    ]
    cols += [Column(m, METRICS[m].column_label(res.dt), align="right") for m in TABLE_METRICS]
    rows = [
        [*run.q0, run.controller, j + 1, *(run.metrics[m][j] for m in TABLE_METRICS)]
        for q0 in PAPER_STARTS
        for run in res.main.where(q0=q0)
        for j in range(len(run.metrics["rms"]))
    ]
    return Table.build(cols, rows)


def _check_memory(jobs: list[_Job]) -> None:
    """Refuse an experiment whose records cannot fit: the figures keep one run per law, and
    one more run is recorded at a time (every signal at every sample)."""
    samples = max(job.scenario.sim.n_steps + 1 for job in jobs)
    n = len(jobs[0].scenario.initial.q0)
    held = len(PAPER_CONTROLLERS) + 1
    check_memory(
        "t_final",
        held * samples * N_RECORDED * n * 8,
        f"recording {held} runs of {count_text(samples)} samples",
    )


def _terminal_title(t_final: float, dt: float) -> str:
    return (
        f"Table 2 — physical model, T = {t_final:g} s, dt = {dt:g} s "
        "(IAE/ITAE(Σ): the paper's sums without dt)"
    )


# --------------------------------------------------------------------------- entry point


def run_paper(
    out: str | Path,
    *,
    t_final: float = PAPER_T_FINAL,
    dt: float = PAPER_DT,
    refine: bool = True,
    refine_dt: float = 1e-5,
    progress: bool = True,
    animate: AnimationOptions | None = None,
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
        Status lines on stderr, and on a terminal a bar with one line per run (its
        elapsed time). The table goes to stdout either way.
    animate : AnimationOptions, optional
        Also write an animation of the proposed law's run from the figures' start
        (``animation.gif``, :mod:`robosmc.animate`) and embed it in ``report.md``.

    Returns
    -------
    dict
        ``results`` (the :class:`~robosmc.experiments.paper_report.PaperResults` of every
        run), ``claims`` (the verdicts), ``table`` (our Table 2 as a
        :class:`~robosmc.tables.Table`), ``timing_s``, ``out`` and ``paths`` (the written
        files, by name).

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
    _check_memory(jobs)
    check_before(out, PAPER_JOB)  # another job's folder: refused before any run
    runs: list[PaperRun] = []
    figure_results = []
    run_seconds = 0.0
    with Progress("robosmc paper", len(jobs), enabled=progress) as log:
        log.say(
            f"robosmc paper: {len(jobs)} runs, T = {t_final:g} s, dt = {dt:g} s"
            + (f", refinement at dt = {refine_dt:g} s" if refine else ", no refinement")
        )
        for k, job in enumerate(jobs):
            tic = time.perf_counter()
            sc = job.scenario
            run = dict(
                controller=job.controller,
                q0=job.q0,
                model=sc.robot.model,
                dt=sc.sim.dt,
                scenario=sc.to_dict(),
            )
            note = ""
            try:
                result = simulate(sc, on_divergence="raise")
            except SimulationDiverged as exc:
                if job.group != "literal":
                    raise
                runs.append(PaperRun(**run, metrics={}, diverged=str(exc)))
                note = "  (diverged)"
            else:
                m = _plain(summary(result))
                estimate = None
                if job.group == "main" and result.d_hat is not None:
                    estimate = estimate_quality(result, list(m.get("d_hat_error_rms", [None])))
                runs.append(PaperRun(**run, metrics=m, estimate=estimate))
                if job.group == "main" and job.q0 == FIGURE_START:
                    figure_results.append(result)
                del result
            seconds = time.perf_counter() - tic
            run_seconds += seconds
            log.advance(note=_run_note(job, k + 1, len(jobs), seconds, note))

        res = PaperResults(
            RunTable(tuple(runs)), float(t_final), float(dt), float(refine_dt) if refine else None
        )
        verdicts: list[Claim] = claims(res)
        version = package_version()

        from robosmc.plots import paper_figures, save_figure

        data: dict[str, Any] = {
            "package": "robosmc",
            "version": version,
            "versions": dependency_versions(),
            "command": "robosmc paper",
            "t_final": res.t_final,
            "dt": res.dt,
            "n_samples": res.n_samples,
            "model": "physical",
            "starts": {"figures": list(FIGURE_START), "table_caption": list(TABLE_START)},
            "metrics_units": dict(UNITS),
            "metrics": metrics_json(res),
            "estimate": {
                start_key(q0): r.estimate
                for q0 in PAPER_STARTS
                for r in res.main.where(q0=q0)
                if r.estimate is not None
            },
            "refinement": refinement_json(res),
            "paper_literal": literal_json(res),
            "paper_table2": {
                "caption_q0": list(TABLE_START),
                "note": "IAE/ITAE as printed are sums without dt: compare with iae_sum/itae_sum",
                "values": {c: {str(j): v for j, v in t.items()} for c, t in PAPER_TABLE2.items()},
            },
            "claims": claims_json(verdicts),
            "scenarios": {
                start_key(q0): {r.controller: r.scenario for r in res.main.where(q0=q0)}
                for q0 in PAPER_STARTS
            },
        }
        table = table2(res)

        tic = time.perf_counter()
        with atomic_output_dir(out, PAPER_JOB) as stage:
            figures = paper_figures(figure_results)
            figure_files = []
            for name, fig in figures.items():
                save_figure(fig, stage / f"{name}.png")
                figure_files.append(f"{name}.png")
            animation: list[str] = []
            if animate is not None:
                proposed = next(r for r in figure_results if r.controller == PROPOSED_LAW)
                anim = animate_run(proposed, stage / animate.filename, animate)
                animation = report_lines(anim)
            del figures, figure_results
            figure_seconds = time.perf_counter() - tic
            data["timing_s"] = {"simulation": run_seconds, "figures": figure_seconds}
            (stage / "table2.csv").write_text(table.to_csv(), encoding="utf-8")
            (stage / "metrics.json").write_text(
                json.dumps(data, indent=1, allow_nan=True) + "\n", encoding="utf-8"
            )
            (stage / "report.md").write_text(
                render_report(res, verdicts, figure_files, version, animation),
                encoding="utf-8",
            )
            written = ["table2.csv", "metrics.json", "report.md", *figure_files]
            if animate is not None:
                written.append(animate.filename)
        out = Path(out)
        total = time.perf_counter() - t0
        log.say(
            f"figures: {len(figure_files)} PNGs in {figure_seconds:.2f} s; wrote {out} in "
            f"{total:.2f} s"
        )
    print(table.to_text(_terminal_title(t_final, dt)), end="", flush=True)
    return {
        "results": res,
        "claims": verdicts,
        "table": table,
        "timing_s": {**data["timing_s"], "total": total},
        "out": out,
        "paths": {name: out / name for name in written},
    }

"""``robosmc tune``: CMA-ES over a controller's gains, each generation one batch on Dask.

The study file's ``[random]`` table defines the Monte Carlo population; ``[random]
samples`` of them (sample indices ``0 … M-1``) are the *tuning* population, the next
``[tune] held_out`` (``M … M+H-1``, the same distributions, never seen while tuning) the
*held-out* population. CMA-ES (:class:`cmaes.CMA`, seeded with the study seed) searches the
gains named in ``[tune.gains]`` within their bounds — in log-gain space by default — from
the base scenario's gains (the paper's). Each generation's candidates × the tuning population
run as one set of chunk tasks on the cluster (:func:`robosmc.studies.run.run_tasks`).

The cost of a gain set over a population (``[tune.cost]``)::

    J = tracking · stat_s( Σ_j tracking_metric_j(s) ) + effort · stat_s( Σ_j effort_metric_j(s) )

with ``stat`` the mean, 95th percentile or maximum over the samples ``s``; a diverged sample
contributes ``diverged_cost`` to both sums. The result is the best candidate evaluated (the
start when none beats it), compared with the start on the held-out population.

Written into the output folder: ``tune_log.csv`` (every candidate of every generation),
``held_out.csv`` (per held-out sample, start and tuned), ``tuned.toml`` (the base scenario
with the tuned gains; ``robosmc run tuned.toml`` runs it), ``tune.json``,
``figures/convergence.png``, ``figures/held_out.png`` and ``report.md``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robosmc._io import atomic_output_dir
from robosmc.config import dump_toml, with_overrides
from robosmc.control.laws import gains_class
from robosmc.errors import ConfigError
from robosmc.metrics import UNITS
from robosmc.outdir import check_before
from robosmc.progress import Progress
from robosmc.robots.base import Array
from robosmc.robots.build import robot_dof
from robosmc.studies.run import (
    ChunkTask,
    StudyError,
    TaskDone,
    _duration,
    dask_client,
    require_distributed,
    run_tasks,
)
from robosmc.studies.spec import StudySpec, TuneSpec
from robosmc.studies.store import study_job


@dataclass(frozen=True)
class Evaluation:
    """The per-sample results of one gain set over one population."""

    gains: dict[str, float]
    metrics: dict[str, Array]  # metric -> (S, n)
    status: Array  # (S,)

    @property
    def diverged(self) -> int:
        return int((self.status != 0).sum())


def _stat(values: Array, statistic: str) -> float:
    if statistic == "mean":
        return float(np.mean(values))
    if statistic == "p95":
        return float(np.percentile(values, 95))
    return float(np.max(values))


def cost_terms(tune: TuneSpec, ev: Evaluation) -> tuple[float, float, float]:
    """``(J, tracking statistic, effort statistic)`` of an evaluation."""
    bad = ev.status != 0

    def per_sample(metric: str) -> Array:
        v = np.sum(ev.metrics[metric], axis=1)
        return np.where(bad | ~np.isfinite(v), tune.diverged_cost, v)

    track = _stat(per_sample(tune.tracking_metric), tune.statistic)
    effort = _stat(per_sample(tune.effort_metric), tune.statistic)
    return tune.tracking * track + tune.effort * effort, track, effort


class _Space:
    """Gains ↔ CMA-ES coordinates (log gains, or the box scaled to [0, 1])."""

    def __init__(self, tune: TuneSpec):
        self.names = [b[0] for b in tune.bounds]
        self.low = np.array([b[1] for b in tune.bounds])
        self.high = np.array([b[2] for b in tune.bounds])
        self.log = tune.log

    def to_x(self, gains: Sequence[float]) -> Array:
        g = np.asarray(gains, dtype=float)
        return np.log(g) if self.log else (g - self.low) / (self.high - self.low)

    def to_gains(self, x: Array) -> dict[str, float]:
        g = np.exp(x) if self.log else self.low + np.asarray(x) * (self.high - self.low)
        g = np.clip(g, self.low, self.high)
        return {n: float(v) for n, v in zip(self.names, g, strict=True)}

    def bounds(self) -> Array:
        if self.log:
            return np.stack([np.log(self.low), np.log(self.high)], axis=1)
        return np.stack([np.zeros(len(self.names)), np.ones(len(self.names))], axis=1)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`run_tune` found.

    Attributes
    ----------
    out : Path
        The output folder.
    start, tuned : dict of str to float
        The start (base / paper) gains and the tuned gains.
    train_cost : (float, float)
        Cost of start and tuned on the tuning population.
    held_out_cost : (float, float)
        Cost of start and tuned on the held-out population.
    evaluations : int
        Closed-loop runs simulated in all.
    wall_s : float
        Wall time [s].
    report : Path
        ``report.md``.
    """

    out: Path
    start: dict[str, float]
    tuned: dict[str, float]
    train_cost: tuple[float, float]
    held_out_cost: tuple[float, float]
    evaluations: int
    wall_s: float
    report: Path


class _Evaluator:
    """Runs gain sets over populations as chunk tasks on a Dask client."""

    def __init__(self, client: Any, spec: StudySpec, chunk_size: int | None):
        self.client = client
        self.spec = spec
        tune = spec.tune
        assert tune is not None
        self.base = spec.controller_base(tune.controller)
        self.base_dict = self.base.to_dict()
        self.chunk_size = chunk_size
        self.n = robot_dof(self.base.robot)
        self.runs = 0
        self.threads = max(1, sum(client.nthreads().values()))

    def population(self, first: int, count: int) -> list[dict[str, Any]]:
        return [self.spec.overrides(0, self.spec.draw(r)) for r in range(first, first + count)]

    def evaluate(
        self, gain_sets: Sequence[Mapping[str, float]], population: Sequence[dict[str, Any]]
    ) -> list[Evaluation]:
        """Every gain set on every sample of ``population``: one batch of tasks."""
        rows = []
        for gains in gain_sets:
            g = {f"controller.{k}": v for k, v in gains.items()}
            rows += [{**over, **g} for over in population]
        total = len(rows)
        size = self.chunk_size or max(1, math.ceil(total / (2 * self.threads)))
        tasks = [
            ChunkTask(a, min(a + size, total), self.base_dict, tuple(rows[a : a + size]))
            for a in range(0, total, size)
        ]
        metrics: dict[str, Array] = {}
        status = np.zeros(total, dtype=np.int64)

        def done(d: TaskDone) -> None:
            res, task = d.result, d.task
            for m, v in res["metrics"].items():
                if m not in metrics:
                    metrics[m] = np.full((total, self.n), np.nan)
                metrics[m][task.start : task.stop] = v
            status[task.start : task.stop] = res["status"]

        run_tasks(self.client, tasks, done, tag=f"robosmc-tune-{time.time_ns()}")
        self.runs += total
        out = []
        S = len(population)
        for i, gains in enumerate(gain_sets):
            sl = slice(i * S, (i + 1) * S)
            out.append(Evaluation(dict(gains), {m: v[sl] for m, v in metrics.items()}, status[sl]))
        return out


def run_tune(
    spec: StudySpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
) -> TuneResult:
    """Tune ``spec.tune``'s gains with CMA-ES and compare them with the start on held-out samples.

    Parameters
    ----------
    spec : StudySpec
        A study with a ``[tune]`` table and ``[random] samples`` >= 1.
    out : str or Path
        Output folder (files replaced atomically at the end).
    scheduler : str, optional
        A running Dask scheduler's address; None starts a LocalCluster.
    workers : int, optional
        LocalCluster workers (default: CPU count), or workers to wait for.
    chunk_size : int, optional
        Rows per task (default: about two tasks per worker thread per generation).
    progress : bool
        A line per generation on stderr (and a bar on a terminal).

    Returns
    -------
    TuneResult
    """
    require_distributed()
    try:
        from cmaes import CMA
    except ImportError:
        raise StudyError("robosmc tune needs cmaes: pip install 'robosmc[studies]'") from None

    tune = spec.tune
    if tune is None:
        raise ConfigError("tune", "the study has no [tune] table")
    if spec.samples < 1:
        raise ConfigError("random.samples", "a tune study needs a Monte Carlo population >= 1")
    tic = time.perf_counter()
    out = Path(out)
    check_before(out, study_job(spec, "tune"))  # another job's folder: refused before any work
    space = _Space(tune)
    start = dict(zip(space.names, tune.start, strict=True))
    log_rows: list[dict[str, Any]] = []
    log = Progress("robosmc tune", tune.generations, enabled=progress)
    with dask_client(scheduler, workers) as client, log:
        ev = _Evaluator(client, spec, chunk_size)
        train = ev.population(0, spec.samples)
        held = ev.population(spec.samples, tune.held_out)
        (start_eval,) = ev.evaluate([start], train)
        start_cost = cost_terms(tune, start_eval)
        best_gains, best_cost = dict(start), start_cost
        log_rows.append(_log_row(0, 0, start, start_cost, start_eval))
        log.say(
            f"robosmc tune: {tune.controller}, {len(space.names)} gains, "
            f"{spec.samples} tuning samples, {tune.held_out} held out; start cost "
            f"{start_cost[0]:.6g}"
        )
        opt = CMA(
            mean=space.to_x(tune.start),
            sigma=tune.sigma,
            bounds=space.bounds(),
            seed=spec.seed % 2**32,
            population_size=tune.population,
        )
        for gen in range(1, tune.generations + 1):
            xs = [opt.ask() for _ in range(opt.population_size)]
            gain_sets = [space.to_gains(x) for x in xs]
            evals = ev.evaluate(gain_sets, train)
            costs = [cost_terms(tune, e) for e in evals]
            opt.tell([(x, c[0]) for x, c in zip(xs, costs, strict=True)])
            for k, (g, c, e) in enumerate(zip(gain_sets, costs, evals, strict=True)):
                log_rows.append(_log_row(gen, k, g, c, e))
                if c[0] < best_cost[0]:
                    best_gains, best_cost = dict(g), c
            gen_best = min(c[0] for c in costs)
            log.say(
                f"  generation {gen}/{tune.generations}: best {gen_best:.6g}, best so far "
                f"{best_cost[0]:.6g} ({_gains_text(best_gains)}), "
                f"{_duration(time.perf_counter() - tic)} elapsed"
            )
            log.advance()
        held_start, held_tuned = ev.evaluate([start, best_gains], held)
        runs = ev.runs
    held_costs = (cost_terms(tune, held_start), cost_terms(tune, held_tuned))
    wall = time.perf_counter() - tic
    report = _write_outputs(
        spec,
        out,
        start=start,
        tuned=best_gains,
        train=(start_cost, best_cost),
        held=held_costs,
        held_evals=(held_start, held_tuned),
        log_rows=log_rows,
        runs=runs,
        wall=wall,
    )
    log.say(
        f"robosmc tune: done in {_duration(wall)}; held-out cost {held_costs[0][0]:.6g} "
        f"(start) -> {held_costs[1][0]:.6g} (tuned); results in {out}"
    )
    return TuneResult(
        out=out,
        start=start,
        tuned=best_gains,
        train_cost=(start_cost[0], best_cost[0]),
        held_out_cost=(held_costs[0][0], held_costs[1][0]),
        evaluations=runs,
        wall_s=wall,
        report=report,
    )


def _gains_text(gains: Mapping[str, float]) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in gains.items())


def _log_row(gen: int, k: int, gains, cost, ev: Evaluation) -> dict[str, Any]:
    return {
        "generation": gen,
        "candidate": k,
        **{k2: v for k2, v in gains.items()},
        "cost": cost[0],
        "tracking": cost[1],
        "effort": cost[2],
        "diverged": ev.diverged,
    }


def _csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _quantiles(ev: Evaluation, metric: str) -> tuple[float, float, float]:
    v = np.max(ev.metrics[metric], axis=1)
    v = v[(ev.status == 0) & np.isfinite(v)]
    if not v.size:
        return math.nan, math.nan, math.nan
    return float(np.median(v)), float(np.percentile(v, 95)), float(v.max())


def _write_outputs(
    spec: StudySpec, out: Path, *, start, tuned, train, held, held_evals, log_rows, runs, wall
) -> Path:
    from robosmc.plots import save_figure
    from robosmc.studies.plots import distribution_figure

    tune = spec.tune
    assert tune is not None
    paper = gains_class(tune.controller)().as_dict()
    label_start = "paper" if all(paper[k] == v for k, v in start.items()) else "start"
    held_rows = []
    for label, ev in zip((label_start, "tuned"), held_evals, strict=True):
        for s in range(ev.status.shape[0]):
            r = spec.samples + s
            row = {"gains": label, "sample": r, "seed": spec.seed, "spawn_key": r}
            row["status"] = int(ev.status[s])
            for m in (tune.tracking_metric, tune.effort_metric):
                for j in range(ev.metrics[m].shape[1]):
                    row[f"{m}_j{j + 1}"] = float(ev.metrics[m][s, j])
            held_rows.append(row)
    tuned_scenario = with_overrides(
        spec.controller_base(tune.controller),
        {**{f"controller.{k}": v for k, v in tuned.items()}, "name": f"{spec.name}-tuned"},
    )
    metrics = list(dict.fromkeys([tune.tracking_metric, tune.effort_metric, "rms", "tau_rms"]))
    data = {
        lab: {
            f"{m}_j{j + 1}": np.where(ev.status == 0, ev.metrics[m][:, j], np.nan)
            for m in metrics
            for j in range(ev.metrics[m].shape[1])
        }
        for lab, ev in zip((label_start, "tuned"), held_evals, strict=True)
    }
    with atomic_output_dir(out, study_job(spec, "tune")) as stage:
        (stage / "figures").mkdir()
        save_figure(_convergence_figure(log_rows), stage / "figures" / "convergence.png")
        fig = distribution_figure(
            data,
            metrics,
            UNITS,
            title=f"{spec.name}: held-out samples ({tune.held_out})",
            colors={label_start: "#7f7f7f", "tuned": "#d62728"},
        )
        save_figure(fig, stage / "figures" / "held_out.png")
        (stage / "tune_log.csv").write_text(_csv(log_rows), encoding="utf-8")
        (stage / "held_out.csv").write_text(_csv(held_rows), encoding="utf-8")
        (stage / "tuned.toml").write_text(
            f"# Tuned by robosmc tune ({spec.name}); robosmc run tuned.toml runs it.\n"
            + dump_toml(tuned_scenario.to_dict()),
            encoding="utf-8",
        )
        summary = {
            "study": spec.name,
            "controller": tune.controller,
            "start": start,
            "tuned": tuned,
            "cost": {
                "train": {"start": train[0][0], "tuned": train[1][0]},
                "held_out": {"start": held[0][0], "tuned": held[1][0]},
            },
            "samples": spec.samples,
            "held_out": tune.held_out,
            "generations": tune.generations,
            "runs": runs,
            "wall_s": wall,
        }
        (stage / "tune.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
        md = _report(spec, label_start, start, tuned, train, held, held_evals, runs, wall)
        (stage / "report.md").write_text(md, encoding="utf-8")
    return out / "report.md"


def _convergence_figure(log_rows):
    from robosmc.plots import new_figure

    gens = sorted({r["generation"] for r in log_rows})
    best = [min(r["cost"] for r in log_rows if r["generation"] == g) for g in gens]
    med = [float(np.median([r["cost"] for r in log_rows if r["generation"] == g])) for g in gens]
    running = np.minimum.accumulate(best)
    fig = new_figure(6.4, 4.0)
    ax = fig.subplots()
    ax.plot(gens, med, "o-", color="0.5", label="generation median")
    ax.plot(gens, best, "o-", color="#1f77b4", label="generation best")
    ax.plot(gens, running, "-", color="#d62728", lw=2, label="best so far")
    ax.set_xlabel("generation (0: the start gains)")
    ax.set_ylabel("cost J on the tuning samples")
    if min(best) > 0 and max(med) / min(best) > 20:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def _report(spec, label_start, start, tuned, train, held, held_evals, runs, wall) -> str:
    tune = spec.tune
    rows = [
        f"# Gain tuning — {spec.name}",
        "",
        f"CMA-ES over {', '.join(f'`{n}` in [{lo:g}, {hi:g}]' for n, lo, hi in tune.bounds)} "
        f"of `{tune.controller}` ({'log-gains' if tune.log else 'linear gains'}), "
        f"{tune.generations} generations, seed {spec.seed}. Each generation runs its "
        f"candidates on {spec.samples} Monte Carlo samples (sample indices 0…"
        f"{spec.samples - 1}) as one batch; the comparison below uses {tune.held_out} "
        f"held-out samples ({spec.samples}…{spec.samples + tune.held_out - 1}) never seen "
        f"while tuning. {runs} runs in {_duration(wall)}.",
        "",
        f"Cost J = {tune.tracking:g} · {tune.statistic}(Σ_j {tune.tracking_metric}) + "
        f"{tune.effort:g} · {tune.statistic}(Σ_j {tune.effort_metric}); a diverged sample "
        f"counts {tune.diverged_cost:g}.",
        "",
        "| gain | " + " | ".join(start) + " |",
        "|---|" + "---:|" * len(start),
        f"| {label_start} | " + " | ".join(f"{v:.5g}" for v in start.values()) + " |",
        "| tuned | " + " | ".join(f"{v:.5g}" for v in tuned.values()) + " |",
        "",
        "| gains | J (tuning) | J (held out) | tracking (held out) | effort (held out) | "
        "diverged (held out) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for lab, tr, he, ev in zip(("start", "tuned"), train, held, held_evals, strict=True):
        name = label_start if lab == "start" else "tuned"
        rows.append(
            f"| {name} | {tr[0]:.5g} | {he[0]:.5g} | {he[1]:.5g} | {he[2]:.5g} | {ev.diverged} |"
        )
    rows += [
        "",
        "Held out, max over joints: median / p95 / worst",
        "",
        "| gains | rms [rad] | tau_rms [N m] |",
        "|---|---|---|",
    ]
    for lab, ev in zip((label_start, "tuned"), held_evals, strict=True):
        cells = [" / ".join(f"{x:.4g}" for x in _quantiles(ev, m)) for m in ("rms", "tau_rms")]
        rows.append(f"| {lab} | {cells[0]} | {cells[1]} |")
    rows += [
        "",
        "![convergence](figures/convergence.png)",
        "",
        "![held out](figures/held_out.png)",
        "",
        "`tuned.toml` is the base scenario with the tuned gains (`robosmc run tuned.toml`); "
        "`tune_log.csv` lists every candidate, `held_out.csv` every held-out run.",
        "",
    ]
    return "\n".join(rows)

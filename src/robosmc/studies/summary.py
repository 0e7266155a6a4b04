"""The summary of a stored study: distributions per controller, figures and ``report.md``.

Written into the study folder (each file replaced atomically):

- ``summary.csv``: per controller, metric and joint the number of completed runs, the
  number diverged, the median, the 95th percentile and the worst value, and the row of
  the worst;
- ``figures/distributions.png``: box plots per controller of every summary metric;
- ``figures/grid.png``: a heat map per controller for a 2-D grid (the first two grid
  paths, other dimensions pooled), or median and p95 lines for a 1-D grid;
- ``figures/sensitivity.png``: the score against each scalar random factor;
- ``figures/worst_case.png``: the worst sample of each controller, replayed with its traces;
- ``report.md``: all of it together.

A sample's *score* is its primary metric (``[summary] primary``, default ``rms``), the
largest over the joints; a diverged sample scores +inf.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc._io import atomic_output_dir, atomic_write_text
from robosmc.control.laws import HAS_ESTIMATE
from robosmc.metrics import UNITS
from robosmc.progress import Progress
from robosmc.robots.base import Array
from robosmc.robots.build import robot_dof
from robosmc.studies.spec import StudySpec
from robosmc.studies.store import ChunkStore, column_array
from robosmc.tables import Column, Table

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa

FIGURE_DIR = "figures"
STATISTICS = ("median", "p95", "worst")  # the report's statistics per joint (row keys)


def _metrics_for(spec: StudySpec, controller: str) -> list[str]:
    return [m for m in spec.summary.metrics if m != "d_hat_error_rms" or HAS_ESTIMATE[controller]]


def _joints(spec: StudySpec) -> range:
    return range(1, robot_dof(spec.base.robot) + 1)


def scores(table: pa.Table, metric: str, n: int) -> Array:
    """Each row's score: ``max_j metric_j``, +inf where the run diverged."""
    values = np.stack([column_array(table, f"{metric}_j{j + 1}") for j in range(n)], axis=1)
    status = column_array(table, "status")
    with np.errstate(invalid="ignore"):
        out = np.max(values, axis=1)
    out = np.where(status != 0, np.inf, out)
    return np.where(np.isnan(out), np.inf, out)


def summary_rows(spec: StudySpec, table: pa.Table) -> list[dict[str, Any]]:
    """Per controller, metric and joint: n, diverged, median, p95, worst and its row."""
    controllers = column_array(table, "controller")
    rows = column_array(table, "row")
    status = column_array(table, "status")
    out = []
    for c in spec.controllers:
        sel = controllers == c
        for m in _metrics_for(spec, c):
            for j in _joints(spec):
                v = column_array(table, f"{m}_j{j}")[sel]
                ok = np.isfinite(v) & (status[sel] == 0)
                vals = v[ok]
                entry = {
                    "controller": c,
                    "metric": m,
                    "joint": j,
                    "unit": UNITS.get(m, ""),
                    "n": int(ok.sum()),
                    "diverged": int((status[sel] != 0).sum()),
                    "median": float(np.median(vals)) if vals.size else math.nan,
                    "p95": float(np.percentile(vals, 95)) if vals.size else math.nan,
                    "worst": float(vals.max()) if vals.size else math.nan,
                    "worst_row": int(rows[sel][ok][np.argmax(vals)]) if vals.size else -1,
                }
                out.append(entry)
    return out


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def summary_table(rows: list[dict[str, Any]]) -> Table:
    """``summary.csv``: the rows of :func:`summary_rows` as a table, one column per key."""
    keys = list(rows[0]) if rows else ["controller", "metric", "joint"]
    return Table.build(keys, ([r[k] for k in keys] for r in rows))


def _tables_md(spec: StudySpec, rows: list[dict[str, Any]]) -> list[str]:
    joints = list(_joints(spec))
    md = []
    for m in spec.summary.metrics:
        sel = [r for r in rows if r["metric"] == m]
        if not sel:
            continue
        cols = [Column("controller"), Column("runs", align="right")]
        cols += [Column("diverged", align="right")]
        cols += [Column(f"j{j} {stat}", align="right") for j in joints for stat in STATISTICS]
        body = []
        for c in spec.controllers:
            cr = {r["joint"]: r for r in sel if r["controller"] == c}
            if not cr:
                continue
            first = cr[joints[0]]
            stats = [cr[j][key] for j in joints for key in STATISTICS]
            body.append([c, first["n"], first["diverged"], *stats])
        md += [f"**{m}** [{UNITS.get(m, '-')}]", "", Table.build(cols, body).to_markdown()]
    return md


def _by_controller(spec: StudySpec, table: pa.Table) -> dict[str, Array]:
    controllers = column_array(table, "controller")
    return {c: np.flatnonzero(controllers == c) for c in spec.controllers}


def _distribution_data(spec: StudySpec, table: pa.Table, index: Mapping[str, Array]):
    data: dict[str, dict[str, Array]] = {}
    status = column_array(table, "status")
    for c, idx in index.items():
        data[c] = {}
        for m in _metrics_for(spec, c):
            for j in _joints(spec):
                v = column_array(table, f"{m}_j{j}")[idx].astype(float)
                data[c][f"{m}_j{j}"] = np.where(status[idx] == 0, v, np.nan)
    return data


def _numeric(values) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _grid_figure(spec: StudySpec, table: pa.Table, index, score: Array):
    from robosmc.studies.plots import grid_heatmap, grid_lines

    label = f"median over samples of max_j {spec.summary.primary}"
    grid = [(p, v) for p, v in spec.grid if _numeric(v)]
    if not grid:
        return None, ""
    g_col = column_array(table, "grid")
    if len(grid) == 1 or len(spec.grid) == 1:
        path, values = grid[0]
        pos = spec.grid_paths.index(path)
        stride = math.prod(len(v) for _, v in spec.grid[pos + 1 :])
        coord = (g_col // stride) % len(values)
        med, p95 = {}, {}
        for c, idx in index.items():
            med[c] = np.array([_median(score[idx][coord[idx] == i]) for i in range(len(values))])
            p95[c] = np.array([_pct(score[idx][coord[idx] == i]) for i in range(len(values))])
        fig = grid_lines(path, values, med, p95, label=f"max_j {spec.summary.primary}")
        note = f"Median and 95th percentile of the score along `{path}`."
        return fig, note
    (xp, xv), (yp, yv) = grid[1], grid[0]
    ix_pos, iy_pos = spec.grid_paths.index(xp), spec.grid_paths.index(yp)

    def coord(pos: int, n: int) -> Array:
        stride = math.prod(len(v) for _, v in spec.grid[pos + 1 :])
        return (g_col // stride) % n

    cx, cy = coord(ix_pos, len(xv)), coord(iy_pos, len(yv))
    maps, div = {}, {}
    for c, idx in index.items():
        z = np.full((len(yv), len(xv)), np.nan)
        d = np.zeros((len(yv), len(xv)), dtype=int)
        for iy in range(len(yv)):
            for ix in range(len(xv)):
                cell = score[idx][(cx[idx] == ix) & (cy[idx] == iy)]
                z[iy, ix] = _median(cell)
                d[iy, ix] = int(np.isinf(cell).sum())
        maps[c], div[c] = z, d
    fig = grid_heatmap(xp, xv, yp, yv, maps, div, label=label)
    pooled = [p for p in spec.grid_paths if p not in (xp, yp)]
    note = f"Median score over the random samples at each (`{xp}`, `{yp}`)"
    note += f", pooled over {', '.join(f'`{p}`' for p in pooled)}." if pooled else "."
    note += " ×k: k samples of the cell diverged; 'div.': most of them did."
    return fig, note


def _median(x: Array) -> float:
    return float(np.median(x)) if x.size else math.nan


def _pct(x: Array) -> float:
    return float(np.percentile(x, 95)) if x.size else math.nan


def _sensitivity(spec: StudySpec, table: pa.Table, index, score: Array):
    from robosmc.studies.plots import sensitivity_figure

    columns: dict[str, Array] = {}  # factor label -> value per row of the table
    for f in spec.random:
        numeric = f.dist.kind != "choice" or _numeric(f.dist.values)
        if not numeric:
            continue
        values = column_array(table, f.name).astype(float)
        if values.ndim == 2:  # a vector factor (q0_offset, initial.q0): its norm
            if f.name == "q0_offset" or f.name.startswith("initial."):
                columns[f"‖{f.name}‖"] = np.linalg.norm(values, axis=1)
            continue
        columns[f.name] = values
    if not columns:
        return None
    factors: dict[str, dict[str, Array]] = {}
    scores_by: dict[str, Array] = {}
    for c, idx in index.items():
        keep = idx[np.isfinite(score[idx])]
        scores_by[c] = score[keep]
        for name, values in columns.items():
            factors.setdefault(name, {})[c] = values[keep]
    return sensitivity_figure(factors, scores_by, label=f"max_j {spec.summary.primary}")


def replay(spec: StudySpec, row: int) -> dict[str, Any]:
    """Rerun ``row`` alone with traces (every sample).

    Returns
    -------
    dict
        ``row``, ``controller``, ``t`` (T,), ``e`` (T, n), ``tau`` (T, n), ``t_stop`` and
        ``metrics`` (metric → (n,)) of the replay.
    """
    from robosmc.sim.simulate import simulate_batch

    scenario = spec.sample_scenario(row)
    res = simulate_batch([scenario], record_every=1)
    assert res.traces is not None and res.t is not None
    return {
        "row": row,
        "controller": scenario.controller.name,
        "t": res.t,
        "e": res.traces["q"][0] - res.traces["q_ref"][0],
        "tau": res.traces["tau"][0],
        "t_stop": float(res.t_stop[0]),
        "metrics": {k: v[0] for k, v in res.metrics.items()},
    }


def write_report(
    spec: StudySpec, out: str | Path, *, progress: bool = True, worst_case: bool = True
) -> Path:
    """Write the summary files and figures of a complete study folder; returns report.md.

    Parameters
    ----------
    spec : StudySpec
        The study.
    out : str or Path
        Its folder, with every row stored.
    progress : bool
        A line on stderr.
    worst_case : bool
        Replay each controller's worst sample and plot its time series.
    """
    from robosmc.plots import save_figure
    from robosmc.studies.plots import distribution_figure, worst_case_figure

    out = Path(out)
    store = ChunkStore(out, spec)
    table = store.load()
    n = robot_dof(spec.base.robot)
    rows = summary_rows(spec, table)
    index = _by_controller(spec, table)
    primary = spec.summary.primary
    score = scores(table, primary, n)
    status = column_array(table, "status")
    all_rows = column_array(table, "row")
    Progress("robosmc sweep", enabled=progress).say("robosmc sweep: writing the summary")

    figures: list[tuple[str, str, str]] = []  # (file, heading, note)
    worst = []
    with atomic_output_dir(out / FIGURE_DIR, prune=True) as stage:  # only the latest figures
        fig = distribution_figure(
            _distribution_data(spec, table, index),
            spec.summary.metrics,
            UNITS,
            title=f"{spec.name}: distributions over {spec.rows_per_controller} runs per "
            "controller",
        )
        save_figure(fig, stage / "distributions.png")
        note = "Boxes: quartiles; whiskers: 5th–95th percentile; white line: median."
        figures.append(("distributions.png", "Distributions", note))
        if spec.grid:
            fig, note = _grid_figure(spec, table, index, score)
            if fig is not None:
                save_figure(fig, stage / "grid.png")
                figures.append(("grid.png", "Over the grid", note))
        if spec.samples and spec.random:
            fig = _sensitivity(spec, table, index, score)
            if fig is not None:
                save_figure(fig, stage / "sensitivity.png")
                note = "The score of each sample against each sampled factor."
                figures.append(("sensitivity.png", "Sensitivity to the random factors", note))
        if worst_case:
            for idx in index.values():
                if not idx.size:
                    continue
                k = idx[int(np.argmax(score[idx]))]
                case = replay(spec, int(all_rows[k]))
                stored = {
                    m: np.array([column_array(table, f"{m}_j{j}")[k] for j in _joints(spec)])
                    for m in case["metrics"]
                }
                agree = all(
                    np.array_equal(stored[m], case["metrics"][m], equal_nan=True) for m in stored
                )
                case.update(score=float(score[k]), diverged=bool(status[k] != 0), agree=agree)
                worst.append(case)
            if worst:
                fig = worst_case_figure(worst, title=f"{spec.name}: worst case per controller")
                save_figure(fig, stage / "worst_case.png")
    atomic_write_text(out / "summary.csv", summary_table(rows).to_csv())
    summary_json = {
        "study": spec.name,
        "n_rows": spec.n_rows,
        "primary": primary,
        "summary": rows,
        "worst": [
            {k: case[k] for k in ("controller", "row", "score", "diverged", "agree", "t_stop")}
            for case in worst
        ],
    }
    atomic_write_text(
        out / "summary.json", json.dumps(summary_json, indent=1, default=float) + "\n"
    )
    text = _report_md(spec, rows, figures, worst, table)
    path = out / "report.md"
    atomic_write_text(path, text)
    return path


def _describe_factor(f) -> str:
    d = f.dist
    if d.kind == "uniform":
        low = d.low[0] if len(d.low) == 1 else list(d.low)
        high = d.high[0] if len(d.high) == 1 else list(d.high)
        text = f"{'log-' if d.log else ''}uniform on [{low}, {high}]"
    elif d.kind == "normal":
        mean = d.mean[0] if len(d.mean) == 1 else list(d.mean)
        std = d.std[0] if len(d.std) == 1 else list(d.std)
        text = f"normal, mean {mean}, std {std}"
    else:
        text = f"one of {list(d.values)}"
    what = {
        "mass_scale": "factor on the true link masses m1, m2"
        + (" (one per link)" if f.per_link else ""),
        "q0_offset": "added to initial.q0 [rad]",
    }.get(f.name)
    return f"`{f.name}`: {text}" + (f" — {what}" if what else "")


def _robot_words(robot) -> str:
    """The robot section in a few words, for every robot kind."""
    if robot.kind == "two_link":
        return (
            f"the two-link arm, model `{robot.model}`, nominal masses "
            f"({robot.m1_nominal:g}, {robot.m2_nominal:g}) kg"
        )
    source = (
        f"`{robot.example}` (example-robot-data)"
        if robot.kind == "example"
        else (f"`{robot.urdf}`")
    )
    return f"the URDF robot {source}, nominal model `{robot.nominal}`"


def _report_md(spec: StudySpec, rows, figures, worst, table) -> str:
    sim = spec.base.sim
    src = spec.source.name if spec.source else "STUDY.toml"
    md = [
        f"# Study {spec.name}",
        "",
        f"{spec.n_rows} closed-loop runs: controllers {', '.join(spec.controllers)}; "
        f"{spec.n_grid} grid point(s) × {spec.n_samples} random sample(s) each. "
        f"T = {sim.t_final:g} s, dt = {sim.dt:g} s, {_robot_words(spec.base.robot)}.",
        "",
    ]
    if spec.grid:
        md += ["Grid (full factorial):", ""]
        md += [f"- `{p}` = {list(v)}" for p, v in spec.grid]
        md.append("")
    if spec.samples:
        md += [
            f"Random samples: {spec.samples}, seed {spec.seed}; sample r draws from "
            f"`numpy.random.SeedSequence({spec.seed}, spawn_key=(r,))` (stored with each row).",
            "",
        ]
        md += [f"- {_describe_factor(f)}" for f in spec.random]
        md.append("")
    md += [
        "Every row is in `chunks/*.parquet` (`pyarrow.parquet.read_table('chunks')`); "
        "`summary.csv` holds the table below.",
        "",
        "## Per controller: median, 95th percentile, worst",
        "",
        *_tables_md(spec, rows),
    ]
    for name, heading, note in figures:
        md += [f"## {heading}", "", note, "", f"![{heading}]({FIGURE_DIR}/{name})", ""]
    if worst:
        md += [
            "## Worst case per controller",
            "",
            f"The sample with the largest max_j {spec.summary.primary} (a diverged one first), "
            "replayed alone with its traces.",
            "",
            "| controller | row | score | diverged | replay agrees with the store |",
            "|---|---:|---:|---|---|",
        ]
        for case in worst:
            md.append(
                f"| {case['controller']} | {case['row']} | {_fmt(case['score'])} | "
                f"{'yes' if case['diverged'] else 'no'} | {'yes' if case['agree'] else 'NO'} |"
            )
        md += [
            "",
            f"![worst case]({FIGURE_DIR}/worst_case.png)",
            "",
            "Rerun any row alone, with every figure of a single run:",
            "",
            "```",
            f"robosmc sweep {src} --out DIR --export-sample ROW",
            "robosmc run DIR/samples/ROW.toml --out DIR/samples/ROW",
            "```",
            "",
        ]
    return "\n".join(md)

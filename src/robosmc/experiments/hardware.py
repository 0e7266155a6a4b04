"""``robosmc hardware``: does the paper's verdict survive real hardware?

The shipped study ``study_hardware.toml`` (``examples/study_hardware.toml``) runs the
paper's four laws with the paper's gains over a full factorial of the non-idealities of
``docs/model.md §7``: control rate × encoder resolution × measurement delay × joint
friction × dq estimator, each cell on the same random samples of the true link masses.
A second, separate set of runs sits at one realistic point (:data:`REALISTIC_POINT`: 1 kHz,
a 2^17-count encoder, the difference-plus-low-pass dq estimator, one control sample of
delay, the study's friction) with more samples, where the paper's two claims are judged
sample by sample (common random numbers across the laws):

1. the proposed law tracks best: the lowest RMS error ``rms`` (``docs/model.md §5``) on
   every joint (:func:`claim_tracking`);
2. its continuous super-twisting part reduces chattering: less chattering than the
   discontinuous SMC and NTSMC on every joint, in each of the three measures of
   ``docs/model.md §5`` — ``chatter_hf`` (RMS of τ above the high-pass cutoff),
   ``chatter_tv`` (total variation of τ per second at the control rate) and
   ``chattering`` (total variation of τ at the plant step) (:func:`claim_chattering`).

A claim *holds* when it holds in at least :data:`HOLD_FRACTION` of the samples. The
report (:func:`run_hardware`) gives, per law, how the error and the three chattering
measures degrade from the ideal cell (10 kHz, ideal encoder, no delay, no friction, exact
dq: the grid's first point) as each factor moves alone, a figure of error and chattering
against the control rate, and the two verdicts, beside the same verdicts at the ideal cell.

Everything but :func:`run_hardware` is pure: numbers in, numbers and text out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc._io import atomic_output_dir, atomic_write_text
from robosmc.config import with_overrides
from robosmc.control.laws import PROPOSED_LAW, label_of
from robosmc.errors import ConfigError
from robosmc.experiments.claims import Claim, claims_json, judge, verdict_of
from robosmc.metrics import METRICS, UNITS
from robosmc.outdir import Job
from robosmc.robots.base import Array
from robosmc.robots.build import robot_dof
from robosmc.studies.spec import StudySpec, load_study
from robosmc.tables import Column, Table

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa
    from matplotlib.figure import Figure

STUDY_FILE = "study_hardware.toml"  # shipped beside this module
RATE_PATH = "sim.control_every"  # the grid path of the control rate
# The realistic point of the verdicts (docs/hardware.md, "The hardware study").
REALISTIC_POINT: dict[str, Any] = {
    "sim.control_every": 10,  # 1 kHz at dt = 1e-4 s
    "sensing.encoder_counts": 2**17,  # [counts/rev]
    "sensing.dq_estimator": "filtered",  # the difference through a first-order low-pass
    "sensing.delay": 1,  # [control samples]
    "friction.scale": 1.0,  # the study's friction set
}
# The grid slice drawn dashed in the rate figure (where the study's grid has it).
HARDWARE_SLICE: dict[str, Any] = {
    "sensing.encoder_counts": 2**16,
    "sensing.delay": 1,
    "friction.scale": 1.0,
    "sensing.dq_estimator": "filtered",
}
DEFAULT_POINT_SAMPLES = 48  # random samples per law at the realistic point
HOLD_FRACTION = 0.9  # a claim holds when it holds in at least this fraction of samples
ERROR_METRIC = "rms"
CHATTER_METRICS = ("chatter_hf", "chatter_tv", "chattering")
REPORT_METRICS = (ERROR_METRIC, *CHATTER_METRICS)
DISCONTINUOUS_LAWS = ("smc", "ntsmc")  # the laws claim 2 compares the proposed law with
FIGURE = "figures/rates.png"
GRID_DIR, POINT_DIR = "grid", "point"
OWN_FILES = ("report.md", "hardware.json", "figures", GRID_DIR, POINT_DIR)


# --------------------------------------------------------------------------- the studies


def study_path() -> Path:
    """Path of the shipped hardware study file."""
    with resources.as_file(resources.files("robosmc.experiments") / STUDY_FILE) as path:
        return Path(path)


def load_hardware_study(
    path: str | Path | None = None,
    *,
    samples: int | None = None,
    t_final: float | None = None,
) -> StudySpec:
    """The hardware study, with its samples per cell or its horizon changed.

    Parameters
    ----------
    path : str or Path, optional
        A study file of the same shape (default: the shipped one, :func:`study_path`). Its
        grid must include :data:`RATE_PATH`; its first grid point is the ideal cell.
    samples : int, optional
        Random samples per grid cell (default: the file's).
    t_final : float, optional
        Horizon of every run [s] (default: the file's).

    Raises
    ------
    ConfigError
        For an invalid file or value, naming the field.
    """
    spec = load_study(path if path is not None else study_path())
    if RATE_PATH not in spec.grid_paths:
        raise ConfigError("grid", f"the hardware study grids {RATE_PATH!r}; this one does not")
    if not set(spec.controllers) >= {PROPOSED_LAW, *DISCONTINUOUS_LAWS}:
        raise ConfigError(
            "study.controllers",
            f"must include {PROPOSED_LAW} and {', '.join(DISCONTINUOUS_LAWS)} (the claims)",
        )
    changes: dict[str, Any] = {}
    flags: dict[str, str] = {}  # a file field's error, named by the flag that set it
    if samples is not None:
        if samples < 1:
            raise ConfigError("--samples", f"must be >= 1, got {samples}")
        changes["samples"] = samples
        flags["random.samples"] = "--samples"
    try:
        if t_final is not None:
            if not (math.isfinite(t_final) and t_final > 0.0):
                raise ConfigError("--t-final", f"must be > 0, got {t_final}")
            flags["sim.t_final"] = "--t-final"
            changes["base"] = with_overrides(spec.base, {"sim.t_final": t_final})
        return spec.with_changes(**changes) if changes else spec
    except ConfigError as exc:
        if exc.field not in flags:
            raise
        raise ConfigError(flags[exc.field], str(exc).split(": ", 1)[1]) from None


def point_study(spec: StudySpec, samples: int = DEFAULT_POINT_SAMPLES) -> StudySpec:
    """The separate runs at :data:`REALISTIC_POINT`: ``spec``'s laws, base and random
    factors, its grid replaced by that one point, ``samples`` samples per law."""
    if samples < 1:
        raise ConfigError("--point-samples", f"must be >= 1, got {samples}")
    grid = tuple((path, (value,)) for path, value in REALISTIC_POINT.items())
    try:
        return spec.with_changes(name=f"{spec.name}-point", grid=grid, samples=samples)
    except ConfigError as exc:  # the limits of random.samples, named by the flag
        if exc.field != "random.samples":
            raise
        raise ConfigError("--point-samples", str(exc).split(": ", 1)[1]) from None


# --------------------------------------------------------------------------- the rows


@dataclass(frozen=True)
class Runs:
    """A study's stored rows as arrays (one entry per row).

    Attributes
    ----------
    controller : array of str (B,)
    grid : array of int (B,)
        The row's grid point.
    sample : array of int (B,)
        The row's random sample.
    ok : array of bool (B,)
        Whether the run completed (it did not diverge).
    metrics : dict
        Metric → (B, n) values per joint (NaN where a run diverged).
    """

    controller: Array
    grid: Array
    sample: Array
    ok: Array
    metrics: Mapping[str, Array]

    @classmethod
    def from_table(cls, table: pa.Table, n: int, names: Sequence[str] = REPORT_METRICS) -> Runs:
        """The rows of a study's Arrow table (:meth:`~robosmc.studies.store.ChunkStore.load`)
        for the joints ``1..n`` and the metrics ``names``."""
        from robosmc.studies.store import column_array

        metrics = {
            m: np.stack(
                [column_array(table, f"{m}_j{j}").astype(float) for j in range(1, n + 1)], axis=1
            )
            for m in names
        }
        return cls(
            controller=column_array(table, "controller"),
            grid=column_array(table, "grid").astype(int),
            sample=column_array(table, "sample").astype(int),
            ok=column_array(table, "status") == 0,
            metrics=metrics,
        )

    def law(self, controller: str, grid: int | None = None) -> tuple[Array, dict[str, Array]]:
        """``(ok (R,), metric → (R, n))`` of one law (and one grid point), by sample."""
        sel = self.controller == controller
        if grid is not None:
            sel &= self.grid == grid
        order = np.argsort(self.sample[sel], kind="stable")
        return self.ok[sel][order], {m: v[sel][order] for m, v in self.metrics.items()}


def cell_index(spec: StudySpec, point: Mapping[str, Any]) -> int | None:
    """The grid point with ``point``'s values and the first value of every other path
    (None when a path or a value of ``point`` is not on the grid)."""
    if not set(point) <= set(spec.grid_paths):
        return None
    g = 0
    for path, values in spec.grid:
        value = point.get(path, values[0])
        if value not in values:
            return None
        g = g * len(values) + values.index(value)
    return g


def cell_score(ok: Array, values: Array) -> tuple[float, int]:
    """A cell's score, the mean over its completed samples of ``max_j values``, and how many
    samples diverged (NaN when all did)."""
    done = values[ok]
    if not done.size:
        return math.nan, int((~ok).sum())
    return float(np.mean(np.max(done, axis=1))), int((~ok).sum())


def control_rate(spec: StudySpec, control_every: int) -> float:
    """The control rate [Hz] of ``control_every`` plant steps of ``spec``'s dt."""
    return 1.0 / (spec.base.sim.dt * control_every)


def _level_text(path: str, value: Any, spec: StudySpec) -> str:
    if path == RATE_PATH:
        return f"{_rate_text(control_rate(spec, value))} control"
    if path == "sensing.encoder_counts":
        if value == 0:
            return "ideal encoder"
        k = math.log2(value)
        return f"2^{k:.0f} counts/rev" if k == int(k) else f"{value} counts/rev"
    if path == "sensing.delay":
        return "no delay" if value == 0 else f"{value}-sample delay"
    if path == "friction.scale":
        if value in (0.0, 1.0):
            return "friction" if value else "no friction"
        return f"friction × {value:g}"
    if path == "sensing.dq_estimator":
        return f"{value} dq"
    return f"{path} = {value}"


def _rate_text(hz: float) -> str:
    return f"{hz / 1e3:g} kHz" if hz >= 1e3 else f"{hz:g} Hz"


def degradation(spec: StudySpec, runs: Runs) -> dict[str, list[dict[str, Any]]]:
    """Per law, each factor level moved alone from the ideal cell (the grid's first point).

    Returns
    -------
    dict
        Law → rows ``{"path", "value", "level", "diverged", "<metric>", "<metric>_ratio"}``,
        the first the ideal cell itself (``path`` None); a metric's value is
        :func:`cell_score` and its ratio that score over the ideal cell's.
    """
    out: dict[str, list[dict[str, Any]]] = {}
    levels: list[tuple[str | None, Any]] = [(None, None)]
    levels += [(p, v) for p, values in spec.grid for v in values[1:]]
    for c in spec.controllers:
        rows, ideal = [], {}
        for path, value in levels:
            g = cell_index(spec, {} if path is None else {path: value})
            ok, metrics = runs.law(c, g)
            row: dict[str, Any] = {
                "path": path,
                "value": value,
                "level": "ideal" if path is None else _level_text(path, value, spec),
                "diverged": int((~ok).sum()),
                "samples": int(ok.size),
            }
            for m in REPORT_METRICS:
                score, _ = cell_score(ok, metrics[m])
                if path is None:
                    ideal[m] = score
                row[m] = score
                row[f"{m}_ratio"] = score / ideal[m] if ideal[m] > 0 else math.nan
            rows.append(row)
        out[c] = rows
    return out


def divergences(spec: StudySpec, runs: Runs) -> dict[str, Any]:
    """Where the grid's runs diverged: per law, among the runs at each level of each factor.

    Returns
    -------
    dict
        ``totals``: law → ``[diverged, runs]`` over the whole grid; ``levels``: a row per
        value of every grid path, in the grid's order,
        ``{"path", "value", "level", "<law>": [diverged, runs]}`` over the runs at that
        value, whatever the other factors' values.
    """
    points = [spec.grid_point(g) for g in range(spec.n_grid)]
    failed = ~runs.ok
    totals = {
        c: [int((failed & (runs.controller == c)).sum()), int((runs.controller == c).sum())]
        for c in spec.controllers
    }
    levels = []
    for path, values in spec.grid:
        at = np.array([points[g][path] for g in runs.grid], dtype=object)
        for value in values:
            row: dict[str, Any] = {
                "path": path,
                "value": value,
                "level": _level_text(path, value, spec),
            }
            for c in spec.controllers:
                sel = (runs.controller == c) & (at == value)
                row[c] = [int((failed & sel).sum()), int(sel.sum())]
            levels.append(row)
    return {"totals": totals, "levels": levels}


def rate_lines(
    spec: StudySpec, runs: Runs, others: Mapping[str, Any]
) -> dict[str, dict[str, Array]] | None:
    """Per law and metric, the cell score along the control-rate axis with the other grid
    paths at ``others`` (their first value where not given); None when ``others`` names a
    value that is not on the grid."""
    rates = dict(spec.grid)[RATE_PATH]
    out: dict[str, dict[str, Array]] = {}
    for c in spec.controllers:
        out[c] = {m: np.full(len(rates), math.nan) for m in REPORT_METRICS}
        for i, every in enumerate(rates):
            g = cell_index(spec, {**others, RATE_PATH: every})
            if g is None:
                return None
            ok, metrics = runs.law(c, g)
            for m in REPORT_METRICS:
                out[c][m][i] = cell_score(ok, metrics[m])[0]
    return out


# --------------------------------------------------------------------------- the claims


@dataclass(frozen=True)
class PointRuns:
    """The runs of one point, per law and random sample (the same samples for every law).

    Attributes
    ----------
    ok : dict
        Law → (R,) whether each sample's run completed.
    metrics : dict
        Law → metric → (R, n) per joint.
    where : str
        The point in words ("1 kHz, 2^17 counts/rev, ...").
    """

    ok: Mapping[str, Array]
    metrics: Mapping[str, Mapping[str, Array]]
    where: str

    @classmethod
    def from_runs(cls, runs: Runs, controllers: Sequence[str], grid: int, where: str):
        """One grid point of ``runs``."""
        ok, metrics = {}, {}
        for c in controllers:
            ok[c], metrics[c] = runs.law(c, grid)
        return cls(ok, metrics, where)

    def values(self, controller: str, metric: str) -> Array:
        """(R, n) values, +inf where the run diverged (it loses every comparison)."""
        v = np.asarray(self.metrics[controller][metric], dtype=float)
        ok = np.asarray(self.ok[controller], dtype=bool)
        return np.where(ok[:, None] & np.isfinite(v), v, np.inf)

    @property
    def n_samples(self) -> int:
        return len(next(iter(self.ok.values())))


def _fraction_lowest(point: PointRuns, metric: str, rivals: Sequence[str]) -> float:
    """The fraction of samples where the proposed law's ``metric`` is below every rival's
    on every joint."""
    me = point.values(PROPOSED_LAW, metric)
    best = np.min(np.stack([point.values(c, metric) for c in rivals]), axis=0)
    wins = np.all(me < best, axis=1)
    return float(np.mean(wins)) if wins.size else math.nan


def _spread(point: PointRuns, controller: str, metric: str) -> str:
    """``mean ± std`` per joint over the completed samples, and the diverged count."""
    v = np.asarray(point.metrics[controller][metric], dtype=float)
    ok = np.asarray(point.ok[controller], dtype=bool)
    parts = []
    for j in range(v.shape[1]):
        done = v[ok, j]
        if done.size:
            parts.append(f"j{j + 1} {np.mean(done):.3g} ± {np.std(done):.2g}")
        else:
            parts.append(f"j{j + 1} n/a")
    diverged = int((~ok).sum())
    return ", ".join(parts) + (f" ({diverged} diverged)" if diverged else "")


def _holds(fraction: float) -> bool:
    return math.isfinite(fraction) and fraction >= HOLD_FRACTION


def claim_tracking(point: PointRuns) -> Claim:
    """Claim 1: the proposed law tracks best — the lowest RMS error on every joint.

    Judged per random sample (every law sees the same one); it holds when it holds in at
    least :data:`HOLD_FRACTION` of the samples.
    """
    rivals = [c for c in point.ok if c != PROPOSED_LAW]
    frac = _fraction_lowest(point, ERROR_METRIC, rivals)
    unit = METRICS[ERROR_METRIC].unit
    lines = [f"{label_of(c)}: RMS e {_spread(point, c, ERROR_METRIC)} {unit}" for c in point.ok]
    holds = _holds(frac)
    text = (
        f"At {point.where}, the proposed law has the lowest RMS error on every joint in "
        f"{frac:.0%} of {point.n_samples} samples — the claim "
        + ("holds." if holds else "does not hold.")
    )
    return Claim(
        "tracking",
        "the proposed law tracks best (lowest RMS error)",
        verdict_of(holds),
        text,
        tuple(lines),
        {"fraction": frac, "samples": point.n_samples, "where": point.where},
    )


def claim_chattering(point: PointRuns) -> Claim:
    """Claim 2: the continuous super-twisting part reduces chattering — less than SMC and
    NTSMC on every joint, in each of the three measures (:data:`CHATTER_METRICS`).

    Judged per random sample; it holds when, for every measure, it holds in at least
    :data:`HOLD_FRACTION` of the samples.
    """
    rivals = [c for c in DISCONTINUOUS_LAWS if c in point.ok]
    fractions = {m: _fraction_lowest(point, m, rivals) for m in CHATTER_METRICS}
    holds = all(_holds(f) for f in fractions.values())
    lines = []
    for m in CHATTER_METRICS:
        for c in (PROPOSED_LAW, *rivals):
            lines.append(f"{m}, {label_of(c)}: {_spread(point, c, m)} {UNITS[m]}")
    per = "; ".join(f"{m} {f:.0%}" for m, f in fractions.items())
    versus = " and ".join(label_of(c) for c in rivals)
    text = (
        f"At {point.where}, the proposed law chatters less than {versus} on every joint in "
        f"this fraction of {point.n_samples} samples: {per} — the claim "
        + ("holds in every measure." if holds else "does not hold in every measure.")
    )
    return Claim(
        "chattering",
        "the continuous super-twisting part reduces chattering (less than SMC and NTSMC)",
        verdict_of(holds),
        text,
        tuple(lines),
        {"fractions": fractions, "samples": point.n_samples, "where": point.where},
    )


HARDWARE_CLAIMS = (claim_tracking, claim_chattering)


def claims(point: PointRuns) -> list[Claim]:
    """Both claims at one point."""
    return judge(HARDWARE_CLAIMS, point)


def point_words(spec: StudySpec, point: Mapping[str, Any]) -> str:
    """A point of the study's factors in words (``1 kHz control, 2^17 counts/rev, ...``)."""
    return ", ".join(_level_text(p, v, spec) for p, v in point.items())


# --------------------------------------------------------------------------- the figure


def rate_figure(
    rates: Sequence[float],
    ideal: Mapping[str, Mapping[str, Array]],
    slice_: Mapping[str, Mapping[str, Array]] | None,
    point: Mapping[str, Mapping[str, float]] | None,
    *,
    point_rate: float,
    slice_label: str,
    title: str = "",
) -> Figure:
    """Error and the three chattering measures against the control rate, one line per law.

    Parameters
    ----------
    rates : sequence of float
        Control rates [Hz].
    ideal : mapping
        Law → metric → score per rate, every other factor ideal (solid lines).
    slice_ : mapping or None
        The same along a hardware slice of the grid (dashed lines).
    point : mapping or None
        Law → metric → the realistic point's mean score (a star at ``point_rate``).
    point_rate : float
        The realistic point's control rate [Hz].
    slice_label : str
        The dashed lines' legend text.
    title : str
        Figure title.
    """
    from robosmc.plots import color_of, new_figure

    fig = new_figure(11.0, 7.0)
    axes = fig.subplots(2, 2).ravel()
    x = np.asarray(rates, dtype=float)
    for ax, m in zip(axes, REPORT_METRICS, strict=True):
        for c in ideal:
            color = color_of(c)
            ax.plot(x, ideal[c][m], "o-", color=color, label=label_of(c))
            if slice_ is not None:
                ax.plot(x, slice_[c][m], "s--", color=color, alpha=0.7, ms=4)
            if point is not None and math.isfinite(point[c][m]):
                ax.plot([point_rate], [point[c][m]], "*", color=color, ms=12, mec="black")
        values = np.concatenate([np.asarray(ideal[c][m], dtype=float) for c in ideal])
        values = values[np.isfinite(values)]
        if values.size and np.all(values > 0):
            ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("control rate [Hz]")
        ax.set_ylabel(f"max_j {m} [{UNITS[m]}]")
        ax.set_title(METRICS[m].description, fontsize="small")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    from matplotlib.lines import Line2D

    handles += [Line2D([], [], color="0.3", ls="-", marker="o")]
    labels += ["every other factor ideal"]
    if slice_ is not None:
        handles += [Line2D([], [], color="0.3", ls="--", marker="s", ms=4)]
        labels += [slice_label]
    if point is not None:
        handles += [Line2D([], [], color="0.3", ls="", marker="*", ms=12, mec="black")]
        labels += ["the realistic point (mean)"]
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- the report


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.3g}"


def _ratio(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.3g}×"


def degradation_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    """One law's :func:`degradation` rows as a table: the ideal cell's values, then each
    level's ratios to them."""
    cols = [Column("cell"), Column("diverged", align="right")]
    cols += [Column(f"{m} [{UNITS[m]}] / ideal", align="right") for m in REPORT_METRICS]
    body = []
    for r in rows:
        div = f"{r['diverged']}/{r['samples']}"
        if r["path"] is None:
            body.append([r["level"], div, *(_fmt(r[m]) for m in REPORT_METRICS)])
        else:
            body.append([r["level"], div, *(_ratio(r[f"{m}_ratio"]) for m in REPORT_METRICS)])
    return Table.build(cols, body)


def divergence_table(spec: StudySpec, table: Mapping[str, Any]) -> Table:
    """:func:`divergences` as a table: a row per factor level, ``diverged/runs`` per law."""
    cols = [Column("level")] + [Column(label_of(c), align="right") for c in spec.controllers]
    body = [
        [r["level"], *(f"{r[c][0]}/{r[c][1]}" for c in spec.controllers)] for r in table["levels"]
    ]
    return Table.build(cols, body)


def _claim_md(claim: Claim) -> list[str]:
    md = [f"**{claim.claim}: {claim.verdict.upper()}.** {claim.text}", ""]
    md += [f"- {line}" for line in claim.evidence]
    return [*md, ""]


def verdict_table(at_point: Sequence[Claim], at_ideal: Sequence[Claim]) -> Table:
    """The verdicts at the realistic point beside those at the ideal cell."""
    cols = [Column("claim"), Column("ideal cell"), Column("realistic point")]
    body = []
    for p, i in zip(at_point, at_ideal, strict=True):
        body.append([p.claim, _verdict_cell(i), _verdict_cell(p)])
    return Table.build(cols, body)


def _verdict_cell(c: Claim) -> str:
    facts = c.facts
    if "fraction" in facts:
        share = f"{facts['fraction']:.0%}"
    else:
        share = ", ".join(f"{m} {f:.0%}" for m, f in facts["fractions"].items())
    return f"{c.verdict} ({share} of {facts['samples']})"


def render_report(
    grid: StudySpec,
    point: StudySpec,
    table: Mapping[str, Sequence[Mapping[str, Any]]],
    at_point: Sequence[Claim],
    at_ideal: Sequence[Claim],
    figure: str | None,
    *,
    dashed: bool = True,
    diverged: Mapping[str, Any] | None = None,
) -> str:
    """The text of ``report.md`` (``figure``: the rate figure's path, ``dashed``: whether it
    draws the :data:`HARDWARE_SLICE` lines, ``diverged``: the grid's :func:`divergences`)."""
    sim = grid.base.sim
    rates = [control_rate(grid, v) for v in dict(grid.grid)[RATE_PATH]]
    md = [
        "# Does the paper's verdict survive real hardware?",
        "",
        f"The paper's four laws ({', '.join(label_of(c) for c in grid.controllers)}) with the "
        f"paper's gains on the paper's arm and disturbance (eq. 18), {grid.n_grid} cells × "
        f"{grid.n_samples} random samples per law ({grid.n_rows} runs), then "
        f"{point.n_samples} samples per law at one realistic point ({point.n_rows} runs). "
        f"T = {sim.t_final:g} s, dt = {sim.dt:g} s, from q(0) = {list(grid.base.initial.q0)}; "
        "the hardware stages are those of docs/model.md §7, the metrics those of §5.",
        "",
        "Grid (full factorial; the first value of each is the ideal cell):",
        "",
    ]
    md += [f"- `{p}` = {list(v)}" for p, v in grid.grid]
    md += ["", "Random factors (the same samples for every law and cell):", ""]
    from robosmc.studies.summary import _describe_factor

    md += [f"- {_describe_factor(f)}" for f in grid.random]
    md += [
        "",
        "## The paper's claims",
        "",
        f"A claim holds when it holds in at least {HOLD_FRACTION:.0%} of the samples "
        "(each sample compares the laws on the same true masses).",
        "",
        verdict_table(at_point, at_ideal).to_markdown(),
        "",
        f"### At the realistic point: {at_point[0].facts['where']}",
        "",
    ]
    for c in at_point:
        md += _claim_md(c)
    md += [f"### At the ideal cell: {at_ideal[0].facts['where']}", ""]
    for c in at_ideal:
        md += _claim_md(c)
    if figure is not None:
        md += [
            "## Error and chattering against the control rate",
            "",
            f"Control rates {', '.join(_rate_text(r) for r in rates)}. Each point is the "
            "mean over the cell's completed samples of the largest joint's value; solid: "
            "every other factor ideal; "
            + (f"dashed: {point_words(grid, HARDWARE_SLICE)}; " if dashed else "")
            + "stars: the realistic point.",
            "",
            f"![error and chattering against the control rate]({figure})",
            "",
        ]
    md += [
        "## Degradation per law",
        "",
        "The ideal cell's values (mean over its samples of the largest joint's value), then "
        "each factor level moved alone from it, as a ratio to the ideal cell. `diverged`: "
        "samples of the cell whose run diverged (left out of the means).",
        "",
    ]
    for c, rows in table.items():
        md += [f"### {label_of(c)}", "", degradation_table(rows).to_markdown(), ""]
    if diverged is not None:
        totals = diverged["totals"]
        lost = sum(t[0] for t in totals.values())
        per_law = "; ".join(f"{label_of(c)} {d} of {r}" for c, (d, r) in totals.items())
        md += [
            "## Where the loops diverge",
            "",
            f"{lost} of the grid's {grid.n_rows} runs diverged within "
            f"{sim.t_final:g} s ({per_law}). Per factor level, the runs at that level "
            "(whatever the other factors) that diverged, of all those at it:",
            "",
            divergence_table(grid, diverged).to_markdown(),
            "",
        ]
    md += [
        "Every run is stored: `grid/` and `point/` are study folders "
        "(`pyarrow.parquet.read_table('grid/chunks')`); `hardware.json` holds the numbers "
        "above.",
        "",
    ]
    return "\n".join(md)


@dataclass(frozen=True)
class HardwareResult:
    """What :func:`run_hardware` wrote and concluded.

    Attributes
    ----------
    out : Path
        The output folder.
    report : Path
        ``report.md``.
    claims : tuple of Claim
        The verdicts at the realistic point.
    ideal_claims : tuple of Claim
        The same at the ideal cell.
    """

    out: Path
    report: Path
    claims: tuple[Claim, ...]
    ideal_claims: tuple[Claim, ...]


def hardware_job(study: str | Path | None = None, spec: StudySpec | None = None) -> Job:
    """The job of ``robosmc hardware`` in its folder (:mod:`robosmc.outdir`): one study
    whatever its settings (its two sweeps refuse other rows), reading ``study`` and the
    files its study ``spec`` reads (a base scenario, a URDF)."""
    from robosmc.studies.store import study_inputs

    inputs = (Path(study).resolve(),) if study is not None else ()
    also = study_inputs(spec) if spec is not None and study is not None else ()
    return Job("hardware", "hardware", (*inputs, *also), "the hardware study")


def check_out(
    out: str | Path, study: str | Path | None = None, spec: StudySpec | None = None
) -> Path:
    """Refuse an ``--out`` that holds anything this command did not write (names ``--out``).

    The checks of every output folder (:func:`robosmc.outdir.check_before`: the path,
    another job's folder, the study file inside it, the lock), then the folder's entries:
    only :data:`OWN_FILES` (and the leftovers of a killed run, which the next one
    removes), each of its kind. Writes nothing.
    """
    from robosmc.outdir import check_before, check_entries, is_leftover

    job = hardware_job(study, spec)
    out = check_before(out, job)
    if out.is_dir():
        foreign = sorted(
            p.name
            for p in out.iterdir()
            if p.name not in OWN_FILES and not _bookkeeping(p.name) and not is_leftover(p)
        )
        if foreign:
            raise ConfigError(
                "--out", f"{out} holds files robosmc hardware did not write: {foreign[0]!r}"
            )
        check_entries(out, ("report.md", "hardware.json"), ("figures", GRID_DIR, POINT_DIR))
    return out


def _bookkeeping(name: str) -> bool:
    from robosmc.outdir import LOCK, MANIFEST

    return name in (LOCK, MANIFEST)


def run_hardware(
    out: str | Path,
    *,
    study: str | Path | None = None,
    samples: int | None = None,
    point_samples: int | None = None,
    t_final: float | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> HardwareResult:
    """Run (or resume) the hardware study and its realistic point; write ``report.md``.

    Parameters
    ----------
    out : str or Path
        Output folder: ``report.md``, ``hardware.json``, ``figures/rates.png`` and the two
        study folders ``grid/`` and ``point/`` (each resumable as ``robosmc sweep``'s).
    study : str or Path, optional
        A study file of the same shape (default: the shipped ``study_hardware.toml``).
    samples : int, optional
        Random samples per grid cell (default: the file's).
    point_samples : int, optional
        Random samples per law at the realistic point (default
        :data:`DEFAULT_POINT_SAMPLES`).
    t_final : float, optional
        Horizon of every run [s] (default: the file's).
    workers : int, optional
        Dask LocalCluster worker processes (default: the CPU count).
    progress : bool
        Progress on stderr.

    Raises
    ------
    ConfigError
        For a bad input, naming the field, before anything is run or written.
    """
    from robosmc.outdir import claim
    from robosmc.studies.run import check_run_settings
    from robosmc.studies.store import check_study_folder

    grid = load_hardware_study(study, samples=samples, t_final=t_final)
    point = point_study(grid, DEFAULT_POINT_SAMPLES if point_samples is None else point_samples)
    if workers is not None and workers < 1:
        raise ConfigError("--workers", f"must be >= 1, got {workers}")
    check_run_settings(None, workers)  # too many workers, a bad worker timeout: first
    out = check_out(out, study, grid)
    check_study_folder(grid, out / GRID_DIR)
    check_study_folder(point, out / POINT_DIR)
    with claim(out, hardware_job(study, grid), verify=lambda: check_out_locked(out)):
        return _run_locked(out, grid, point, workers, progress)


def check_out_locked(out: Path) -> None:
    """:func:`check_out`'s entry checks, again under the folder's lock."""
    from robosmc.outdir import check_entries

    check_entries(out, ("report.md", "hardware.json"), ("figures", GRID_DIR, POINT_DIR))


def _run_locked(out: Path, grid: StudySpec, point: StudySpec, workers, progress) -> HardwareResult:
    """:func:`run_hardware`'s work, in its folder ``out``, whose lock it holds."""
    from robosmc.plots import save_figure
    from robosmc.studies.run import run_study
    from robosmc.studies.store import ChunkStore

    n = robot_dof(grid.base.robot)
    tables = {}
    for spec, folder in ((grid, GRID_DIR), (point, POINT_DIR)):
        run_study(spec, out / folder, workers=workers, progress=progress, report=False)
        tables[folder] = Runs.from_table(ChunkStore(out / folder, spec).load(), n)
    runs, at = tables[GRID_DIR], tables[POINT_DIR]
    ideal_point = {p: v[0] for p, v in grid.grid}
    at_ideal = claims(
        PointRuns.from_runs(runs, grid.controllers, 0, point_words(grid, ideal_point))
    )
    at_point = claims(
        PointRuns.from_runs(at, point.controllers, 0, point_words(grid, REALISTIC_POINT))
    )
    table = degradation(grid, runs)
    lost = divergences(grid, runs)
    rates = [control_rate(grid, v) for v in dict(grid.grid)[RATE_PATH]]
    means = {
        c: {m: cell_score(*_pair(at, c, m))[0] for m in REPORT_METRICS} for c in point.controllers
    }
    slice_ = rate_lines(grid, runs, HARDWARE_SLICE)
    with atomic_output_dir(out / "figures", prune=True) as stage:
        fig = rate_figure(
            rates,
            rate_lines(grid, runs, {}),
            slice_,
            means,
            point_rate=control_rate(grid, REALISTIC_POINT[RATE_PATH]),
            slice_label=point_words(grid, HARDWARE_SLICE),
            title="Tracking error and chattering against the control rate",
        )
        save_figure(fig, stage / Path(FIGURE).name)
    data = {
        "grid": {"study": grid.name, "rows": grid.n_rows, "fingerprint": grid.fingerprint},
        "point": {
            "study": point.name,
            "rows": point.n_rows,
            "where": dict(REALISTIC_POINT),
            "fingerprint": point.fingerprint,
        },
        "claims": claims_json(at_point),
        "ideal_claims": claims_json(at_ideal),
        "degradation": table,
        "divergences": lost,
        "point_means": means,
    }
    atomic_write_text(out / "hardware.json", json.dumps(data, indent=1, default=float) + "\n")
    path = out / "report.md"
    atomic_write_text(
        path,
        render_report(
            grid,
            point,
            table,
            at_point,
            at_ideal,
            FIGURE,
            dashed=slice_ is not None,
            diverged=lost,
        ),
    )
    return HardwareResult(out, path, tuple(at_point), tuple(at_ideal))


def _pair(runs: Runs, controller: str, metric: str) -> tuple[Array, Array]:
    ok, metrics = runs.law(controller, 0)
    return ok, metrics[metric]

"""The analysis and the report of ``robosmc paper``: the paper's numbers beside ours.

The experiment itself (planning, running, writing the files) is
:mod:`robosmc.experiments.paper_run`; this module holds what it compares against and
what it concludes, as data:

- :class:`PaperRun` and :class:`RunTable`: every run of the experiment, one typed row
  each (law, start ``q0`` as a tuple, model, step, metrics per joint), selected with
  :meth:`RunTable.where` and :meth:`RunTable.get`; :class:`PaperResults` the table with
  the experiment's horizon and steps;
- :data:`PAPER_TABLE2` and :data:`PAPER_METRICS`: the paper's Table 2 as printed, and
  the metrics it reports;
- :func:`estimate_quality`: how well the proposed law's d̂ follows the disturbance d;
- :data:`CLAIMS`: one small function per claim of the paper, each returning its verdict
  computed from the numbers (a :class:`~robosmc.experiments.claims.Claim`);
  :func:`claims` applies them all;
- :func:`render_report`: the markdown text of ``report.md``.

Everything here is pure: numbers in, numbers and text out, nothing written to disk.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc.control.laws import PROPOSED_LAW, label_of
from robosmc.experiments.claims import VERDICT_WORDS, Claim, Verdict, judge, verdict_of
from robosmc.experiments.paper import FIGURE_START, PAPER_CONTROLLERS, PAPER_STARTS, TABLE_START
from robosmc.metrics import ESTIMATE_SETTLE_TIME, METRICS, TABLE_METRICS, rms
from robosmc.tables import Column, Table

if TYPE_CHECKING:
    from robosmc.sim.result import SimResult

ESTIMATING_LAW = PROPOSED_LAW
PAPER_T_FINAL = 20.0  # [s] the paper's horizon
PAPER_DT = 1e-4  # [s] the paper's step (inferred from l2/rms ≈ 447, docs/model.md §5)
RIPPLE_PERIOD = 0.01  # [s] period of the 100 Hz term of eq. 18
PHYSICAL, PAPER_LITERAL = "physical", "paper_literal"

# The paper's Table 2 as printed (caption: q1(0) = 0.2, q2(0) = 2). Its "IAE" and "ITAE"
# are sums without dt (docs/model.md §5), i.e. our iae_sum and itae_sum.
PAPER_TABLE2: dict[str, dict[int, dict[str, float]]] = {
    "ctc": {
        1: {"rms": 0.0923, "l2": 41.2572, "iae_sum": 4.3737e3, "itae_sum": 1.2118e8},
        2: {"rms": 0.0441, "l2": 22.2635, "iae_sum": 2.5851e3, "itae_sum": 4.5228e7},
    },
    "smc": {
        1: {"rms": 0.1430, "l2": 63.9588, "iae_sum": 6.9782e3, "itae_sum": 4.9020e8},
        2: {"rms": 0.0784, "l2": 35.0708, "iae_sum": 3.3289e3, "itae_sum": 1.8469e7},
    },
    "ntsmc": {
        1: {"rms": 0.1376, "l2": 61.5485, "iae_sum": 7.2406e3, "itae_sum": 5.0729e7},
        2: {"rms": 0.0799, "l2": 35.7276, "iae_sum": 3.8895e3, "itae_sum": 2.3393e7},
    },
    "stismc": {
        1: {"rms": 0.0390, "l2": 21.0201, "iae_sum": 2.2565e3, "itae_sum": 8.1910e6},
        2: {"rms": 0.0210, "l2": 15.2050, "iae_sum": 0.9820e3, "itae_sum": 3.2210e6},
    },
}
PAPER_METRICS: tuple[str, ...] = ("rms", "l2", "iae_sum", "itae_sum")
JOINTS = (1, 2)  # the two-link arm's joints, as numbered in the paper


def start_key(q0: Iterable[float]) -> str:
    """The label of a start in ``metrics.json`` and the report, e.g. ``"q0=(1.0, 1.5)"``.

    Examples
    --------
    >>> start_key((1.0, 1.5))
    'q0=(1.0, 1.5)'
    """
    return "q0=(" + ", ".join(repr(float(x)) for x in q0) + ")"


# --------------------------------------------------------------------------- the runs


@dataclass(frozen=True)
class PaperRun:
    """One run of the experiment: what it was and its numbers.

    Attributes
    ----------
    controller : str
        The law.
    q0 : tuple of float
        The start q(0) [rad]; dq(0) = 0.
    model : str
        ``"physical"`` or ``"paper_literal"``.
    dt : float
        Its step [s].
    metrics : mapping
        Metric name → one value per joint (None where nothing was scored), as
        :func:`robosmc.metrics.summary`; empty for a run that diverged.
    estimate : mapping or None
        :func:`estimate_quality` of the run (the estimating law only).
    scenario : mapping or None
        The complete scenario as a dict.
    diverged : str or None
        Why the run stopped, for a run that diverged.
    """

    controller: str
    q0: tuple[float, ...]
    model: str
    dt: float
    metrics: Mapping[str, tuple[float | None, ...]]
    estimate: Mapping[str, Any] | None = None
    scenario: Mapping[str, Any] | None = None
    diverged: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "q0", tuple(float(x) for x in self.q0))

    def value(self, metric: str, joint: int) -> float | None:
        """The metric of joint ``joint`` (1-based)."""
        return self.metrics[metric][joint - 1]

    def per_joint(self) -> dict[str, dict[str, float | None]]:
        """Joint (``"1"``, ``"2"``) → metric → value, the nesting of ``metrics.json``."""
        n = len(next(iter(self.metrics.values()))) if self.metrics else 0
        return {str(j + 1): {k: v[j] for k, v in self.metrics.items()} for j in range(n)}


@dataclass(frozen=True)
class RunTable:
    """The runs of an experiment, selected by field values."""

    runs: tuple[PaperRun, ...] = ()

    def __iter__(self) -> Iterator[PaperRun]:
        return iter(self.runs)

    def __len__(self) -> int:
        return len(self.runs)

    def where(self, **match: Any) -> RunTable:
        """The runs whose fields equal every ``match`` (``q0`` compared as a tuple).

        Examples
        --------
        >>> t = RunTable((PaperRun("ctc", (1, 2), "physical", 0.1, {}),))
        >>> len(t.where(q0=[1.0, 2.0])), len(t.where(controller="smc"))
        (1, 0)
        """
        if "q0" in match:
            match["q0"] = tuple(float(x) for x in match["q0"])
        return RunTable(
            tuple(r for r in self.runs if all(getattr(r, k) == v for k, v in match.items()))
        )

    def get(self, **match: Any) -> PaperRun:
        """The one run matching ``match``; KeyError when none or several match."""
        found = self.where(**match).runs
        if len(found) != 1:
            raise KeyError(f"{len(found)} runs match {match}")
        return found[0]


@dataclass(frozen=True)
class PaperResults:
    """The experiment's runs with its horizon and steps (the input of every claim).

    Attributes
    ----------
    runs : RunTable
        Every run: the main ones (physical model, step ``dt``, both starts), the
        refinement ones (step ``refine_dt``, the figures' start) and the
        ``paper_literal`` ones.
    t_final : float
        Horizon T [s].
    dt : float
        Step [s] of the main runs.
    refine_dt : float or None
        Step [s] of the refinement runs; None when the check was skipped.
    """

    runs: RunTable
    t_final: float
    dt: float
    refine_dt: float | None = None

    @property
    def n_samples(self) -> int:
        """N + 1, the samples of each main run."""
        return round(self.t_final / self.dt) + 1

    @property
    def main(self) -> RunTable:
        """The main runs: physical model at step ``dt``."""
        return self.runs.where(model=PHYSICAL, dt=self.dt)

    @property
    def refined(self) -> RunTable:
        """The refinement runs (empty when skipped)."""
        if self.refine_dt is None:
            return RunTable()
        return self.runs.where(model=PHYSICAL, dt=self.refine_dt)

    @property
    def literal(self) -> RunTable:
        """The ``paper_literal`` runs."""
        return self.runs.where(model=PAPER_LITERAL)

    def value(self, controller: str, q0: Sequence[float], joint: int, metric: str = "rms"):
        """One metric of one main run."""
        return self.main.get(controller=controller, q0=q0).value(metric, joint)


def estimate_quality(
    result: SimResult, d_hat_error_rms: list[float | None]
) -> dict[str, Any] | None:
    """How well the disturbance estimate d̂ of one run follows the lumped disturbance d.

    Parameters
    ----------
    result : SimResult
        A run of the estimating law (``result.d_hat`` is not None for it).
    d_hat_error_rms : list of float or None
        Per joint, RMS of d̂ − d after :data:`~robosmc.metrics.ESTIMATE_SETTLE_TIME`, as
        computed by :func:`robosmc.metrics.summary` (None where nothing was scored).

    Returns
    -------
    dict or None
        ``settle_time`` [s]; per joint ``d_hat_error_rms``, ``d_rms`` (RMS of d itself
        after the settling time), ``relative_error`` (their ratio; None where d is zero)
        and ``ripple_averaged_error_rms`` (RMS of d̂ − d averaged over one
        :data:`RIPPLE_PERIOD` of the 100 Hz term of eq. 18; None where the run is too
        short or too coarse for that). None when the run has no estimate, ends before the
        settling time, or a joint's error was not scored.
    """
    settled = result.t >= ESTIMATE_SETTLE_TIME
    if result.d_hat is None or not np.any(settled) or None in d_hat_error_rms:
        return None
    err = result.d_hat[settled] - result.d[settled]
    d_rms = rms(result.d[settled])
    out = {
        "settle_time": ESTIMATE_SETTLE_TIME,
        "d_hat_error_rms": list(d_hat_error_rms),
        "d_rms": [float(x) for x in d_rms],
        "relative_error": [
            float(a / b) if b > 0 else None for a, b in zip(d_hat_error_rms, d_rms, strict=True)
        ],
        "ripple_averaged_error_rms": None,
    }
    width = round(RIPPLE_PERIOD / result.dt)
    if 1 < width < err.shape[0]:
        c = np.cumsum(np.vstack([np.zeros((1, err.shape[1])), err]), axis=0)
        mean = (c[width:] - c[:-width]) / width
        out["ripple_averaged_error_rms"] = [float(x) for x in rms(mean)]
    return out


# --------------------------------------------------------------------------- claims


def _fmt(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _order_text(order: list[str], values: Mapping[str, float]) -> str:
    return " < ".join(f"{label_of(c)} {_fmt(values[c], 3)}" for c in order)


def _paper_ranking(joint: int) -> list[str]:
    return sorted(PAPER_CONTROLLERS, key=lambda c: PAPER_TABLE2[c][joint]["rms"])


def _values(res: PaperResults, q0, joint: int, metric: str) -> dict[str, float]:
    return {c: res.value(c, q0, joint, metric) for c in PAPER_CONTROLLERS}


def _sorted(values: Mapping[str, float]) -> list[str]:
    return sorted(PAPER_CONTROLLERS, key=values.__getitem__)


def claim_ranking(res: PaperResults) -> Claim:
    """The proposed law tracks best (Table 2): smallest RMS error everywhere.

    Also reports the margin over the best other law, whether the order of all four
    matches the paper's, and whether NTSMC beats SMC and CTC as the paper's text says.
    """
    laws, me = PAPER_CONTROLLERS, ESTIMATING_LAW
    lines, first_everywhere, same_order = [], True, True
    for q0 in PAPER_STARTS:
        for j in JOINTS:
            values = _values(res, q0, j, "rms")
            order = _sorted(values)
            first_everywhere &= order[0] == me
            same_order &= order == _paper_ranking(j)
            lines.append(
                f"{start_key(q0)}, RMS e{j}: {_order_text(order, values)} {METRICS['rms'].unit}"
            )
    for j in JOINTS:
        paper_values = {c: PAPER_TABLE2[c][j]["rms"] for c in laws}
        lines.append(
            f"the paper, RMS e{j}: {_order_text(_paper_ranking(j), paper_values)} "
            f"{METRICS['rms'].unit}"
        )
    fig_key = start_key(FIGURE_START)
    margins = []
    for j in JOINTS:
        ours = _values(res, FIGURE_START, j, "rms")
        best_other = min(ours[c] for c in laws if c != me)
        paper_other = min(PAPER_TABLE2[c][j]["rms"] for c in laws if c != me)
        mine = ours[me]
        margins.append(
            (
                best_other / mine if mine > 0 else math.inf,
                paper_other / PAPER_TABLE2[me][j]["rms"],
            )
        )
        lines.append(
            f"margin on e{j} (best other law's RMS / the proposed law's): ours from {fig_key} "
            f"{margins[-1][0]:.3g}, the paper's {margins[-1][1]:.3g}"
        )
    nts_better = all(
        res.value("ntsmc", FIGURE_START, j)
        < min(res.value(c, FIGURE_START, j) for c in ("ctc", "smc"))
        for j in JOINTS
    )
    text = (
        "The proposed law has the smallest RMS error on both joints from both starts — "
        "this agrees with the paper."
        if first_everywhere
        else "The proposed law does NOT have the smallest RMS error everywhere — this "
        "disagrees with the paper."
    )
    text += (
        f" From the figures' start {fig_key} the best other law's RMS is "
        f"{margins[0][0]:.3g}× / {margins[1][0]:.3g}× the proposed law's (e1 / e2); in the "
        f"paper {margins[0][1]:.3g}× / {margins[1][1]:.3g}×"
        + (" — our margin is much smaller." if max(m[0] / m[1] for m in margins) < 0.75 else ".")
    )
    text += (
        " The full order of the four laws matches the paper's on every joint and start."
        if same_order
        else " The order of the other three laws differs from the paper's."
    )
    text += (
        " The paper's text says NTSMC tracks better than SMC and CTC (its own Table 2 says "
        f"otherwise); from q(0) = {FIGURE_START} our NTSMC "
        + ("does" if nts_better else "does not")
        + " have a smaller RMS error than both on both joints."
    )
    return Claim(
        "ranking",
        "the proposed law tracks best (Table 2)",
        verdict_of(first_everywhere),
        text,
        tuple(lines),
        {"same_order_as_paper": bool(same_order)},
    )


def claim_minimum_torque(res: PaperResults) -> Claim:
    """The proposed law needs the minimum control torque: smallest peak and RMS τ."""
    lines, minimal = [], True
    unit = METRICS["tau_max"].unit
    for q0 in PAPER_STARTS:
        for j in JOINTS:
            for m, what in (("tau_max", "peak |τ|"), ("tau_rms", "RMS τ")):
                vals = _values(res, q0, j, m)
                order = _sorted(vals)
                rank = order.index(ESTIMATING_LAW) + 1
                minimal &= rank == 1
                lines.append(
                    f"{start_key(q0)}, joint {j}, {what}: {label_of(ESTIMATING_LAW)} ranks "
                    f"{rank} of {len(order)} ({_order_text(order, vals)} {unit})"
                )
    text = (
        "The proposed law has the smallest peak and RMS torque on every joint from "
        "both starts — this agrees with the paper."
        if minimal
        else "The proposed law does NOT have the smallest peak and RMS torque on "
        "every joint and start — the paper's 'minimum control torque among all "
        "controllers' does not hold here (see the ranks below)."
    )
    return Claim(
        "minimum_torque",
        "the proposed law needs the minimum control torque of all laws",
        verdict_of(minimal),
        text,
        tuple(lines),
    )


def claim_chattering(res: PaperResults) -> Claim:
    """The continuous super-twisting control reduces chattering (total variation of τ)."""
    lines, least, below_smc = [], True, True
    dt, unit = res.dt, METRICS["chattering"].unit
    for q0 in PAPER_STARTS:
        for j in JOINTS:
            vals = _values(res, q0, j, "chattering")
            order = _sorted(vals)
            least &= order[0] == ESTIMATING_LAW
            below_smc &= vals[ESTIMATING_LAW] < vals["smc"]
            lines.append(
                f"{start_key(q0)}, joint {j}, TV at dt = {dt:g} s: {_order_text(order, vals)} "
                f"{unit}"
            )
    if res.refine_dt is not None:
        fine = res.refined
        for j in JOINTS:
            vals = {c: fine.get(controller=c).value("chattering", j) for c in PAPER_CONTROLLERS}
            lines.append(
                f"{start_key(FIGURE_START)}, joint {j}, TV at dt = {res.refine_dt:g} s: "
                f"{_order_text(_sorted(vals), vals)} {unit}"
            )
    text = (
        f"Chattering index (total variation of τ, computed at dt = {dt:g} s): the proposed "
        "law's torque is "
        + ("the least" if least else "NOT the least")
        + " chattering of the four on every joint and start, and "
        + ("below" if below_smc else "NOT below")
        + " that of the discontinuous boundary-layer SMC — the paper's claim that the "
        "continuous super-twisting term reduces chattering "
        + ("holds." if least else "does not hold in this measure.")
    )
    return Claim(
        "chattering",
        "the continuous super-twisting control reduces chattering",
        verdict_of(least),
        text,
        tuple(lines),
        {"below_smc": bool(below_smc), "dt": dt},
    )


def claim_estimation(res: PaperResults) -> Claim:
    """Figs 8–9 clearly show disturbance estimation: d̂ follows d within 50 % RMS."""
    lines, rel_max = [], []
    unit = METRICS["d_hat_error_rms"].unit
    estimates = [res.main.get(controller=ESTIMATING_LAW, q0=q0).estimate for q0 in PAPER_STARTS]
    for q0, q in zip(PAPER_STARTS, estimates, strict=True):
        if q is None:
            continue
        for j in JOINTS:
            rel = q["relative_error"][j - 1]
            rel_max.append(math.inf if rel is None else rel)
            rel_text = "n/a" if rel is None else f"{rel:.1%}"
            avg = q["ripple_averaged_error_rms"]
            lines.append(
                f"{start_key(q0)}, joint {j}: RMS(d̂ − d) after {q['settle_time']:g} s = "
                f"{_fmt(q['d_hat_error_rms'][j - 1], 3)} {unit}, RMS(d) = "
                f"{_fmt(q['d_rms'][j - 1], 3)} {unit} (relative {rel_text})"
                + (
                    f"; averaged over one {RIPPLE_PERIOD * 1e3:g} ms period of the 100 Hz "
                    f"term the error is {_fmt(avg[j - 1], 3)} {unit}"
                    if avg is not None
                    else ""
                )
            )
    verdict: Verdict
    if rel_max:
        worst = max(rel_max)
        ripple_dominates = all(
            q["ripple_averaged_error_rms"] is not None
            and max(q["ripple_averaged_error_rms"]) < 0.5 * min(q["d_hat_error_rms"])
            for q in estimates
            if q is not None
        )
        text = (
            f"d̂ = −v follows the lumped disturbance d with a relative RMS error of at most "
            f"{worst:.1%} after {ESTIMATE_SETTLE_TIME:g} s (we count the claim as holding "
            "below 50 %). "
            + (
                "Most of the residual is the 100 Hz part of d, which d̂ does not follow "
                "(the 10 ms-averaged error is far smaller): the paper's 'clearly shows "
                "disturbance estimation' holds for the slow part of d."
                if ripple_dominates
                else "Part of the residual is slow, not only the 100 Hz ripple."
            )
        )
        verdict = verdict_of(worst < 0.5)
    else:
        text = (
            f"Not assessed: the horizon ({res.t_final:g} s) ends before the estimate is "
            f"scored (after {ESTIMATE_SETTLE_TIME:g} s)."
        )
        verdict = "not assessed"
    return Claim(
        "estimation", "Figs 8–9 clearly show disturbance estimation", verdict, text, tuple(lines)
    )


def claim_which_start(res: PaperResults) -> Claim:
    """Table 2 was computed from its caption's start: which start its magnitudes resemble."""
    laws = PAPER_CONTROLLERS
    dist = {}
    for q0 in PAPER_STARTS:
        logs = [
            abs(math.log10(max(res.value(c, q0, j), 1e-300) / PAPER_TABLE2[c][j]["rms"]))
            for c in laws
            for j in JOINTS
        ]
        dist[q0] = float(np.mean(logs))
    closer = min(dist, key=dist.__getitem__)
    lines = [
        f"{start_key(q0)}: mean |log10(our RMS / paper's RMS)| over {len(laws)} laws × "
        f"{len(JOINTS)} joints = {v:.3f} (a typical factor of {10**v:.3g})"
        for q0, v in dist.items()
    ]
    comparable = (res.t_final, res.dt) == (PAPER_T_FINAL, PAPER_DT)
    names = ("rms", "iae_sum") if comparable else ("rms",)
    for c in laws:
        ratios = []
        for j in JOINTS:
            paper = PAPER_TABLE2[c][j]
            ratios += [
                f"{m} e{j} {res.value(c, FIGURE_START, j, m) / paper[m]:.3g}" for m in names
            ]
        lines.append(
            f"{start_key(FIGURE_START)}, {label_of(c)}, ours / paper's: " + ", ".join(ratios)
        )
    if not comparable:
        lines.append(
            f"(our T = {res.t_final:g} s, dt = {res.dt:g} s differ from the paper's, so the "
            "sums over samples are not compared)"
        )
    text = f"The paper's Table 2 magnitudes resemble our runs from {start_key(closer)}" + (
        ", the figures' start, not the start its caption names: from the "
        "caption's start, which lies on the trajectory, every error is far smaller."
        if closer == FIGURE_START
        else ", the start its caption names."
    )
    return Claim(
        "which_start",
        f"Table 2 was computed from q(0) = {TABLE_START} (its caption)",
        verdict_of(closer == TABLE_START),
        text,
        tuple(lines),
        {"closer_start": list(closer)},
    )


def claim_l2_rms_ratio(res: PaperResults) -> Claim:
    """Table 2 is self-consistent: ``l2 = rms · sqrt(N + 1)`` in the paper's and in ours."""
    paper_n = round(PAPER_T_FINAL / PAPER_DT) + 1
    expected = math.sqrt(paper_n)
    consistent, broken = [], []
    for c in PAPER_CONTROLLERS:
        for j in JOINTS:
            ratio = PAPER_TABLE2[c][j]["l2"] / PAPER_TABLE2[c][j]["rms"]
            item = f"{label_of(c)} e{j}: {ratio:.1f}"
            (consistent if abs(ratio / expected - 1.0) < 0.01 else broken).append(item)
    n = res.n_samples
    ours = max(
        (
            abs(r.value("l2", j) / (r.value("rms", j) * math.sqrt(n)) - 1.0)
            for r in res.main
            for j in range(1, len(r.metrics["rms"]) + 1)
            if r.value("rms", j) > 0
        ),
        default=0.0,
    )
    text = (
        f"With T = {PAPER_T_FINAL:g} s and dt = {PAPER_DT:g} s, l2 / rms must be "
        f"sqrt({paper_n}) = {expected:.1f}. In the paper's Table 2 it is (within 1 %) "
        f"for {', '.join(consistent) or 'no row'}, but not for "
        f"{', '.join(broken) or 'any row'}: the paper's table is not self-consistent"
        + ("" if broken else " — no, it is")
        + f". Ours is: l2 / (rms · sqrt({n})) − 1 is at most {ours:.1e}."
    )
    return Claim(
        "l2_rms_ratio",
        "Table 2 is self-consistent (l2 = rms · sqrt(N + 1))",
        verdict_of(not broken),
        text,
        (),
        {
            "paper_consistent": consistent,
            "paper_inconsistent": broken,
            "ours_max_deviation": ours,
        },
    )


CLAIMS: tuple[Callable[[PaperResults], Claim], ...] = (
    claim_ranking,
    claim_minimum_torque,
    claim_chattering,
    claim_estimation,
    claim_which_start,
    claim_l2_rms_ratio,
)


def claims(res: PaperResults) -> list[Claim]:
    """Every claim of :data:`CLAIMS` applied to the experiment's results, in that order."""
    return judge(CLAIMS, res)


# --------------------------------------------------------------------------- data


def metrics_json(res: PaperResults) -> dict[str, dict[str, dict[str, dict]]]:
    """The main runs nested start label → law → joint → metric (``metrics.json``)."""
    return {
        start_key(q0): {
            c: res.main.get(controller=c, q0=q0).per_joint() for c in PAPER_CONTROLLERS
        }
        for q0 in PAPER_STARTS
    }


def refinement_json(res: PaperResults) -> dict[str, Any] | None:
    """The dt-refinement check: per law the main and the refined values of a few metrics."""
    if res.refine_dt is None:
        return None
    out: dict[str, Any] = {
        "q0": list(FIGURE_START),
        "dt": res.dt,
        "refine_dt": res.refine_dt,
        "controllers": {},
        "scenarios": {},
    }
    for c in PAPER_CONTROLLERS:
        coarse = res.main.get(controller=c, q0=FIGURE_START)
        fine = res.refined.get(controller=c, q0=FIGURE_START)
        names = ["rms", "tau_max", "chattering"]
        names += ["d_hat_error_rms"] if "d_hat_error_rms" in fine.metrics else []
        out["controllers"][c] = {
            name: {"dt": list(coarse.metrics[name]), "refine_dt": list(fine.metrics[name])}
            for name in names
        }
        out["scenarios"][c] = fine.scenario
    out["max_rms_change"] = max(
        (
            abs(b / a - 1.0)
            for r in out["controllers"].values()
            for a, b in zip(r["rms"]["dt"], r["rms"]["refine_dt"], strict=True)
            if a > 0
        ),
        default=0.0,
    )
    return out


def literal_json(res: PaperResults) -> dict[str, Any]:
    """The ``paper_literal`` side runs: RMS per law, or why it diverged."""
    runs = [res.literal.get(controller=c) for c in PAPER_CONTROLLERS]
    return {
        "q0": list(FIGURE_START),
        "dt": res.dt,
        "controllers": {
            r.controller: {"diverged": r.diverged}
            if r.diverged is not None
            else {"rms": list(r.metrics["rms"])}
            for r in runs
        },
        "scenarios": {r.controller: r.scenario for r in runs},
    }


# --------------------------------------------------------------------------- report


def _robot_text(res: PaperResults) -> str:
    robot = (res.main.runs[0].scenario or {}).get("robot", {})
    if not {"m1", "m2", "m1_nominal", "m2_nominal"} <= set(robot):
        return "physical two-link model (docs/model.md §1)"
    return (
        "physical two-link model (docs/model.md §1), true masses "
        f"m1 = {robot['m1']:g} kg, m2 = {robot['m2']:g} kg vs nominal "
        f"{robot['m1_nominal']:g} kg, {robot['m2_nominal']:g} kg"
    )


def _beside_paper(res: PaperResults) -> Table:
    cols = [Column("law"), Column("metric")]
    for j in JOINTS:
        cols += [Column(f"e{j}: paper")]
        cols += [Column(f"e{j}: ours {start_key(q0)}") for q0 in PAPER_STARTS]
    rows = []
    for c in PAPER_CONTROLLERS:
        for m in PAPER_METRICS:
            row: list = [label_of(c), METRICS[m].label]
            for j in JOINTS:
                row += [PAPER_TABLE2[c][j][m]]
                row += [res.value(c, q0, j, m) for q0 in PAPER_STARTS]
            rows.append(row)
    return Table.build(cols, rows)


def _ours(res: PaperResults, q0) -> Table:
    names = (*TABLE_METRICS, "d_hat_error_rms")
    cols = [Column("law"), Column("joint")]
    cols += [Column(m, METRICS[m].column_label(res.dt)) for m in names]
    rows = [
        [label_of(c), j] + [run.metrics.get(m, (None,) * len(JOINTS))[j - 1] for m in names]
        for c in PAPER_CONTROLLERS
        for run in [res.main.get(controller=c, q0=q0)]
        for j in JOINTS
    ]
    return Table.build(cols, rows)


def _refinement_table(res: PaperResults, ref: Mapping[str, Any]) -> Table:
    d0, d1 = ref["dt"], ref["refine_dt"]
    cols = [Column("law")]
    for j in JOINTS:
        cols += [Column(f"RMS e{j} @ {d0:g}"), Column(f"RMS e{j} @ {d1:g}"), Column("change")]
    for j in JOINTS:
        cols += [Column(f"TV τ{j} @ {d0:g}"), Column(f"TV τ{j} @ {d1:g}")]
    rows = []
    for c in PAPER_CONTROLLERS:
        r = ref["controllers"][c]
        row: list = [label_of(c)]
        for j in range(len(JOINTS)):
            a, b = r["rms"]["dt"][j], r["rms"]["refine_dt"][j]
            row += [a, b, f"{(b - a) / a:+.1e}" if a else "n/a"]
        for j in range(len(JOINTS)):
            row += [r["chattering"]["dt"][j], r["chattering"]["refine_dt"][j]]
        rows.append(row)
    return Table.build(cols, rows)


def _literal_table(res: PaperResults) -> Table:
    unit = METRICS["rms"].unit
    rows = []
    for c in PAPER_CONTROLLERS:
        r = res.literal.get(controller=c)
        if r.diverged is not None:
            rows.append([label_of(c), "diverged", "diverged", r.diverged])
        else:
            phys = res.main.get(controller=c, q0=FIGURE_START)
            rows.append(
                [label_of(c)]
                + [r.value("rms", j) for j in JOINTS]
                + ["physical model: " + " / ".join(_fmt(phys.value("rms", j)) for j in JOINTS)]
            )
    cols = [Column("law")] + [Column(f"RMS e{j}", f"RMS e{j} [{unit}]") for j in JOINTS]
    return Table.build([*cols, Column("note")], rows)


def render_report(
    res: PaperResults,
    verdicts: Sequence[Claim],
    figure_files: Iterable[str],
    version: str,
    animation: Sequence[str] = (),
) -> str:
    """The markdown text of ``report.md``.

    Parameters
    ----------
    res : PaperResults
        Every run of the experiment.
    verdicts : sequence of Claim
        :func:`claims` of ``res``.
    figure_files : iterable of str
        The figure file names, relative to the report, in the order to show them.
    version : str
        The package version that ran the experiment.
    animation : sequence of str
        Markdown lines embedding the animation of the proposed law's run
        (:func:`robosmc.animate.report_lines`), shown after the figures; none by default.

    Returns
    -------
    str
        The report: our Table 2 beside the paper's, our full tables from both starts, the
        verdicts on the paper's claims, the dt-refinement check, the figures, the
        ``paper_literal`` side note and the command that reproduces the run.
    """
    fig_key = start_key(FIGURE_START)
    t_final, dt = res.t_final, res.dt
    md: list[str] = [
        "# robosmc paper — reproduction of *Design of Super Twisting Integral Sliding Mode "
        "Control for Industrial Robot Manipulator*",
        "",
        f"robosmc {version}; {_robot_text(res)}; disturbance eq. 18; trajectory "
        f"eq. 19; T = {t_final:g} s, dt = {dt:g} s, N + 1 = {res.n_samples} samples. "
        "Every number below is in `table2.csv` and `metrics.json` (with the full "
        "configuration of each run).",
        "",
    ]
    if (t_final, dt) != (PAPER_T_FINAL, PAPER_DT):
        md += [
            f"> **Note:** this run used T = {t_final:g} s, dt = {dt:g} s, not the paper's "
            f"T = {PAPER_T_FINAL:g} s, dt = {PAPER_DT:g} s: the L², IAE(Σ) and ITAE(Σ) "
            "columns grow with the sample count and are not comparable to the paper's.",
            "",
        ]
    md += [
        "## Table 2 beside the paper's",
        "",
        "IAE (Σ) and ITAE (Σ) are the paper's apparent convention, sums over samples without "
        f"dt (docs/model.md §5). The paper's caption gives q(0) = {TABLE_START}; its figures "
        f"use q(0) = {FIGURE_START}. We run both.",
        "",
        _beside_paper(res).to_markdown(),
    ]
    for q0 in PAPER_STARTS:
        md += [f"### Our Table 2, {start_key(q0)}, dq(0) = 0", "", _ours(res, q0).to_markdown()]

    md += ["## Where we agree with the paper, and where we do not", ""]
    for claim in verdicts:
        md.append(f"- **{claim.claim}** — *{VERDICT_WORDS[claim.verdict]}.* {claim.text}")
        md += [f"    - {line}" for line in claim.evidence]
    md.append("")

    md += ["## dt-refinement check", ""]
    ref = refinement_json(res)
    if ref is None:
        md += [
            "Skipped (`--no-refine`): the RMS values above were not re-computed at a finer step.",
            "",
        ]
    else:
        md += [
            f"The figures' start {fig_key}, every law rerun at dt = {ref['refine_dt']:g} s "
            f"against dt = {ref['dt']:g} s. RMS errors that agree show the reported numbers "
            "are converged in dt; the total variation of τ (chattering index) is not a "
            "dt-independent quantity and is shown for that reason.",
            "",
            _refinement_table(res, ref).to_markdown(),
            f"Largest relative change of an RMS error: {ref['max_rms_change']:.2%}.",
            "",
        ]

    md += [f"## Figures (from q(0) = {FIGURE_START}, dq(0) = 0, as in the paper)", ""]
    for name in figure_files:
        md += [f"![{name}]({name})", ""]
    if animation:
        md += [f"## Animation: {label_of(PROPOSED_LAW)} from q(0) = {FIGURE_START}", ""]
        md += animation

    md += [
        "## Side note: the `paper_literal` model",
        "",
        "Eq. 17 exactly as printed (C q̇ and c1 that violate property P2, docs/model.md §1) "
        f"for both the plant and the nominal model, the four laws from {fig_key}, "
        f"dt = {dt:g} s:",
        "",
        _literal_table(res).to_markdown(),
        "## Reproduce",
        "",
        "```",
        f"robosmc paper --out OUT --t-final {t_final:g}"
        + ("" if res.refine_dt is not None else " --no-refine"),
        "```",
        "",
    ]
    return "\n".join(md)

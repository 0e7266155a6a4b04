"""The analysis and the report of ``robosmc paper``: the paper's numbers beside ours.

The experiment itself (planning, running, writing the files) is
:mod:`robosmc.experiments.paper_run`; this module holds what it compares against and
what it concludes:

- :data:`PAPER_TABLE2` and :data:`PAPER_METRICS`: the paper's Table 2 as printed, and
  the metrics it reports;
- :func:`estimate_quality`: how well the proposed law's d̂ follows the disturbance d;
- :func:`claims`: plain statements, computed from the numbers, of where our runs agree
  with the paper's claims and where they do not;
- :func:`render_report`: the markdown text of ``report.md``.

Everything here is pure: numbers in, numbers and text out, nothing written to disk.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc.experiments.paper import FIGURE_START, PAPER_CONTROLLERS, TABLE_START
from robosmc.metrics import ESTIMATE_SETTLE_TIME, TABLE_METRICS, rms

if TYPE_CHECKING:
    from robosmc.sim.result import SimResult

ESTIMATING_LAW = "stismc"
PAPER_T_FINAL = 20.0  # [s] the paper's horizon
PAPER_DT = 1e-4  # [s] the paper's step (inferred from l2/rms ≈ 447, SPEC §5)
RIPPLE_PERIOD = 0.01  # [s] period of the 100 Hz term of eq. 18

# The paper's Table 2 as printed (caption: q1(0) = 0.2, q2(0) = 2). Its "IAE" and "ITAE"
# are sums without dt (SPEC §5), i.e. our iae_sum and itae_sum.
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
PAPER_METRICS: tuple[tuple[str, str], ...] = (
    ("rms", "RMS"),
    ("l2", "L² norm"),
    ("iae_sum", "IAE (Σ)"),
    ("itae_sum", "ITAE (Σ)"),
)
LAW_NAMES_SHORT = {"ctc": "CTC", "smc": "SMC", "ntsmc": "NTSMC", "stismc": "ST-ISMC"}


def start_key(q0: Iterable[float]) -> str:
    """The key of a start in ``metrics.json`` and the report, e.g. ``"q0=(1.0, 1.5)"``.

    Examples
    --------
    >>> start_key((1.0, 1.5))
    'q0=(1.0, 1.5)'
    """
    return "q0=(" + ", ".join(repr(float(x)) for x in q0) + ")"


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


# --------------------------------------------------------------------------- analysis


def _fmt(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _ranking(metrics: Mapping, joint: int, key: str = "rms") -> list[str]:
    return sorted(metrics, key=lambda c: metrics[c][str(joint)][key])


def _paper_ranking(joint: int) -> list[str]:
    return sorted(PAPER_TABLE2, key=lambda c: PAPER_TABLE2[c][joint]["rms"])


def _order_text(order: list[str], values: Mapping[str, float]) -> str:
    return " < ".join(f"{LAW_NAMES_SHORT[c]} {_fmt(values[c], 3)}" for c in order)


def claims(
    metrics: Mapping[str, Mapping],
    estimate: Mapping[str, Any],
    refinement: Mapping[str, Any] | None,
    n_samples: int,
    dt: float,
    t_final: float,
) -> list[dict[str, Any]]:
    """Plain statements, computed from the numbers, on each of the paper's claims.

    Parameters
    ----------
    metrics : mapping
        Our Table 2: start key (:func:`start_key`) → law → joint (``"1"``, ``"2"``) →
        metric, for both of :data:`~robosmc.experiments.paper.PAPER_STARTS`.
    estimate : mapping
        Start key → :func:`estimate_quality` of the estimating law's run (or None).
    refinement : mapping or None
        The dt-refinement check (``dt``, ``refine_dt`` and per law ``rms`` and
        ``chattering`` at both steps), or None when it was skipped.
    n_samples : int
        N + 1, the samples of each main run.
    dt : float
        Step [s] of the main runs.
    t_final : float
        Horizon T [s] of the main runs.

    Returns
    -------
    list of dict
        One verdict per claim, in a fixed order (ids ``ranking``, ``minimum_torque``,
        ``chattering``, ``estimation``, ``which_start``, ``l2_rms_ratio``), each with
        ``id``, ``claim``, ``holds`` (True, False, or None when not assessed), ``text``,
        ``details`` (lines of supporting numbers) and claim-specific extra keys.
    """
    out: list[dict[str, Any]] = []
    fig_key, tab_key = start_key(FIGURE_START), start_key(TABLE_START)
    laws = list(PAPER_CONTROLLERS)

    # 1. ranking by RMS
    lines, first_everywhere, same_order = [], True, True
    for key in (fig_key, tab_key):
        for j in (1, 2):
            order = _ranking(metrics[key], j)
            values = {c: metrics[key][c][str(j)]["rms"] for c in laws}
            first_everywhere &= order[0] == ESTIMATING_LAW
            same_order &= order == _paper_ranking(j)
            lines.append(f"{key}, RMS e{j}: {_order_text(order, values)} rad")
    for j in (1, 2):
        paper_values = {c: PAPER_TABLE2[c][j]["rms"] for c in laws}
        lines.append(f"the paper, RMS e{j}: {_order_text(_paper_ranking(j), paper_values)} rad")
    margins = []
    for j in (1, 2):
        ours = metrics[fig_key]
        best_other = min(ours[c][str(j)]["rms"] for c in laws if c != ESTIMATING_LAW)
        paper_other = min(PAPER_TABLE2[c][j]["rms"] for c in laws if c != ESTIMATING_LAW)
        mine = ours[ESTIMATING_LAW][str(j)]["rms"]
        margins.append(
            (
                best_other / mine if mine > 0 else math.inf,
                paper_other / PAPER_TABLE2[ESTIMATING_LAW][j]["rms"],
            )
        )
        lines.append(
            f"margin on e{j} (best other law's RMS / the proposed law's): ours from {fig_key} "
            f"{margins[-1][0]:.3g}, the paper's {margins[-1][1]:.3g}"
        )
    nts_better = all(
        metrics[fig_key]["ntsmc"][str(j)]["rms"]
        < min(metrics[fig_key][c][str(j)]["rms"] for c in ("ctc", "smc"))
        for j in (1, 2)
    )
    verdict = (
        "The proposed law has the smallest RMS error on both joints from both starts — "
        "this agrees with the paper."
        if first_everywhere
        else "The proposed law does NOT have the smallest RMS error everywhere — this "
        "disagrees with the paper."
    )
    verdict += (
        f" From the figures' start {fig_key} the best other law's RMS is "
        f"{margins[0][0]:.3g}× / {margins[1][0]:.3g}× the proposed law's (e1 / e2); in the "
        f"paper {margins[0][1]:.3g}× / {margins[1][1]:.3g}×"
        + (" — our margin is much smaller." if max(m[0] / m[1] for m in margins) < 0.75 else ".")
    )
    verdict += (
        " The full order of the four laws matches the paper's on every joint and start."
        if same_order
        else " The order of the other three laws differs from the paper's."
    )
    verdict += (
        " The paper's text says NTSMC tracks better than SMC and CTC (its own Table 2 says "
        f"otherwise); from q(0) = {FIGURE_START} our NTSMC "
        + ("does" if nts_better else "does not")
        + " have a smaller RMS error than both on both joints."
    )
    out.append(
        {
            "id": "ranking",
            "claim": "the proposed law tracks best (Table 2)",
            "holds": bool(first_everywhere),
            "same_order_as_paper": bool(same_order),
            "text": verdict,
            "details": lines,
        }
    )

    # 2. minimum control torque
    lines, minimal = [], True
    for key in (fig_key, tab_key):
        for j in (1, 2):
            for m, what in (("tau_max", "peak |τ|"), ("tau_rms", "RMS τ")):
                vals = {c: metrics[key][c][str(j)][m] for c in laws}
                order = sorted(laws, key=vals.__getitem__)
                rank = order.index(ESTIMATING_LAW) + 1
                minimal &= rank == 1
                lines.append(
                    f"{key}, joint {j}, {what}: ST-ISMC ranks {rank} of 4 "
                    f"({_order_text(order, vals)} N m)"
                )
    out.append(
        {
            "id": "minimum_torque",
            "claim": "the proposed law needs the minimum control torque of all laws",
            "holds": bool(minimal),
            "text": (
                "The proposed law has the smallest peak and RMS torque on every joint from "
                "both starts — this agrees with the paper."
                if minimal
                else "The proposed law does NOT have the smallest peak and RMS torque on "
                "every joint and start — the paper's 'minimum control torque among all "
                "controllers' does not hold here (see the ranks below)."
            ),
            "details": lines,
        }
    )

    # 3. chattering (total variation of tau, at dt)
    lines, least, below_smc = [], True, True
    for key in (fig_key, tab_key):
        for j in (1, 2):
            vals = {c: metrics[key][c][str(j)]["chattering"] for c in laws}
            order = sorted(laws, key=vals.__getitem__)
            least &= order[0] == ESTIMATING_LAW
            below_smc &= vals[ESTIMATING_LAW] < vals["smc"]
            lines.append(f"{key}, joint {j}, TV at dt = {dt:g} s: {_order_text(order, vals)} N m")
    if refinement is not None:
        for j in (1, 2):
            vals = {
                c: refinement["controllers"][c]["chattering"]["refine_dt"][j - 1] for c in laws
            }
            order = sorted(laws, key=vals.__getitem__)
            lines.append(
                f"{fig_key}, joint {j}, TV at dt = {refinement['refine_dt']:g} s: "
                f"{_order_text(order, vals)} N m"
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
    out.append(
        {
            "id": "chattering",
            "claim": "the continuous super-twisting control reduces chattering",
            "holds": bool(least),
            "below_smc": bool(below_smc),
            "dt": dt,
            "text": text,
            "details": lines,
        }
    )

    # 4. disturbance estimation
    lines, rel_max = [], []
    for key in (fig_key, tab_key):
        q = estimate.get(key)
        if q is None:
            continue
        for j in (1, 2):
            rel = q["relative_error"][j - 1]
            rel_max.append(math.inf if rel is None else rel)
            rel_text = "n/a" if rel is None else f"{rel:.1%}"
            avg = q["ripple_averaged_error_rms"]
            lines.append(
                f"{key}, joint {j}: RMS(d̂ − d) after {q['settle_time']:g} s = "
                f"{_fmt(q['d_hat_error_rms'][j - 1], 3)} rad/s², RMS(d) = "
                f"{_fmt(q['d_rms'][j - 1], 3)} rad/s² (relative {rel_text})"
                + (
                    f"; averaged over one {RIPPLE_PERIOD * 1e3:g} ms period of the 100 Hz "
                    f"term the error is {_fmt(avg[j - 1], 3)} rad/s²"
                    if avg is not None
                    else ""
                )
            )
    if rel_max:
        worst = max(rel_max)
        text = (
            f"d̂ = −v follows the lumped disturbance d with a relative RMS error of at most "
            f"{worst:.1%} after {ESTIMATE_SETTLE_TIME:g} s (we count the claim as holding "
            "below 50 %). "
            + (
                "Most of the residual is the 100 Hz part of d, which d̂ does not follow "
                "(the 10 ms-averaged error is far smaller): the paper's 'clearly shows "
                "disturbance estimation' holds for the slow part of d."
                if all(
                    q["ripple_averaged_error_rms"] is not None
                    and max(q["ripple_averaged_error_rms"]) < 0.5 * min(q["d_hat_error_rms"])
                    for q in estimate.values()
                    if q is not None
                )
                else "Part of the residual is slow, not only the 100 Hz ripple."
            )
        )
        holds: bool | None = bool(worst < 0.5)
    else:
        text = (
            f"Not assessed: the horizon ({t_final:g} s) ends before the estimate is scored "
            f"(after {ESTIMATE_SETTLE_TIME:g} s)."
        )
        holds = None
    out.append(
        {
            "id": "estimation",
            "claim": "Figs 8–9 clearly show disturbance estimation",
            "holds": holds,
            "text": text,
            "details": lines,
        }
    )

    # 5. which start do the paper's Table 2 magnitudes resemble
    dist = {}
    for key in (fig_key, tab_key):
        logs = [
            abs(
                math.log10(max(metrics[key][c][str(j)]["rms"], 1e-300) / PAPER_TABLE2[c][j]["rms"])
            )
            for c in laws
            for j in (1, 2)
        ]
        dist[key] = float(np.mean(logs))
    closer = min(dist, key=dist.__getitem__)
    lines = [
        f"{key}: mean |log10(our RMS / paper's RMS)| over 4 laws × 2 joints = {v:.3f} "
        f"(a typical factor of {10**v:.3g})"
        for key, v in dist.items()
    ]
    comparable = (t_final, dt) == (PAPER_T_FINAL, PAPER_DT)
    for c in laws:
        ratios = []
        for j in (1, 2):
            ours, paper = metrics[fig_key][c][str(j)], PAPER_TABLE2[c][j]
            names = ("rms", "iae_sum") if comparable else ("rms",)
            ratios += [f"{m} e{j} {ours[m] / paper[m]:.3g}" for m in names]
        lines.append(f"{fig_key}, {LAW_NAMES_SHORT[c]}, ours / paper's: " + ", ".join(ratios))
    if not comparable:
        lines.append(
            f"(our T = {t_final:g} s, dt = {dt:g} s differ from the paper's, so the sums "
            "over samples are not compared)"
        )
    out.append(
        {
            "id": "which_start",
            "claim": f"Table 2 was computed from q(0) = {TABLE_START} (its caption)",
            "holds": closer == tab_key,
            "closer_start": closer,
            "text": (
                f"The paper's Table 2 magnitudes resemble our runs from {closer}"
                + (
                    ", the figures' start, not the start its caption names: from the "
                    "caption's start, which lies on the trajectory, every error is far "
                    "smaller."
                    if closer == fig_key
                    else ", the start its caption names."
                )
            ),
            "details": lines,
        }
    )

    # 6. l2 / rms consistency
    paper_n = round(PAPER_T_FINAL / PAPER_DT) + 1
    expected = math.sqrt(paper_n)
    consistent, broken = [], []
    for c in laws:
        for j in (1, 2):
            ratio = PAPER_TABLE2[c][j]["l2"] / PAPER_TABLE2[c][j]["rms"]
            item = f"{LAW_NAMES_SHORT[c]} e{j}: {ratio:.1f}"
            (consistent if abs(ratio / expected - 1.0) < 0.01 else broken).append(item)
    ours = (
        max(
            abs(metrics[k][c][j]["l2"] / (metrics[k][c][j]["rms"] * math.sqrt(n_samples)) - 1.0)
            for k in metrics
            for c in metrics[k]
            for j in metrics[k][c]
            if metrics[k][c][j]["rms"] > 0
        )
        if metrics
        else 0.0
    )
    out.append(
        {
            "id": "l2_rms_ratio",
            "claim": "Table 2 is self-consistent (l2 = rms · sqrt(N + 1))",
            "holds": not broken,
            "text": (
                f"With T = {PAPER_T_FINAL:g} s and dt = {PAPER_DT:g} s, l2 / rms must be "
                f"sqrt({paper_n}) = {expected:.1f}. In the paper's Table 2 it is (within 1 %) "
                f"for {', '.join(consistent) or 'no row'}, but not for "
                f"{', '.join(broken) or 'any row'}: the paper's table is not self-consistent"
                + ("" if broken else " — no, it is")
                + f". Ours is: l2 / (rms · sqrt({n_samples})) − 1 is at most {ours:.1e}."
            ),
            "paper_consistent": consistent,
            "paper_inconsistent": broken,
            "ours_max_deviation": ours,
            "details": [],
        }
    )
    return out


# --------------------------------------------------------------------------- report


def _md_table(header: list[str], body: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in body]
    return out


def render_report(data: Mapping[str, Any], figure_files: Iterable[str]) -> str:
    """The markdown text of ``report.md``.

    Parameters
    ----------
    data : mapping
        The content of ``metrics.json``: at least ``version``, ``t_final``, ``dt``,
        ``n_samples``, ``metrics``, ``claims`` (from :func:`claims`), ``refinement`` and
        ``paper_literal``.
    figure_files : iterable of str
        The figure file names, relative to the report, in the order to show them.

    Returns
    -------
    str
        The report: our Table 2 beside the paper's, our full tables from both starts, the
        verdicts on the paper's claims, the dt-refinement check, the figures, the
        ``paper_literal`` side note and the command that reproduces the run.
    """
    metrics = data["metrics"]
    fig_key, tab_key = start_key(FIGURE_START), start_key(TABLE_START)
    t_final, dt = data["t_final"], data["dt"]
    laws = list(PAPER_CONTROLLERS)
    md: list[str] = [
        "# robosmc paper — reproduction of *Design of Super Twisting Integral Sliding Mode "
        "Control for Industrial Robot Manipulator*",
        "",
        f"robosmc {data['version']}; physical two-link model (SPEC §1), true masses "
        "m1 = 0.5 kg, m2 = 1.5 kg vs nominal 0.4 kg, 1.2 kg; disturbance eq. 18; trajectory "
        f"eq. 19; T = {t_final:g} s, dt = {dt:g} s, N + 1 = {data['n_samples']} samples. "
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
        "dt (SPEC §5). The paper's caption gives q(0) = (0.2, 2); its figures use "
        "q(0) = (1.0, 1.5). We run both.",
        "",
    ]
    body = []
    for c in laws:
        for m, label in PAPER_METRICS:
            row = [LAW_NAMES_SHORT[c], label]
            for j in (1, 2):
                row += [
                    _fmt(PAPER_TABLE2[c][j][m]),
                    _fmt(metrics[fig_key][c][str(j)][m]),
                    _fmt(metrics[tab_key][c][str(j)][m]),
                ]
            body.append(row)
    md += _md_table(
        [
            "law",
            "metric",
            "e1: paper",
            f"e1: ours {fig_key}",
            f"e1: ours {tab_key}",
            "e2: paper",
            f"e2: ours {fig_key}",
            f"e2: ours {tab_key}",
        ],
        body,
    )
    md.append("")

    for key in (fig_key, tab_key):
        md += [f"### Our Table 2, {key}, dq(0) = 0", ""]
        body = []
        for c in laws:
            for j in (1, 2):
                m = metrics[key][c][str(j)]
                body.append(
                    [LAW_NAMES_SHORT[c], str(j)]
                    + [_fmt(m[k]) for k in TABLE_METRICS]
                    + [_fmt(m.get("d_hat_error_rms"))]
                )
        md += _md_table(
            [
                "law",
                "joint",
                "RMS [rad]",
                "L² [rad]",
                "IAE ∫ [rad s]",
                "ITAE ∫ [rad s²]",
                "IAE (Σ)",
                "ITAE (Σ)",
                "τ RMS [N m]",
                "τ max [N m]",
                f"TV(τ) at dt = {dt:g} s [N m]",
                "RMS(d̂ − d) [rad/s²]",
            ],
            body,
        )
        md.append("")

    md += ["## Where we agree with the paper, and where we do not", ""]
    for claim in data["claims"]:
        mark = {True: "agrees", False: "disagrees", None: "not assessed"}[claim["holds"]]
        md.append(f"- **{claim['claim']}** — *{mark}.* {claim['text']}")
        md += [f"    - {line}" for line in claim["details"]]
    md.append("")

    md += ["## dt-refinement check", ""]
    ref = data["refinement"]
    if ref is None:
        md += [
            "Skipped (`--no-refine`): the RMS values above were not re-computed at a finer step.",
            "",
        ]
    else:
        d0, d1 = ref["dt"], ref["refine_dt"]
        md += [
            f"The figures' start {fig_key}, every law rerun at dt = {d1:g} s against "
            f"dt = {d0:g} s. RMS errors that agree show the reported numbers are "
            "converged in dt; the total variation of τ (chattering index) is not a "
            "dt-independent quantity and is shown for that reason.",
            "",
        ]
        body = []
        for c in laws:
            r = ref["controllers"][c]
            row = [LAW_NAMES_SHORT[c]]
            for j in (0, 1):
                a, b = r["rms"]["dt"][j], r["rms"]["refine_dt"][j]
                row += [_fmt(a), _fmt(b), f"{(b - a) / a:+.1e}" if a else "n/a"]
            for j in (0, 1):
                row += [_fmt(r["chattering"]["dt"][j]), _fmt(r["chattering"]["refine_dt"][j])]
            body.append(row)
        md += _md_table(
            [
                "law",
                f"RMS e1 @ {d0:g}",
                f"RMS e1 @ {d1:g}",
                "change",
                f"RMS e2 @ {d0:g}",
                f"RMS e2 @ {d1:g}",
                "change",
                f"TV τ1 @ {d0:g}",
                f"TV τ1 @ {d1:g}",
                f"TV τ2 @ {d0:g}",
                f"TV τ2 @ {d1:g}",
            ],
            body,
        )
        md += [
            "",
            f"Largest relative change of an RMS error: {ref['max_rms_change']:.2%}.",
            "",
        ]

    md += ["## Figures (from q(0) = (1.0, 1.5), dq(0) = 0, as in the paper)", ""]
    for name in figure_files:
        md += [f"![{name}]({name})", ""]

    lit = data["paper_literal"]
    md += [
        "## Side note: the `paper_literal` model",
        "",
        "Eq. 17 exactly as printed (C q̇ and c1 that violate property P2, SPEC §1) for both "
        f"the plant and the nominal model, the four laws from {fig_key}, dt = {dt:g} s:",
        "",
    ]
    body = []
    for c in laws:
        r = lit["controllers"][c]
        if "diverged" in r:
            body.append([LAW_NAMES_SHORT[c], "diverged", "diverged", r["diverged"]])
        else:
            phys = metrics[fig_key][c]
            body.append(
                [
                    LAW_NAMES_SHORT[c],
                    _fmt(r["rms"][0]),
                    _fmt(r["rms"][1]),
                    f"physical model: {_fmt(phys['1']['rms'])} / {_fmt(phys['2']['rms'])}",
                ]
            )
    md += _md_table(["law", "RMS e1 [rad]", "RMS e2 [rad]", "note"], body)
    md += [
        "",
        "## Reproduce",
        "",
        "```",
        f"robosmc paper --out OUT --t-final {t_final:g}"
        + ("" if data["refinement"] is not None else " --no-refine"),
        "```",
        "",
    ]
    return "\n".join(md)

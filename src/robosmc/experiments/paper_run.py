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

Everything is written through :func:`robosmc._io.atomic_output_dir`: a failure leaves
nothing half-written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from collections.abc import Iterable, Mapping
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
from robosmc.metrics import ESTIMATE_SETTLE_TIME, TABLE_METRICS, summary
from robosmc.sim.simulate import simulate

CSV_COLUMNS: tuple[str, ...] = ("q0_1", "q0_2", "controller", "joint", *TABLE_METRICS)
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
FIGURE_NAMES = tuple(f"fig{k}" for k in range(2, 10))


def start_key(q0: Iterable[float]) -> str:
    """The key of a start in ``metrics.json`` and the report, e.g. ``"q0=(1.0, 1.5)"``.

    Examples
    --------
    >>> start_key((1.0, 1.5))
    'q0=(1.0, 1.5)'
    """
    return "q0=(" + ", ".join(repr(float(x)) for x in q0) + ")"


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


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


def _per_joint(m: Mapping[str, list[float]]) -> dict[str, dict[str, float]]:
    n = len(next(iter(m.values())))
    return {str(j + 1): {k: v[j] for k, v in m.items()} for j in range(n)}


def _estimate_quality(result, d_hat_error_rms: list[float | None]) -> dict[str, Any] | None:
    """RMS of d̂ − d after the settling time (from the metrics), of d itself, and of d̂ − d
    averaged over one 10 ms period of the 100 Hz term."""
    settled = result.t >= ESTIMATE_SETTLE_TIME
    if result.d_hat is None or not np.any(settled) or None in d_hat_error_rms:
        return None
    err = result.d_hat[settled] - result.d[settled]
    d_rms = _rms(result.d[settled])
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
        out["ripple_averaged_error_rms"] = [float(x) for x in _rms(mean)]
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


def _claims(
    metrics: Mapping[str, Mapping],
    estimate: Mapping[str, Any],
    refinement: Mapping[str, Any] | None,
    n_samples: int,
    dt: float,
    t_final: float,
) -> list[dict[str, Any]]:
    """Plain statements, computed from the numbers, on each of the paper's claims."""
    claims: list[dict[str, Any]] = []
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
    claims.append(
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
    claims.append(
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
    claims.append(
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
    claims.append(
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
    claims.append(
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
    claims.append(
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
    return claims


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


def _md_table(header: list[str], body: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in body]
    return out


def _report(data: dict[str, Any], figure_files: list[str]) -> str:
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
                    estimate[key] = _estimate_quality(result, m.get("d_hat_error_rms", [None]))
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
    claims = _claims(metrics, estimate, refinement, n_samples, dt, t_final)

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
        "claims": claims,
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
        (stage / "report.md").write_text(_report(data, figure_files), encoding="utf-8")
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
        "claims": claims,
        "timing_s": {**data["timing_s"], "total": total},
        "out": out,
        "paths": {name: out / name for name in written},
    }

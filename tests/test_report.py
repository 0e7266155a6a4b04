"""The paper's claims as data: each claim function on constructed runs whose verdict is known."""

from __future__ import annotations

import json
import math

import pytest

from robosmc.control.laws import LAW_NAMES, PROPOSED_LAW, label_of
from robosmc.experiments.claims import VERDICT_WORDS
from robosmc.experiments.paper import FIGURE_START, PAPER_CONTROLLERS, PAPER_STARTS, TABLE_START
from robosmc.experiments.paper_report import (
    CLAIMS,
    JOINTS,
    PAPER_METRICS,
    PAPER_TABLE2,
    PHYSICAL,
    PaperResults,
    PaperRun,
    RunTable,
    claim_chattering,
    claim_estimation,
    claim_l2_rms_ratio,
    claim_minimum_torque,
    claim_ranking,
    claim_which_start,
    claims,
    render_report,
    start_key,
)
from robosmc.metrics import TABLE_METRICS

T_FINAL, DT = 1.2, 1e-4
N_SAMPLES = round(T_FINAL / DT) + 1
OTHERS = [c for c in PAPER_CONTROLLERS if c != PROPOSED_LAW]


def _run(controller, q0, values, estimate=None, model=PHYSICAL, dt=DT):
    """A run whose every joint has ``values`` (metric → number); l2 = rms sqrt(N + 1)."""
    m = {k: values.get(k, 1.0) for k in TABLE_METRICS}
    m["l2"] = m["rms"] * math.sqrt(N_SAMPLES)
    metrics = {k: (v,) * len(JOINTS) for k, v in m.items()}
    return PaperRun(controller, q0, model, dt, metrics, estimate=estimate)


def _estimate(relative):
    """An estimate quality record with the given relative error on each joint."""
    return {
        "settle_time": 1.0,
        "d_hat_error_rms": [relative] * len(JOINTS),
        "d_rms": [1.0] * len(JOINTS),
        "relative_error": [relative] * len(JOINTS),
        "ripple_averaged_error_rms": [relative / 10] * len(JOINTS),
    }


def _results(per_law, *, per_start=None, estimate=0.1):
    """Main and paper_literal runs: ``per_law[c]`` (metric → value) at both starts.

    ``per_start[q0][c]`` overrides the values of one start.
    """
    runs = []
    for q0 in PAPER_STARTS:
        table = (per_start or {}).get(q0, per_law)
        for c in PAPER_CONTROLLERS:
            est = _estimate(estimate) if c == PROPOSED_LAW and estimate is not None else None
            runs.append(_run(c, q0, table[c], est))
    runs += [_run(c, FIGURE_START, per_law[c], model="paper_literal") for c in PAPER_CONTROLLERS]
    return PaperResults(RunTable(tuple(runs)), T_FINAL, DT)


def _uniform(proposed, others):
    """Every metric equal to ``proposed`` for the proposed law, ``others`` for the rest."""
    value = {k: proposed for k in TABLE_METRICS}
    other = {k: others for k in TABLE_METRICS}
    return {c: value if c == PROPOSED_LAW else other for c in PAPER_CONTROLLERS}


# --------------------------------------------------------------------------- the run table


def test_run_table_selects_by_field_with_q0_a_tuple():
    res = _results(_uniform(1.0, 2.0))
    assert len(res.runs) == len(PAPER_STARTS) * len(PAPER_CONTROLLERS) + len(PAPER_CONTROLLERS)
    assert len(res.main) == len(PAPER_STARTS) * len(PAPER_CONTROLLERS)
    run = res.main.get(controller="smc", q0=list(TABLE_START))  # a list finds the tuple
    assert run.q0 == TABLE_START and isinstance(run.q0, tuple)
    assert len(res.main.where(q0=FIGURE_START)) == len(PAPER_CONTROLLERS)
    assert len(res.literal) == len(PAPER_CONTROLLERS)
    assert len(res.refined) == 0
    with pytest.raises(KeyError):
        res.main.get(controller="smc")  # one per start: two match
    with pytest.raises(KeyError):
        res.main.get(controller="nope")


# --------------------------------------------------------------------------- claims


def test_ranking_holds_when_the_proposed_law_is_best_by_two():
    claim = claim_ranking(_results(_uniform(0.5, 1.0)))
    assert claim.verdict == "holds" and claim.holds is True
    # the margin over the best other law is the constructed factor 2
    assert "2× / 2×" in claim.text


def test_ranking_fails_when_the_proposed_law_is_worse():
    claim = claim_ranking(_results(_uniform(2.0, 1.0)))
    assert claim.verdict == "does not hold" and claim.holds is False


def test_ranking_same_order_as_the_paper_when_built_from_its_table():
    per_law = {c: {"rms": PAPER_TABLE2[c][1]["rms"]} for c in PAPER_CONTROLLERS}
    claim = claim_ranking(_results(per_law))
    assert claim.verdict == "holds"  # the paper's proposed law is best on e1
    # the joints share our constructed values, the paper's e2 order differs from its e1 order
    paper_e1 = sorted(PAPER_CONTROLLERS, key=lambda c: PAPER_TABLE2[c][1]["rms"])
    paper_e2 = sorted(PAPER_CONTROLLERS, key=lambda c: PAPER_TABLE2[c][2]["rms"])
    assert claim.facts["same_order_as_paper"] is (paper_e1 == paper_e2)


def test_minimum_torque():
    assert claim_minimum_torque(_results(_uniform(0.5, 1.0))).verdict == "holds"
    claim = claim_minimum_torque(_results(_uniform(2.0, 1.0)))
    assert claim.verdict == "does not hold"
    n = len(PAPER_CONTROLLERS)
    assert all(f"ranks {n} of {n}" in line for line in claim.evidence)


def test_chattering_and_below_smc():
    least = claim_chattering(_results(_uniform(0.5, 1.0)))
    assert least.verdict == "holds" and least.facts["below_smc"] is True
    most = claim_chattering(_results(_uniform(2.0, 1.0)))
    assert most.verdict == "does not hold" and most.facts["below_smc"] is False
    # the least of the other laws, yet above SMC: not the least
    per_law = _uniform(0.5, 1.0)
    per_law["smc"] = {**per_law["smc"], "chattering": 0.25}
    mixed = claim_chattering(_results(per_law))
    assert mixed.verdict == "does not hold" and mixed.facts["below_smc"] is False


@pytest.mark.parametrize(
    ("relative", "verdict"),
    [(0.1, "holds"), (0.9, "does not hold"), (None, "not assessed")],
)
def test_estimation(relative, verdict):
    claim = claim_estimation(_results(_uniform(1.0, 1.0), estimate=relative))
    assert claim.verdict == verdict
    assert claim.holds is {"holds": True, "does not hold": False, "not assessed": None}[verdict]
    if relative is not None:
        assert f"{relative:.1%}" in claim.text


def test_which_start_finds_the_start_that_resembles_the_paper():
    paper = {c: {"rms": PAPER_TABLE2[c][1]["rms"]} for c in PAPER_CONTROLLERS}
    tiny = {c: {"rms": PAPER_TABLE2[c][1]["rms"] * 1e-6} for c in PAPER_CONTROLLERS}
    like_figures = claim_which_start(
        _results(paper, per_start={FIGURE_START: paper, TABLE_START: tiny})
    )
    assert like_figures.verdict == "does not hold"
    assert like_figures.facts["closer_start"] == list(FIGURE_START)
    like_caption = claim_which_start(
        _results(paper, per_start={FIGURE_START: tiny, TABLE_START: paper})
    )
    assert like_caption.verdict == "holds"
    assert like_caption.facts["closer_start"] == list(TABLE_START)


def test_l2_rms_ratio_of_the_paper_and_ours():
    claim = claim_l2_rms_ratio(_results(_uniform(1.0, 2.0)))
    # the verdict is on the paper's printed table: some rows break l2 = rms sqrt(N + 1)
    expected = math.sqrt(round(20.0 / 1e-4) + 1)
    broken = [
        (c, j)
        for c in PAPER_CONTROLLERS
        for j in JOINTS
        if abs(PAPER_TABLE2[c][j]["l2"] / PAPER_TABLE2[c][j]["rms"] / expected - 1) >= 0.01
    ]
    assert claim.verdict == ("does not hold" if broken else "holds")
    assert len(claim.facts["paper_inconsistent"]) == len(broken)
    assert len(claim.facts["paper_consistent"]) + len(broken) == len(PAPER_CONTROLLERS) * 2
    assert claim.facts["ours_max_deviation"] < 1e-12  # the constructed runs are consistent


def test_claims_apply_every_claim_function_in_order():
    res = _results(_uniform(0.5, 1.0))
    out = claims(res)
    assert [c.id for c in out] == [f(res).id for f in CLAIMS]
    assert len({c.id for c in out}) == len(CLAIMS)
    for c in out:
        data = json.loads(json.dumps(c.to_dict()))
        assert data["verdict"] == c.verdict and data["evidence"] == list(c.evidence)


def test_report_states_every_verdict_and_the_paper_numbers():
    res = _results(_uniform(0.5, 1.0))
    verdicts = claims(res)
    text = render_report(res, verdicts, ["fig2.png"], "9.9")
    assert text.startswith("# robosmc paper")
    assert "robosmc 9.9;" in text and "![fig2.png](fig2.png)" in text
    for c in verdicts:
        assert f"**{c.claim}** — *{VERDICT_WORDS[c.verdict]}.* {c.text}" in text
    for q0 in PAPER_STARTS:
        assert start_key(q0) in text
    for c in PAPER_CONTROLLERS:
        assert f"| {label_of(c)} |" in text
    assert f"{PAPER_TABLE2['ctc'][1]['rms']:.4g}" in text
    assert "Skipped (`--no-refine`)" in text
    assert len(PAPER_METRICS) * len(LAW_NAMES) <= text.count("| ")

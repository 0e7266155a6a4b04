"""The hardware study (``robosmc hardware``, docs/hardware.md "The hardware study").

The shipped file and the verdict logic are checked without running anything; one tiny
end-to-end run (a 4-cell grid, one sample, 0.05 s) goes through the command line with every
loop feature on, so it uses the kernels the batch tests compile anyway.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robosmc import paper_scenario
from robosmc.cli import main
from robosmc.config import DQ_ESTIMATORS
from robosmc.control.laws import LAW_NAMES, PROPOSED_LAW
from robosmc.experiments.hardware import (
    CHATTER_METRICS,
    DISCONTINUOUS_LAWS,
    ERROR_METRIC,
    FIGURE,
    HOLD_FRACTION,
    RATE_PATH,
    REALISTIC_POINT,
    REPORT_METRICS,
    PointRuns,
    Runs,
    cell_index,
    claim_chattering,
    claim_tracking,
    control_rate,
    degradation,
    divergences,
    load_hardware_study,
    point_study,
    study_path,
)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "study_hardware.toml"

TINY = """
[study]
name = "hardware-tiny"
base = "paper"
controllers = ["ctc", "smc", "ntsmc", "stismc"]
seed = 3

[base]                      # every loop feature on: the batch tests' kernels
sim.t_final = 0.05
sim.tau_max = [150.0, 60.0]
noise.q_std = 1e-5
noise.dq_std = 1e-4
actuation.motor_tc = 2e-3
actuation.rate_limit = 4000.0

[grid]
"sim.control_every" = [1, 10]
"sensing.delay" = [0, 1]

[random]
samples = 1
mass_scale = { low = 0.8, high = 1.2, per_link = true }
"""


def test_the_shipped_study_has_exactly_the_named_levels():
    assert EXAMPLE.resolve() == study_path().resolve()  # examples/ shows the shipped file
    spec = load_hardware_study()
    assert spec.controllers == LAW_NAMES
    assert dict(spec.grid) == {
        "sim.control_every": (1, 2, 5, 10, 20),
        "sensing.encoder_counts": (0, 2**20, 2**16),
        "sensing.delay": (0, 1, 2),
        "friction.scale": (0.0, 1.0),
        "sensing.dq_estimator": DQ_ESTIMATORS,
    }
    rates = [control_rate(spec, v) for v in dict(spec.grid)[RATE_PATH]]
    assert rates == pytest.approx([1e4, 5e3, 2e3, 1e3, 500.0])
    # the first grid point is the ideal cell; friction.scale switches a real set on
    assert spec.grid_point(0) == {
        "sim.control_every": 1,
        "sensing.encoder_counts": 0,
        "sensing.delay": 0,
        "friction.scale": 0.0,
        "sensing.dq_estimator": "exact",
    }
    # the runs last the paper's horizon (Table 2), taken from the paper's scenario
    assert spec.base.sim.t_final == paper_scenario("ctc").sim.t_final == 20.0
    f = spec.base.friction
    assert min(np.min(f.viscous), np.min(f.coulomb)) > 0.0
    assert np.all(np.asarray(f.breakaway) > np.asarray(f.coulomb))
    names = {factor.name for factor in spec.random}
    assert names == {"mass_scale"} and spec.samples >= 1
    (mass,) = spec.random
    assert mass.dist.low == (0.8,) and mass.dist.high == (1.2,)
    # the realistic point is a separate study of one cell
    point = point_study(spec, 5)
    assert point.n_grid == 1 and point.n_samples == 5
    assert point.grid_point(0) == REALISTIC_POINT
    assert control_rate(spec, REALISTIC_POINT[RATE_PATH]) == pytest.approx(1e3)


def test_cell_index_inverts_the_grid_order():
    spec = load_hardware_study()
    for g in range(0, spec.n_grid, 7):
        assert cell_index(spec, spec.grid_point(g)) == g
    assert cell_index(spec, {}) == 0
    assert cell_index(spec, {"sensing.encoder_counts": 2**17}) is None  # not on the grid
    assert cell_index(spec, {"sensing.dq_cutoff": 50.0}) is None  # not a grid path


def _point(values: dict[str, float], n_samples: int = 4, **diverged) -> PointRuns:
    """Every law's every metric = its value in ``values`` on every joint and sample."""
    ok, metrics = {}, {}
    for c in LAW_NAMES:
        ok[c] = np.ones(n_samples, dtype=bool)
        ok[c][: diverged.get(c, 0)] = False
        metrics[c] = {m: np.full((n_samples, 2), values[c]) for m in REPORT_METRICS}
    return PointRuns(ok, metrics, "a hand-made point")


def test_the_verdicts_on_hand_made_rows():
    best = {"ctc": 2.0, "smc": 3.0, "ntsmc": 4.0, PROPOSED_LAW: 1.0}
    worst = {"ctc": 2.0, "smc": 3.0, "ntsmc": 4.0, PROPOSED_LAW: 5.0}
    for claim in (claim_tracking, claim_chattering):
        assert claim(_point(best)).verdict == "holds"
        assert claim(_point(worst)).verdict == "does not hold"
        # a diverged run of the proposed law loses its sample; of a rival, wins it
        assert claim(_point(best, **{PROPOSED_LAW: 4})).verdict == "does not hold"
        assert claim(_point(worst, smc=4, ntsmc=4, ctc=4)).verdict == "holds"
    # claim 2 compares with the discontinuous laws only: a smoother CTC does not matter
    smooth_ctc = {"ctc": 0.5, "smc": 3.0, "ntsmc": 4.0, PROPOSED_LAW: 1.0}
    assert claim_chattering(_point(smooth_ctc)).verdict == "holds"
    assert claim_tracking(_point(smooth_ctc)).verdict == "does not hold"
    assert set(DISCONTINUOUS_LAWS) < set(LAW_NAMES)


def test_a_claim_holds_from_the_hold_fraction_on_per_joint_and_per_measure():
    n = 20
    p = _point({"ctc": 2.0, "smc": 3.0, "ntsmc": 4.0, PROPOSED_LAW: 1.0}, n)
    lose = round(n * (1 - HOLD_FRACTION)) + 1  # one sample more than the claim allows
    p.metrics[PROPOSED_LAW][ERROR_METRIC][:lose, 1] = 9.0  # worst on joint 2 only
    c = claim_tracking(p)
    assert c.verdict == "does not hold"
    assert c.facts["fraction"] == pytest.approx((n - lose) / n)
    p.metrics[PROPOSED_LAW][ERROR_METRIC][:lose, 1] = 1.0
    assert claim_tracking(p).verdict == "holds"
    # one chattering measure against it is enough to refuse claim 2
    p.metrics[PROPOSED_LAW][CHATTER_METRICS[-1]][:] = 9.0
    c = claim_chattering(p)
    assert c.verdict == "does not hold"
    assert c.facts["fractions"] == {m: 1.0 for m in CHATTER_METRICS[:-1]} | {
        CHATTER_METRICS[-1]: 0.0
    }


def test_degradation_is_each_level_over_the_ideal_cell(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    spec = load_hardware_study(path, samples=2)
    n, rows = 2, spec.n_rows
    c, g, r = np.array([spec.locate(i) for i in range(rows)]).T
    # metric = (1 + law) × (1 + control_every) × (1 + delay), the same on both joints
    factor = np.array(
        [
            (1 + ci)
            * (1 + spec.grid_point(gi)[RATE_PATH])
            * (1 + spec.grid_point(gi)["sensing.delay"])
            for ci, gi in zip(c, g, strict=True)
        ],
        dtype=float,
    )
    runs = Runs(
        controller=np.array([spec.controllers[i] for i in c], dtype=object),
        grid=g,
        sample=r,
        ok=np.ones(rows, dtype=bool),
        metrics={m: np.repeat(factor[:, None], n, axis=1) for m in REPORT_METRICS},
    )
    table = degradation(spec, runs)
    for i, law in enumerate(spec.controllers):
        ideal, rate, delay = table[law]
        assert ideal["path"] is None and ideal[ERROR_METRIC] == (1 + i) * 2 * 1
        assert rate["path"] == RATE_PATH and rate[f"{ERROR_METRIC}_ratio"] == 11 / 2
        assert delay["path"] == "sensing.delay" and delay["chatter_hf_ratio"] == 2.0


def test_divergences_count_the_failed_runs_at_each_level(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    spec = load_hardware_study(path, samples=3)
    rows = spec.n_rows
    c, g, r = np.array([spec.locate(i) for i in range(rows)]).T
    law = np.array([spec.controllers[i] for i in c], dtype=object)
    every = np.array([spec.grid_point(gi)[RATE_PATH] for gi in g])
    # the proposed law fails at the slow rate in samples 0 and 1; nothing else fails
    ok = ~((law == PROPOSED_LAW) & (every == 10) & (r < 2))
    nan = np.full((rows, 2), np.nan)
    runs = Runs(controller=law, grid=g, sample=r, ok=ok, metrics={m: nan for m in REPORT_METRICS})
    table = divergences(spec, runs)
    per_law = rows // len(spec.controllers)
    assert table["totals"] == {
        name: [4 if name == PROPOSED_LAW else 0, per_law] for name in spec.controllers
    }
    levels = {(row["path"], row["value"]): row for row in table["levels"]}
    assert list(levels) == [(p, v) for p, values in spec.grid for v in values]
    assert levels[(RATE_PATH, 10)][PROPOSED_LAW] == [4, per_law // 2]
    assert levels[(RATE_PATH, 1)][PROPOSED_LAW] == [0, per_law // 2]
    assert levels[("sensing.delay", 0)][PROPOSED_LAW] == [2, per_law // 2]
    assert all(levels[k]["ctc"][0] == 0 for k in levels)


# Slow: the study's four laws compile a hardware lanes kernel each on its worker.
@pytest.mark.slow
def test_the_command_writes_the_report_with_the_figure_and_both_verdicts(tmp_path, capsys):
    study = tmp_path / "tiny.toml"
    study.write_text(TINY)
    out = tmp_path / "out"
    args = ["hardware", "--study", str(study), "--out", str(out), "--workers", "1"]
    # bad input: one line naming the field, exit 2, nothing written
    assert main([*args, "--samples", "0", "--quiet"]) == 2
    assert "--samples" in capsys.readouterr().err and not out.exists()
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    bad = ["hardware", "--study", str(study), "--out", str(tmp_path / "foreign"), "--quiet"]
    assert main(bad) == 2
    assert "--out" in capsys.readouterr().err

    assert main([*args, "--point-samples", "2", "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert (out / FIGURE).is_file() and f"]({FIGURE})" in report
    data = json.loads((out / "hardware.json").read_text())
    assert [c["id"] for c in data["claims"]] == ["tracking", "chattering"]
    assert data["point"]["where"] == REALISTIC_POINT
    for claim in data["claims"] + data["ideal_claims"]:
        assert claim["verdict"] in ("holds", "does not hold")
        assert f"**{claim['claim']}: {claim['verdict'].upper()}.**" in report
    assert data["claims"][0]["samples"] == 2 and data["ideal_claims"][0]["samples"] == 1
    assert "## Where the loops diverge" in report
    lost = data["divergences"]
    assert set(lost["totals"]) == set(LAW_NAMES)
    assert sum(t[1] for t in lost["totals"].values()) == data["grid"]["rows"]
    for law in LAW_NAMES:
        ideal = data["degradation"][law][0]
        assert ideal["path"] is None and ideal[f"{ERROR_METRIC}_ratio"] == pytest.approx(1.0)

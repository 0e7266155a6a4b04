"""The batched engine agrees with single runs, whatever the threads."""

from __future__ import annotations

import json
import subprocess
import sys
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import robosmc
from _batch_scenarios import hardware_overrides
from _batch_scenarios import mixed as _mixed
from robosmc.control.laws import PROPOSED_LAW
from robosmc.errors import ConfigError
from robosmc.sim import batch
from robosmc.sim.lanes import LANES, from_lanes, to_lanes


# One law in the fast tier, the others slow: each law's lanes are a compilation of their own.
@pytest.mark.parametrize(
    "controller",
    [
        n if n == PROPOSED_LAW else pytest.param(n, marks=pytest.mark.slow)
        for n in robosmc.control.LAW_NAMES
    ],
)
def test_lanes_equal_the_scalar_kernel_bit_for_bit(controller):
    """SIMD lanes (robosmc.sim.lanes) compute exactly what the per-scenario kernel computes.

    Eleven scenarios: a full group of LANES and a partial one; noise, differing disturbances,
    torque limits and a filter on some of them.
    """
    scenarios = [
        sc.replace(
            **{
                "sim.tau_max": (120.0, 8.0) if b % 3 == 0 else None,
                "sim.tau_filter_tc": 1e-3 if b % 2 else None,
            }
        )
        for b, sc in enumerate(_mixed(controller, 11, 0.4))
    ]
    lanes = robosmc.simulate_batch(scenarios, lanes=True)
    scalar = robosmc.simulate_batch(scenarios, lanes=False)
    assert lanes.info["lanes"] == LANES and scalar.info["lanes"] == 1
    np.testing.assert_array_equal(lanes.status, scalar.status)
    for name in scalar.metrics:
        np.testing.assert_array_equal(lanes.metrics[name], scalar.metrics[name])


def test_lanes_keep_metrics_only():
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.01})
    assert robosmc.simulate_batch([base], record_every=5).info["lanes"] == 1
    with pytest.raises(ValueError, match="metrics only"):
        robosmc.simulate_batch([base], record_every=5, lanes=True)


def test_identical_with_one_and_two_threads_and_any_block():
    """Three groups of lanes: two threads run spans of one and two groups side by side."""
    scenarios = _mixed("stismc", 2 * LANES + 3, 1.1)
    one = robosmc.simulate_batch(scenarios, threads=1)
    two = robosmc.simulate_batch(scenarios, threads=2, block=777)
    for name in one.metrics:
        np.testing.assert_array_equal(one.metrics[name], two.metrics[name])
    np.testing.assert_array_equal(one.status, two.status)
    assert two.info["threads"] == 2


@given(units=st.integers(0, 300), threads=st.integers(1, 64))
def test_thread_spans_cut_the_range_into_near_equal_contiguous_parts(units, threads):
    spans = batch.thread_spans(units, threads)
    assert 1 <= len(spans) <= max(1, min(threads, units))
    assert spans[0][0] == 0 and spans[-1][1] == units
    assert all(a[1] == b[0] for a, b in pairwise(spans))
    sizes = [b - a for a, b in spans]
    assert max(sizes) - min(sizes) <= 1


# A batch's forms and tables work the same whatever the law: the shared-table, divergence,
# last-block and compact-form tests all run the computed-torque law's ideal kernels (one
# compilation for the four).


def test_shared_disturbance_table_gives_the_same_numbers():
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.3})
    shared = robosmc.simulate_batch(base, {"robot.m2": np.array([1.3, 1.7])})
    assert shared.info["shared_disturbance"]
    for b, sc in enumerate(shared.scenarios):
        single = robosmc.simulate(sc).loop_metrics
        for name, value in single.items():
            np.testing.assert_array_equal(shared.metrics[name][b], value)


def test_decimated_traces_equal_the_single_record():
    scenarios = _mixed("stismc", 3, 0.2)
    res = robosmc.simulate_batch(scenarios, record_every=7)
    for b, sc in enumerate(scenarios):
        single = robosmc.simulate(sc)
        np.testing.assert_array_equal(res.t, single.t[::7])
        for name in ("q", "tau", "d_hat", "d"):
            np.testing.assert_array_equal(res.traces[name][b], getattr(single, name)[::7])


def test_a_diverging_scenario_is_marked_and_the_rest_complete():
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.5, "sim.dt": 1e-3})
    gains = {"controller.kp": np.array([25.0, 1e9, 30.0])}
    res = robosmc.simulate_batch(base, gains)
    assert res.info["lanes"] > 1
    # The lane that stops keeps its time and offending state, as the scalar kernel does;
    # the others, in the same SIMD group, are unaffected.
    scalar = robosmc.simulate_batch(base, gains, lanes=False)
    assert res.reasons == scalar.reasons
    np.testing.assert_array_equal(res.t_stop, scalar.t_stop)
    np.testing.assert_array_equal(res.metrics["rms"], scalar.metrics["rms"])
    assert res.diverged.tolist() == [False, True, False]
    assert 0.0 < res.t_stop[1] < 0.5 and np.isnan(res.t_stop[0])
    assert "exceeded state_bound" in res.reasons[1] or "non-finite" in res.reasons[1]
    assert res.reasons[0] is None
    assert np.all(np.isnan(res.metrics["rms"][1]))
    assert np.all(np.isfinite(res.metrics["rms"][[0, 2]]))


def test_a_shorter_last_block_calls_the_kernel_of_the_others():
    """Blocks of 200 of 501 samples: the last block's tables are passed contiguous, as the
    others' are, so it runs the same compiled kernel (a non-contiguous slice is typed apart
    by numba and compiled again) and the run is that of a single block."""
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.5, "sim.dt": 1e-3})
    gains = {"controller.kp": np.array([25.0, 30.0])}
    for lanes, kernel in ((True, batch._batch_lanes_jit), (False, batch._batch_block_jit)):
        whole = robosmc.simulate_batch(base, gains, lanes=lanes)
        compiled = set(kernel.signatures)
        blocks = robosmc.simulate_batch(base, gains, lanes=lanes, block=200)
        assert set(kernel.signatures) == compiled
        for name in whole.metrics:
            np.testing.assert_array_equal(blocks.metrics[name], whole.metrics[name])


def test_compact_form_equals_the_list():
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.2})
    masses = np.array([1.4, 1.6])
    compact = robosmc.simulate_batch(base, {"robot.m2": masses})
    listed = robosmc.simulate_batch([base.replace(**{"robot.m2": m}) for m in masses])
    np.testing.assert_array_equal(compact.metrics["rms"], listed.metrics["rms"])


def test_batch_rejects_mixed_controllers_and_grids():
    a = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.1})
    with pytest.raises(ConfigError, match=r"controller\.name"):
        robosmc.simulate_batch([a, robosmc.paper_scenario("smc").replace(**{"sim.t_final": 0.1})])
    with pytest.raises(ConfigError, match=r"sim\.dt"):
        robosmc.simulate_batch([a, a.replace(**{"sim.dt": 2e-4})])
    with pytest.raises(ConfigError, match="same length"):
        robosmc.simulate_batch(a, {"robot.m1": [0.5], "robot.m2": [1.0, 2.0]})
    with pytest.raises(ConfigError, match=r"robot\.m9"):
        robosmc.simulate_batch(a, {"robot.m9": [0.5]})


MEMORY_PROBE = """
import json, sys, numpy as np, robosmc
from robosmc.bench import peak_rss_mb
t_final = float(sys.argv[1])
base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": t_final})
rng = np.random.default_rng(0)
res = robosmc.simulate_batch(base, {"robot.m2": rng.uniform(1.2, 1.8, 10_000)})
print(json.dumps({"peak_mb": peak_rss_mb(), "ok": int((~res.diverged).sum())}))
"""


@pytest.mark.slow
def test_memory_of_ten_thousand_scenarios_does_not_grow_with_the_horizon():
    """B = 10,000, metrics only: resident memory far below 1 GiB and flat in T.

    A first probe compiles the kernel into numba's cache, if it is not there yet (compiling
    takes memory of its own, once): it too stays below 1 GiB. The two probes compared for
    the horizon then run the cached kernel. The computed-torque law's ideal kernel, which
    the tests above compile.
    """
    peaks = []
    for t_final in (0.001, 0.01, 0.04):
        proc = subprocess.run(
            [sys.executable, "-c", MEMORY_PROBE, str(t_final)],
            capture_output=True,
            text=True,
            check=True,
        )
        out = json.loads(proc.stdout.strip().splitlines()[-1])
        assert out["ok"] == 10_000
        peaks.append(out["peak_mb"])
    assert max(peaks) < 1024, peaks
    assert abs(peaks[2] - peaks[1]) < 32, peaks


# --------------------------------------------------------------------------- control rate
# A control period of several plant steps in the batched engine (docs/model.md §4).
#
# With ``sim.control_every = c`` the law runs at every c-th sample and its torque is held
# over c plant steps. The batched engine, with and without SIMD lanes, must compute exactly
# what single runs compute, for every law, with measurement noise on (the generator then
# advances once per control sample, not per plant step) and the hardware stages of
# docs/model.md §7 (which run at the control samples), and on a horizon that is no
# multiple of the control period. Public API only: ``robosmc.simulate``,
# ``robosmc.simulate_batch`` and the attributes of its result.

B = 11  # scenarios: prime, so no SIMD width divides it (a full group and a partial one)
T_FINAL = 0.2501  # [s] 2501 samples at the paper's dt: no multiple of 3 or 10
RECORDED = ("q", "dq", "q_ref", "tau", "w", "d")


def batch_inputs(
    controller: str, control_every: int, limits: bool
) -> tuple[robosmc.Scenario, dict[str, np.ndarray]]:
    """A base scenario and per-scenario overrides: masses, gains, start, noise and seeds."""
    rng = np.random.default_rng(control_every)
    extra = {"sim.tau_max": (60.0, 12.0)} if limits else {}
    base = robosmc.paper_scenario(controller).replace(
        **{"sim.t_final": T_FINAL, "sim.control_every": control_every, **extra}
    )
    gain = next(iter(base.controller.gains.as_dict()))
    g0 = np.asarray(base.controller.gains.as_dict()[gain])
    overrides = {
        "robot.m2": rng.uniform(1.2, 1.8, B),
        "robot.m1_nominal": rng.uniform(0.3, 0.5, B),
        f"controller.{gain}": g0 * rng.uniform(0.8, 1.2, B),
        "initial.q0": rng.uniform([0.8, 1.3], [1.2, 1.7], (B, 2)),
        "noise.q_std": rng.uniform(1e-5, 1e-3, B),
        "noise.dq_std": rng.uniform(1e-4, 1e-2, B),
        "noise.seed": np.arange(B) + 100,
    }
    if limits:
        overrides["sim.tau_filter_tc"] = rng.uniform(1e-3, 1e-2, B)
        overrides.update(hardware_overrides(B, rng))  # every stage of docs/model.md §7
    return base, overrides


def assert_metrics_equal_single(batch_metrics: dict, b: int, single: robosmc.SimResult) -> None:
    assert set(batch_metrics) == set(single.loop_metrics)
    for name, value in single.loop_metrics.items():
        np.testing.assert_allclose(batch_metrics[name][b], value, rtol=1e-12, atol=0)


# Noise, torque limits, the motor lag, the sensing and actuation stages and friction all
# on: the loop features of the mixed batches of the lanes test above (one kernel per law), so
# that these tests compile no kernel of their own; the proposed law's in the fast tier, the
# others slow, as above.
@pytest.mark.parametrize("control_every", [3, 10])
@pytest.mark.parametrize(
    "controller",
    [
        n if n == PROPOSED_LAW else pytest.param(n, marks=pytest.mark.slow)
        for n in robosmc.control.LAW_NAMES
    ],
)
def test_batch_and_lanes_equal_single_runs(controller, control_every):
    base, overrides = batch_inputs(controller, control_every, limits=True)
    scalar = robosmc.simulate_batch(base, overrides, lanes=False, record_every=1)
    lanes = robosmc.simulate_batch(base, overrides, lanes=True)
    assert scalar.size == lanes.size == B
    assert not scalar.diverged.any()
    np.testing.assert_array_equal(lanes.status, scalar.status)
    for name in scalar.metrics:
        np.testing.assert_array_equal(lanes.metrics[name], scalar.metrics[name])
    for b, sc in enumerate(scalar.scenarios):
        assert sc.sim.control_every == control_every and sc == lanes.scenarios[b]
        single = robosmc.simulate(sc)
        np.testing.assert_array_equal(scalar.t, single.t)
        for name in RECORDED:
            np.testing.assert_array_equal(scalar.traces[name][b], getattr(single, name))
        assert_metrics_equal_single(scalar.metrics, b, single)
        assert_metrics_equal_single(lanes.metrics, b, single)


def test_the_control_period_changes_the_run():
    """The torque is held over the period: a batch at c = 10 is not the batch at c = 1."""
    base, overrides = batch_inputs("stismc", 10, True)
    held = robosmc.simulate_batch(base, overrides, record_every=1, lanes=False)
    tau = held.traces["tau"]
    for k0 in range(0, tau.shape[1] - 10, 10):
        np.testing.assert_array_equal(tau[:, k0 : k0 + 10], tau[:, k0 : k0 + 1].repeat(10, 1))
    fast = robosmc.simulate_batch(base.replace(**{"sim.control_every": 1}), overrides)
    assert not np.array_equal(fast.metrics["rms"], held.metrics["rms"])


def test_lane_layout_round_trip():
    a = np.arange(11 * 2 * 3, dtype=float).reshape(11, 2, 3)
    lanes = to_lanes(a)
    assert lanes.shape == (2, 2, 3, LANES) and lanes.flags.c_contiguous
    assert lanes[1, 0, 2, 2] == a[LANES + 2, 0, 2]
    np.testing.assert_array_equal(from_lanes(lanes, 11), a)

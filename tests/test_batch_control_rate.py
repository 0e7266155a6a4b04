"""A control period of several plant steps in the batched engine (docs/model.md §4).

With ``sim.control_every = c`` the law runs at every c-th sample and its torque is held
over c plant steps. The batched engine, with and without SIMD lanes, must compute exactly
what single runs compute, for every law, with measurement noise on (the generator then
advances once per control sample, not per plant step) and the hardware stages of
docs/model.md §7 (which run at the control samples), and on a horizon that is no
multiple of the control period. Public API only: ``robosmc.simulate``,
``robosmc.simulate_batch`` and the attributes of its result.
"""

from __future__ import annotations

import numpy as np
import pytest

import robosmc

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
        # The hardware stages of docs/model.md §7, different in every scenario, some off.
        i = np.arange(B)
        overrides.update(
            {
                "sensing.encoder_counts": np.where(i % 3 == 0, 0, 1 << 16),
                "sensing.delay": i % 3,
                "sensing.dq_estimator": [("exact", "levant", "filtered")[j % 3] for j in i],
                "sensing.dq_cutoff": np.full(B, 300.0),
                "sensing.levant_lipschitz": np.full(B, 2000.0),
                "actuation.delay": i % 2,
                "actuation.rate_limit": np.where(i % 2 == 0, 1e5, 5e3),
                "friction.coulomb": np.where(i % 3 == 2, 0.0, 0.5),
                "friction.viscous": rng.uniform(0.0, 0.3, B),
            }
        )
    return base, overrides


def assert_metrics_equal_single(batch_metrics: dict, b: int, single: robosmc.SimResult) -> None:
    assert set(batch_metrics) == set(single.loop_metrics)
    for name, value in single.loop_metrics.items():
        np.testing.assert_allclose(batch_metrics[name][b], value, rtol=1e-12, atol=0)


# Noise, torque limits, the motor lag, the sensing and actuation stages and friction all
# on: the loop features of the mixed batches of tests/test_batch.py (one kernel per law), so
# that this file compiles no kernel of its own.
@pytest.mark.parametrize("control_every", [3, 10])
@pytest.mark.parametrize("controller", robosmc.control.LAW_NAMES)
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

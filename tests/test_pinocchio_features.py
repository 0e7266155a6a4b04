"""The URDF fast path with measurement noise, torque limits and the torque filter on.

A scenario with ``robot.kind = "urdf"`` on the shipped two-link URDF (the paper's arm; its
dynamics match the analytic model to ~1e-10, docs/robots.md) must give the analytic arm's
run, and its compiled path must equal its readable ``backend="python"`` path
(docs/model.md §4). Pinocchio comes with the dev extra: these tests never skip.
"""

from __future__ import annotations

import numpy as np
import pytest

import robosmc
from robosmc.robots.pinocchio_robot import two_link_urdf_path

SIGNALS = ("q", "dq", "q_ref", "tau", "w", "s", "d_hat", "d")
LIMIT_FRACTION = 0.7  # torque limits at this fraction of the unlimited run's peak: they bind


def analytic_scenario(law: str, control_every: int, t_final: float) -> robosmc.Scenario:
    """The paper's run with noise and the torque filter on, and limits that bind."""
    free = robosmc.paper_scenario(law).replace(
        **{
            "sim.t_final": t_final,
            "sim.control_every": control_every,
            "sim.tau_filter_tc": 2e-3,
            "noise.q_std": 1e-4,
            "noise.dq_std": 1e-3,
            "noise.seed": 3,
        }
    )
    peak = np.max(np.abs(robosmc.simulate(free).tau), axis=0)
    return free.replace(**{"sim.tau_max": (LIMIT_FRACTION * peak).tolist()})


def urdf_scenario(analytic: robosmc.Scenario) -> robosmc.Scenario:
    """The same run on the URDF: J1, J2 as armature, m̂ = 0.8 m as Table 1's (0.4, 1.2)."""
    r = analytic.robot
    assert (r.m1_nominal / r.m1, r.m2_nominal / r.m2) == pytest.approx((0.8, 0.8), rel=1e-15)
    assert (r.m1, r.m2, r.l1, r.l2) == (0.5, 1.5, 1.0, 0.85)  # the shipped URDF's values
    return analytic.replace(
        **{
            "robot.kind": "urdf",
            "robot.urdf": str(two_link_urdf_path()),
            "robot.armature": [r.J1, r.J2],
            "robot.nominal": "scale",
            "robot.mass_scale_nominal": 0.8,
        }
    )


def assert_same_signals(a: robosmc.SimResult, b: robosmc.SimResult, atol: float) -> None:
    np.testing.assert_array_equal(a.t, b.t)
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        if y is None:
            assert x is None, name
            continue
        np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)


@pytest.mark.parametrize("control_every", [1, 3])
@pytest.mark.parametrize("law", robosmc.control.LAW_NAMES)
def test_urdf_run_with_noise_limits_and_filter_equals_the_analytic_arm(law, control_every):
    analytic_sc = analytic_scenario(law, control_every, 0.2)
    analytic = robosmc.simulate(analytic_sc)
    urdf = robosmc.simulate(urdf_scenario(analytic_sc))
    # The features are in play: the limits bind, the noise moves the torque.
    limits = np.array(analytic_sc.sim.tau_max)
    np.testing.assert_array_equal(np.max(np.abs(analytic.tau), axis=0), limits)
    quiet = robosmc.simulate(analytic_sc.replace(**{"noise.q_std": 0.0, "noise.dq_std": 0.0}))
    assert np.max(np.abs(quiet.tau - analytic.tau)) > 1e-3
    assert_same_signals(urdf, analytic, atol=1e-9)
    for key, value in analytic.loop_metrics.items():
        np.testing.assert_allclose(urdf.loop_metrics[key], value, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("law", robosmc.control.LAW_NAMES)
def test_urdf_fast_path_equals_its_python_path(law):
    sc = urdf_scenario(analytic_scenario(law, 3, 0.02))
    fast = robosmc.simulate(sc)
    slow = robosmc.simulate(sc, backend="python")
    assert_same_signals(fast, slow, atol=1e-12)
    for key, value in slow.loop_metrics.items():
        np.testing.assert_allclose(fast.loop_metrics[key], value, rtol=1e-12, atol=1e-12)

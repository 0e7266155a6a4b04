"""Identities of the two-link arm's dynamics (docs/model.md §1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robosmc.robots import RobotModel, TwoLinkArm, TwoLinkParams

angles = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False)
rates = st.floats(-10.0, 10.0, allow_nan=False)
vec2 = st.tuples(angles, angles).map(np.array)
rate2 = st.tuples(rates, rates).map(np.array)
VARIANTS = ["physical", "paper_literal"]


@pytest.fixture(params=VARIANTS)
def arm(request) -> TwoLinkArm:
    return TwoLinkArm(TwoLinkParams(), request.param)


def test_satisfies_protocol():
    assert isinstance(TwoLinkArm(), RobotModel)


@given(q=vec2)
def test_mass_matrix_symmetric_positive_definite(q):
    for variant in VARIANTS:
        M = TwoLinkArm(variant=variant).mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0.0)


def _mdot(arm: TwoLinkArm, q, dq, eps=1e-6):
    return (arm.mass_matrix(q + eps * dq) - arm.mass_matrix(q - eps * dq)) / (2 * eps)


@given(q=vec2, dq=rate2)
def test_mdot_minus_2c_is_skew_for_physical_model(q, dq):
    arm = TwoLinkArm()
    N = _mdot(arm, q, dq) - 2.0 * arm.coriolis_matrix(q, dq)
    np.testing.assert_allclose(N, -N.T, atol=1e-7)


def test_mdot_minus_2c_is_not_skew_for_paper_literal():
    arm = TwoLinkArm(variant="paper_literal")
    q, dq = np.array([0.3, 0.9]), np.array([1.0, -0.5])
    N = _mdot(arm, q, dq) - 2.0 * arm.coriolis_matrix(q, dq)
    assert np.max(np.abs(N + N.T)) > 0.1


@given(q=vec2, dq=rate2)
def test_coriolis_matrix_times_dq_is_bias_minus_gravity(q, dq):
    for variant in VARIANTS:
        arm = TwoLinkArm(variant=variant)
        np.testing.assert_allclose(
            arm.coriolis_matrix(q, dq) @ dq + arm.gravity_torque(q),
            arm.bias_torque(q, dq),
            rtol=1e-12,
            atol=1e-10,
        )


@given(q=vec2, dq=rate2, ddq=rate2)
def test_inverse_and_forward_dynamics_identities(q, dq, ddq):
    for variant in VARIANTS:
        arm = TwoLinkArm(variant=variant)
        np.testing.assert_allclose(
            arm.bias_torque(q, dq), arm.inverse_dynamics(q, dq, np.zeros(2)), atol=1e-12
        )
        np.testing.assert_allclose(
            arm.gravity_torque(q), arm.inverse_dynamics(q, np.zeros(2), np.zeros(2)), atol=1e-12
        )
        tau = arm.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(
            arm.mass_matrix(q) @ ddq + arm.bias_torque(q, dq), tau, rtol=1e-12, atol=1e-10
        )
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, tau), ddq, rtol=1e-10, atol=1e-10)


def test_gravity_is_gradient_of_potential():
    arm = TwoLinkArm()
    from robosmc.robots.two_link import two_link_potential_energy

    q, eps = np.array([0.4, -1.2]), 1e-6
    grad = [
        (
            two_link_potential_energy(arm.packed, q + eps * e)
            - two_link_potential_energy(arm.packed, q - eps * e)
        )
        / (2 * eps)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(grad, arm.gravity_torque(q), rtol=1e-8)


def test_energy_conserved_without_torque_or_disturbance():
    """tau = 0, tau_ext = 0: RK4 at dt = 1e-4 keeps the energy to 1e-9 J over 5 s."""
    import robosmc
    from robosmc.sim.drive import run_loop
    from robosmc.sim.kernel_io import pack
    from robosmc.sim.loop import R_DQ, R_Q, R_TAU

    sc = robosmc.paper_scenario("ctc").replace(
        **{"sim.t_final": 5.0, "disturbance.terms": [[], []], "initial.dq0": [0.0, 0.5]}
    )
    # A torque limit of 0 clips the applied torque to exactly zero: the plant runs unforced.
    inp = pack(sc).replace(tau_max=np.zeros(2))
    out = run_loop(inp)
    assert out.status == 0
    q, dq = out.rec[:, R_Q], out.rec[:, R_DQ]
    assert np.all(out.rec[:, R_TAU] == 0.0)
    arm = TwoLinkArm()
    energy = np.array([arm.energy(q[k], dq[k]) for k in range(0, q.shape[0], 500)])
    assert np.ptp(energy) <= 1e-9
    assert np.ptp(q[:, 0]) > 0.5  # it really moved


def test_bad_parameters_rejected():
    with pytest.raises(ValueError, match="m1"):
        TwoLinkParams(m1=0.0)
    with pytest.raises(ValueError, match="variant"):
        TwoLinkParams().to_array("bogus")  # type: ignore[arg-type]

"""Properties of the control laws (docs/model.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robosmc
from robosmc.control import (
    CTCGains,
    NTSMCGains,
    SMCGains,
    STISMCGains,
    SuperTwistingGains,
    simulate_supertwisting,
)
from robosmc.control.laws import LAW_NAMES, law_id, law_init, law_step


def exact_model(controller: str, t_final: float, **overrides) -> robosmc.Scenario:
    """Nominal = true model, no disturbance."""
    return robosmc.paper_scenario(controller, q0=(0.2, 2.0)).replace(
        **{
            "robot.m1_nominal": 0.5,
            "robot.m2_nominal": 1.5,
            "disturbance.terms": [[], []],
            "sim.t_final": t_final,
            **overrides,
        }
    )


def test_ctc_exact_model_regulates_to_1e_9():
    """Exact model, no disturbance, a set point: the error vanishes below 1e-9."""
    sc = exact_model(
        "ctc",
        8.0,
        **{"reference.terms": [[], []], "reference.offset": [1.0, 1.5], "initial.q0": [0.6, 1.9]},
    )
    res = robosmc.simulate(sc)
    assert np.max(np.abs(res.e[0])) > 0.3
    late = res.t >= 7.0
    assert np.max(np.abs(res.e[late])) <= 1e-9


def test_ctc_exact_model_tracks_the_paper_trajectory_to_1e_9():
    """Exact model, no disturbance, start on eq. 19: once the reference's jerk has decayed,
    the zero-order hold's O(dt) error has too, and CTC tracks to below 1e-9."""
    res = robosmc.simulate(exact_model("ctc", 20.0))
    assert np.max(np.abs(res.e)) < 2e-5  # the hold's error while the reference is fast
    assert np.max(np.abs(res.e[res.t >= 10.0])) <= 1e-9


def test_ctc_exact_model_tracks_to_first_order_in_dt():
    """On the moving reference the only error is the zero-order hold's, O(dt)."""
    errs = []
    for dt in (1e-3, 1e-4, 1e-5):
        res = robosmc.simulate(exact_model("ctc", 1.0, **{"sim.dt": dt}))
        errs.append(np.max(np.abs(res.e)))
    assert errs[2] <= 1e-5
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 10.0, rtol=0.1)


@pytest.mark.parametrize("d", [np.array([1.0, -0.5]), None], ids=["constant", "slow"])
def test_supertwisting_recovers_the_disturbance_as_minus_v(d):
    if d is None:

        def dist(t):
            return np.array([0.5 * math.sin(0.5 * t), 0.3 + 0.2 * math.cos(0.3 * t)])

    else:

        def dist(t):
            return d

    run = simulate_supertwisting(dist, np.array([0.2, -0.1]), t_final=6.0, dt=1e-4)
    settled = run.t >= 2.0
    err = np.abs(run.d_hat[settled] - run.d[settled])
    assert np.max(err) < 5e-3
    assert np.max(np.abs(run.x[settled])) < 1e-5


def test_supertwisting_with_input_matrix():
    B = np.array([[2.0, 0.3], [0.0, 0.5]])
    run = simulate_supertwisting(
        lambda t: np.array([0.4, -0.2]), np.array([0.1, 0.1]), B=B, t_final=6.0
    )
    np.testing.assert_allclose(run.d_hat[-1], [0.4, -0.2], atol=2e-3)


def test_ismc_sliding_variable_starts_at_zero():
    res = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.05}))
    np.testing.assert_array_equal(res.s[0], [0.0, 0.0])
    np.testing.assert_array_equal(res.d_hat[0], [0.0, 0.0])
    assert np.max(np.abs(res.s[1:])) > 0.0


def test_proposed_law_estimates_the_lumped_disturbance():
    """d_hat = -v follows d = ddq - ddq_ref - w once sliding (paper Figs 8-9)."""
    res = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 4.0}))
    late = res.t >= 2.0
    slow = np.convolve(res.d[late, 0], np.ones(100) / 100, mode="valid")  # 100 Hz removed
    slow_hat = np.convolve(res.d_hat[late, 0], np.ones(100) / 100, mode="valid")
    assert np.max(np.abs(slow_hat - slow)) < 0.05 * np.max(np.abs(slow))


def _step(name, gains, e, de):
    n = e.shape[0]
    P = gains.to_array(n)
    z, z_next, aux, w = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 2)), np.zeros(n)
    law_init(law_id(name), P, e, de, z)
    law_step(law_id(name), P, z, e, de, 1e-4, w, z_next, aux)
    return w, aux


def test_ntsmc_finite_at_zero_error_rate():
    for e in (np.array([0.1, -0.2]), np.zeros(2)):
        w, _ = _step("ntsmc", NTSMCGains(), e, np.zeros(2))
        assert np.all(np.isfinite(w))
    res = robosmc.simulate(
        robosmc.paper_scenario("ntsmc", q0=(0.2, 2.0)).replace(**{"sim.t_final": 0.5})
    )
    assert np.all(np.isfinite(res.tau))


def test_law_formulas_at_one_state():
    e, de = np.array([0.3, -0.1]), np.array([-0.2, 0.4])
    w, _ = _step("ctc", CTCGains(), e, de)
    np.testing.assert_allclose(w, -25 * e - 10 * de)
    w, aux = _step("smc", SMCGains(), e, de)
    s = 6 * e + de
    np.testing.assert_allclose(aux[:, 0], s)
    np.testing.assert_allclose(w, -6 * de - 4.3 * np.clip(s / 0.009, -1, 1) - 2.6 * s)
    w, aux = _step("ntsmc", NTSMCGains(), e, de)
    sig = lambda x, a: np.abs(x) ** a * np.sign(x)  # noqa: E731
    s = e + sig(de, 1.5)
    np.testing.assert_allclose(aux[:, 0], s)
    np.testing.assert_allclose(
        w, -sig(de, 0.5) / 1.5 - 2.5 * np.clip(s / 0.009, -1, 1) - 2.5 * sig(s, 0.5)
    )
    # Proposed, first sample: s = 0, v = 0, so w = u_nom.
    w, aux = _step("stismc", STISMCGains(), e, de)
    u_nom = -35 * e / np.linalg.norm(e) ** (2 / 3) - 15 * de / np.linalg.norm(de) ** 0.5
    np.testing.assert_allclose(w, u_nom, rtol=1e-14)


def test_zero_vector_conventions():
    w, _ = _step("stismc", STISMCGains(), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(w, [0.0, 0.0])


def test_gains_validation_and_per_joint_values():
    assert SMCGains(alpha=(6.0, 7.0)).to_array(2)[:, 0].tolist() == [6.0, 7.0]
    with pytest.raises(ValueError, match="phi"):
        SMCGains(phi=0.0)
    with pytest.raises(ValueError, match="gamma"):
        NTSMCGains(gamma=0.5)
    with pytest.raises(ValueError, match="finite"):
        CTCGains(kp=float("nan"))
    with pytest.raises(ValueError, match="entries"):
        SuperTwistingGains(k1=(1.0, 2.0, 3.0)).to_array(2)


def test_every_law_has_paper_defaults():
    expected = {
        "ctc": {"kp": 25.0, "kv": 10.0},
        "smc": {"alpha": 6.0, "k1": 4.3, "k2": 2.6, "phi": 0.009},
        "ntsmc": {"k1": 2.5, "k2": 2.5, "beta": 1.0, "gamma": 1.5},
        "stismc": {"eta1": 35.0, "eta2": 15.0, "k1": 2.1, "k2": 40.0, "k3": 2.5, "k4": 60.0},
    }
    for name in LAW_NAMES:
        gains = robosmc.paper_scenario(name).controller.gains.as_dict()
        for key, value in expected[name].items():
            assert gains[key] == value


# The paper's two-link arm written out from eq. 17 and Table 1 (l1 = 1 m, l2 = 0.85 m,
# J1 = J2 = 5 kg m², g = 9.8 m/s²), independently of robosmc.robots, for the checks below.
L1, L2, J1, J2, GRAV = 1.0, 0.85, 5.0, 5.0, 9.8
M_TRUE, M_NOMINAL = (0.5, 1.5), (0.4, 1.2)  # (m1, m2) true and nominal, Table 1


def eq17_mass_matrix(q, m1: float, m2: float) -> np.ndarray:
    c2 = math.cos(q[1])
    m12 = m2 * L2**2 + m2 * L1 * L2 * c2
    return np.array(
        [
            [(m1 + m2) * L1**2 + m2 * L2**2 + 2 * m2 * L1 * L2 * c2 + J1, m12],
            [m12, m2 * L2**2 + J2],
        ]
    )


def eq17_bias(q, dq, m1: float, m2: float) -> np.ndarray:
    """C(q, dq) dq + G(q) of the physically consistent model."""
    h = m2 * L1 * L2 * math.sin(q[1])
    c12 = math.cos(q[0] + q[1])
    coriolis = np.array([-h * (2 * dq[0] * dq[1] + dq[1] ** 2), h * dq[0] ** 2])
    gravity = GRAV * np.array([(m1 + m2) * L1 * math.cos(q[0]) + m2 * L2 * c12, m2 * L2 * c12])
    return coriolis + gravity


def eq18_external_torque(t: float) -> np.ndarray:
    fast = 0.5 * math.sin(200 * math.pi * t)
    return np.array([2 * math.sin(t) + fast, math.cos(2 * t) + fast])


SAMPLES = (0, 57, 200)


def test_estimate_in_torque_units_is_nominal_mass_matrix_times_d_hat():
    """tau_d_hat = M0(q) d_hat (docs/model.md §3), M0 the eq. 17 matrix with Table 1's m̂1, m̂2."""
    res = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.02}))
    tau_hat = res.tau_d_hat
    assert np.max(np.abs(res.d_hat[SAMPLES[-1]])) > 1e-3  # a non-trivial estimate
    for k in SAMPLES:
        expected = eq17_mass_matrix(res.q[k], *M_NOMINAL) @ res.d_hat[k]
        np.testing.assert_allclose(tau_hat[k], expected, rtol=1e-13, atol=1e-15)
    assert robosmc.simulate(res.scenario.replace(**{"controller.name": "ctc"})).tau_d_hat is None


@pytest.mark.parametrize("name", LAW_NAMES)
def test_recorded_disturbance_is_the_true_plants_acceleration_minus_the_command(name):
    """d = ddq - ddq_ref - w with ddq from the true eq. 17 plant at t_k, the applied torque
    and the eq. 18 disturbance; and tau = M0 (ddq_ref + w) + C0 dq + G0 (docs/model.md §3)."""
    res = robosmc.simulate(robosmc.paper_scenario(name).replace(**{"sim.t_final": 0.02}))
    for k in SAMPLES:
        q, dq = res.q[k], res.dq[k]
        ddq = np.linalg.solve(
            eq17_mass_matrix(q, *M_TRUE),
            res.tau[k] + eq18_external_torque(res.t[k]) - eq17_bias(q, dq, *M_TRUE),
        )
        np.testing.assert_allclose(
            res.d[k], ddq - res.ddq_ref[k] - res.w[k], rtol=1e-10, atol=1e-10
        )
        tau = eq17_mass_matrix(q, *M_NOMINAL) @ (res.ddq_ref[k] + res.w[k]) + eq17_bias(
            q, dq, *M_NOMINAL
        )
        np.testing.assert_allclose(res.tau[k], tau, rtol=1e-12, atol=1e-12)

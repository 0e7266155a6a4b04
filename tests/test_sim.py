"""The sampled-data loop: integrator order, sampling semantics, divergence (docs/model.md §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robosmc
from robosmc.errors import SimulationDiverged
from robosmc.robots.build import build_robots
from robosmc.sim.drive import run_loop
from robosmc.sim.kernel_io import (
    EMPTY_DIST_TABLE,
    EMPTY_REF_TABLE,
    Actuation,
    Grid,
    Plant,
    RunInputs,
    Sensing,
    Signals,
)
from robosmc.sim.loop import R_Q


class ForcedOscillator:
    """ddq = -ω² q + tau, a plant with a known solution, as a duck-typed robot."""

    def __init__(self, omega: float):
        self.omega = omega

    def forward_dynamics_into(self, q, dq, tau, out):
        out[0] = -(self.omega**2) * q[0] + tau[0]

    def inverse_dynamics_into(self, q, dq, ddq, out):
        out[0] = 0.0  # the "controller" applies no torque


def _oscillator_run(dt: float, t_final: float = 2.0):
    """Forced oscillator with tau_ext = A sin(Ω t), started at rest at q0."""
    omega, amp, big_omega, q0 = 2.0, 3.0, 5.0, 0.7
    inp = RunInputs(
        law=0,
        P=np.zeros((1, 2)),
        plant=Plant(
            robot_true=ForcedOscillator(omega),
            robot_nom=ForcedOscillator(omega),
            q0=np.array([q0]),
            dq0=np.zeros(1),
            bound=1e6,
        ),
        signals=Signals(
            ref_kind=0,
            ref_offset=np.zeros(1),
            ref_terms=np.zeros((1, 0, 3)),
            dist_terms=np.array([[[amp, big_omega, 0.0]]]),
            ref_tab=EMPTY_REF_TABLE,
            dist_tab=EMPTY_DIST_TABLE,
        ),
        grid=Grid(dt=dt, n_steps=round(t_final / dt), control_every=1, first_scored=0),
        sensing=Sensing(noise_std=np.zeros(2)),
        actuation=Actuation(tau_max=np.full(1, np.inf), filter_alpha=0.0),
        seed=0,
    )
    out = run_loop(inp, backend="python")
    t = t_final
    c = amp / (omega**2 - big_omega**2)
    exact = q0 * math.cos(omega * t) + c * (
        math.sin(big_omega * t) - big_omega / omega * math.sin(omega * t)
    )
    return out.rec[-1, R_Q, 0], exact


def test_rk4_empirical_order_is_four():
    """The loop's RK4, with tau_ext at the stage times, converges at order 4."""
    dts = [0.04, 0.02, 0.01, 0.005]
    errors = [abs(np.subtract(*_oscillator_run(dt))) for dt in dts]
    order = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 3.8 < order < 4.2, (errors, order)


def short(controller: str, t_final: float = 0.05, **overrides) -> robosmc.Scenario:
    return robosmc.paper_scenario(controller).replace(**{"sim.t_final": t_final, **overrides})


def test_time_grid_and_first_control_at_zero():
    sc = short("ctc", 0.01)
    res = robosmc.simulate(sc)
    n = round(0.01 / 1e-4)
    assert res.t.shape == (n + 1,) and res.q.shape == (n + 1, 2)
    np.testing.assert_array_equal(res.t, np.arange(n + 1) * 1e-4)
    # The torque at t = 0 is the CTC law at the initial state.
    q_ref, dq_ref, ddq_ref = robosmc.references.paper_reference()(0.0)
    q0 = np.array(sc.initial.q0)
    gains = sc.controller.gains
    w = -np.asarray(gains.kp) * (q0 - q_ref) - np.asarray(gains.kv) * (0.0 - dq_ref)
    _, nominal = build_robots(sc.robot)
    np.testing.assert_allclose(res.tau[0], nominal.inverse_dynamics(q0, np.zeros(2), ddq_ref + w))
    np.testing.assert_array_equal(res.q[0], q0)


def test_torque_held_over_the_control_period():
    res = robosmc.simulate(short("smc", 0.02, **{"sim.control_every": 5}))
    tau = res.tau
    for k0 in range(0, tau.shape[0] - 5, 5):
        block = tau[k0 : k0 + 5]
        np.testing.assert_array_equal(block, np.broadcast_to(block[0], block.shape))
    assert not np.array_equal(tau[0], tau[5])


def test_torque_limit_and_filter():
    res = robosmc.simulate(short("stismc", 0.05, **{"sim.tau_max": [20.0, 10.0]}))
    assert np.all(np.abs(res.tau) <= [20.0, 10.0])
    assert np.max(np.abs(res.tau[:, 0])) == 20.0
    free = robosmc.simulate(short("ctc", 0.05))
    filt = robosmc.simulate(short("ctc", 0.05, **{"sim.tau_filter_tc": 0.01}))
    alpha = math.exp(-filt.dt / 0.01)  # the exact discretisation of a first-order lag
    np.testing.assert_allclose(filt.tau[0], (1 - alpha) * free.tau[0], rtol=1e-12)
    assert np.max(np.abs(filt.tau)) < np.max(np.abs(free.tau))


def sampled_pd_loop(kp: float, kv: float, h: float) -> np.ndarray:
    """The error dynamics ë = w, w = -kp e - kv ė held over h (zero-order hold): the map of
    [e, ė] from one sample to the next (docs/model.md §3-4)."""
    plant = np.array([[1.0, h], [0.0, 1.0]])
    hold = np.array([[h * h / 2.0], [h]])
    return plant - hold @ np.array([[kp, kv]])


def test_divergence_names_controller_time_and_state():
    """CTC with kv = 0 and kp h² = 16: the sampled loop has spectral radius 3, and still
    over 2 with the nominal model's masses 20 % low (an effective gain 0.8 kp), so the state
    passes its bound within a few dozen samples."""
    h, kp = 1e-3, 16.0 / 1e-3**2
    sc = short("ctc", 0.5, **{"controller.kp": kp, "controller.kv": 0.0, "sim.dt": h})
    growth = min(
        max(abs(np.linalg.eigvals(sampled_pd_loop(gain * kp, 0.0, h)))) for gain in (0.8, 1.0)
    )
    assert growth > 2.0
    e0 = np.max(np.abs(np.array(sc.initial.q0) - robosmc.references.paper_reference()(0.0)[0]))
    samples = math.ceil(math.log(sc.sim.state_bound / e0) / math.log(growth))
    res = robosmc.simulate(sc)
    assert res.diverged and 0.0 < res.t_stop <= 2 * samples * h
    assert np.all(np.isnan(res.loop_metrics["rms"]))
    with pytest.raises(SimulationDiverged) as info:
        robosmc.simulate(sc, on_divergence="raise")
    msg = str(info.value)
    assert msg.startswith("ctc: simulation diverged at t = ")
    assert "q = [" in msg and "dq = [" in msg
    assert info.value.t == res.t_stop and str(res.divergence) == msg
    with pytest.raises(SimulationDiverged, match=r"^ctc: simulation diverged"):
        res.raise_if_diverged()


def test_result_is_immutable():
    res = robosmc.simulate(short("ctc", 0.01))
    with pytest.raises(ValueError):
        res.q[0, 0] = 1.0

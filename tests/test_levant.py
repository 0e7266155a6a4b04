"""Levant's differentiator (docs/model.md §7): its gains are Levant's, and it is exact.

The stage (:func:`robosmc.sim.stages.measure`) is driven directly, in plain Python, by the
signal that is the differentiator's worst case: a third derivative of ±L, switching.
"""

from __future__ import annotations

import math

import numpy as np

import robosmc
from robosmc.sim.kernel_io import pack
from robosmc.sim.stages import LEVANT_LAMBDA, SENSOR_ROWS, levant_gains, measure


def test_the_gains_make_levants_recursive_differentiator():
    """The loop runs the non-recursive form with the gains of :func:`levant_gains`; written
    with Levant's recursive form and his (lambda_0, lambda_1, lambda_2) = (1.1, 1.5, 2), the
    right-hand side is the same, at any state (Levant 2003)."""
    lipschitz = 37.0
    k0, k1, k2 = levant_gains(lipschitz)
    l0, l1, l2 = LEVANT_LAMBDA
    rng = np.random.default_rng(5)
    for sigma, z1, z2 in rng.normal(scale=[1e-3, 1.0, 10.0], size=(200, 3)):
        # recursive
        v0 = -l2 * lipschitz ** (1 / 3) * abs(sigma) ** (2 / 3) * np.sign(sigma) + z1
        v1 = -l1 * lipschitz ** (1 / 2) * abs(z1 - v0) ** (1 / 2) * np.sign(z1 - v0) + z2
        dz2 = -l0 * lipschitz * np.sign(z2 - v1)
        # non-recursive
        root = abs(sigma) ** (1 / 3)
        assert math.isclose(-k0 * root**2 * np.sign(sigma) + z1, v0, rel_tol=1e-12)
        assert math.isclose(-k1 * root * np.sign(sigma) + z2, v1, rel_tol=1e-12)
        assert -k2 * np.sign(sigma) == dz2
    assert k1 == 1.5 * math.sqrt(2.0) * lipschitz ** (2 / 3)


def _worst_case(sensing, t_control, lipschitz, w, n):
    """Drive :func:`measure` by a jerk of ±L switching with sin(w t), from q = 0, q' = 3,
    q'' = -L / w (so that q'' stays within ±L / w), integrated exactly between the samples
    (the jerk is constant over each). The estimate's error (n, 2) and max |q''| (2,)."""
    q, dq, ddq = np.zeros(2), np.full(2, 3.0), -lipschitz / w
    sens, rng = np.zeros((SENSOR_ROWS, 2)), np.zeros(6, dtype=np.int64)
    qm, dqm = np.zeros(2), np.zeros(2)
    err, ddq_max, h = np.empty((n, 2)), np.zeros(2), t_control
    for c in range(n):
        measure(sensing, c == 0, t_control, q, dq, rng, sens, qm, dqm)
        err[c] = dqm - dq
        jerk = lipschitz * np.where(np.sin(w * c * h) >= 0.0, 1.0, -1.0)
        q = q + h * dq + h**2 / 2 * ddq + h**3 / 6 * jerk
        dq = dq + h * ddq + h**2 / 2 * jerk
        ddq = ddq + h * jerk
        ddq_max = np.maximum(ddq_max, np.abs(ddq))
    return err, ddq_max


def test_levant_is_exact_on_its_worst_case_signal():
    """Driven by q''' = ±L (L = 1 rad/s³, switching with sin(w t), w = 1 and 2 rad/s on
    the two joints; q'(0) = 3 rad/s, which z1 starts 3 below), sampled at T_c = 1 ms, the
    estimate z1 converges in finite time and then stays within the discretisation's bound:
    forward Euler's T_c max|q''| / 2 (the Taylor term that z0's Euler step leaves out, which
    the error nearly reaches) plus Levant's sampling error, of order L T_c^2 (taken as
    20 L T_c^2). With Levant's recursive gains put straight into the non-recursive form,
    (2, 1.5, 1.1), it does not converge: the error stays of order 1 rad/s."""
    lipschitz, w, n = 1.0, np.array([1.0, 2.0]), 20000  # 20 s
    inp = pack(
        robosmc.paper_scenario().replace(
            **{
                "sim.control_every": 10,
                "sensing.dq_estimator": "levant",
                "sensing.levant_lipschitz": lipschitz,
            }
        )
    )
    sensing, t_control = inp.sensing, inp.grid.dt * inp.grid.control_every
    assert t_control == 1e-3
    err, ddq_max = _worst_case(sensing, t_control, lipschitz, w, n)
    np.testing.assert_array_equal(err[0], -3.0)
    euler = t_control * ddq_max / 2
    late = np.abs(err[15 * n // 20 :]).max(axis=0)  # after 15 s
    assert np.all(late <= euler + 20 * lipschitz * t_control**2), (late, euler)
    assert np.all(late > 0.5 * euler)
    recursive = np.array([2.0, 1.5, 1.1]) * lipschitz ** (np.arange(1, 4) / 3)
    err, _ = _worst_case(sensing._replace(levant=recursive), t_control, lipschitz, w, n)
    assert np.all(np.abs(err[15 * n // 20 :]).max(axis=0) > 0.1)


def test_the_proposed_law_tracks_with_levants_dq_at_500_hz():
    """In the loop: the proposed law at 500 Hz with Levant's estimate (the default L), from
    Table 2's start, keeps tracking past the 1.4 s where the loop with the former gains
    (2, 1.5, 1.1) diverged, to some 1e-4 rad (the reference spans radians)."""
    base = robosmc.paper_scenario("stismc").replace(
        **{"sim.t_final": 3.0, "initial.q0": [0.2, 2.0], "sim.control_every": 20}
    )
    levant = robosmc.simulate(base.replace(**{"sensing.dq_estimator": "levant"}))
    assert not levant.diverged
    assert np.all(levant.loop_metrics["rms"] < 1e-3), levant.loop_metrics["rms"]

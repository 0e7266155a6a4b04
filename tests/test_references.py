"""Reference trajectories and disturbances (SPEC §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robosmc.disturbances import external_torque, paper_disturbance_terms
from robosmc.references import Reference, paper_reference


def test_paper_reference_values():
    q, dq, _ = paper_reference()(0.0)
    np.testing.assert_allclose(q, [0.2, 2.0], atol=1e-15)
    np.testing.assert_allclose(dq, [0.0, 0.0], atol=1e-15)
    q_inf, _, _ = paper_reference()(60.0)
    np.testing.assert_allclose(q_inf, [1.25, 1.25], atol=1e-12)
    t = 0.7
    q, _, _ = paper_reference()(t)
    expected = [
        1.25 - 7 / 5 * math.exp(-t) + 7 / 20 * math.exp(-4 * t),
        1.25 + math.exp(-t) - 1 / 4 * math.exp(-4 * t),
    ]
    np.testing.assert_allclose(q, expected, rtol=1e-15)


SINUSOID = Reference(
    "sinusoid",
    np.array([0.1, -0.3]),
    np.array([[[0.5, 1.3, 0.2], [0.1, 4.0, 0.0]], [[0.2, 0.7, 1.0], [0.0, 1.0, 0.0]]]),
)


@pytest.mark.parametrize("ref", [paper_reference(), SINUSOID], ids=["exponential", "sinusoid"])
@pytest.mark.parametrize("t", [0.0, 0.37, 2.5])
def test_derivatives_match_finite_differences(ref, t):
    h = 1e-5
    q_p, dq_p, _ = ref(t + h)
    q_m, dq_m, _ = ref(t - h)
    _, dq, ddq = ref(t)
    np.testing.assert_allclose((q_p - q_m) / (2 * h), dq, atol=1e-8)
    np.testing.assert_allclose((dq_p - dq_m) / (2 * h), ddq, atol=1e-7)


def test_paper_disturbance():
    terms = paper_disturbance_terms()
    for t in (0.0, 0.0123, 1.7, 19.99):
        expected = [
            2 * math.sin(t) + 0.5 * math.sin(200 * math.pi * t),
            math.cos(2 * t) + 0.5 * math.sin(200 * math.pi * t),
        ]
        np.testing.assert_allclose(external_torque(terms, t), expected, atol=1e-14)


def test_noise_generator_seeded_reproducible_and_normal():
    from robosmc.rng import gauss_pair, rng_state, uniform_next

    def draws(seed, n=20_000):
        st = rng_state(seed)
        return np.array([gauss_pair(st) for _ in range(n)]).ravel()

    a, b, c = draws(7), draws(7), draws(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert abs(a.mean()) < 0.02 and abs(a.std() - 1.0) < 0.02
    st = rng_state(1)
    u = np.array([uniform_next(st) for _ in range(10_000)])
    assert 0.0 < u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.01


def test_noise_enters_the_measurement_reproducibly():
    import robosmc

    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.05})
    noisy = base.replace(**{"noise.q_std": 1e-3, "noise.seed": 4})
    r0, r1, r2 = (robosmc.simulate(s) for s in (base, noisy, noisy))
    np.testing.assert_array_equal(r1.tau, r2.tau)
    assert np.max(np.abs(r1.tau - r0.tau)) > 1e-3
    other = robosmc.simulate(noisy.replace(**{"noise.seed": 5}))
    assert not np.array_equal(other.tau, r1.tau)

"""Reference trajectories and disturbances (docs/model.md §2)."""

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


def mrg32k3a_textbook(seed: tuple[int, ...], n: int) -> list[float]:
    """L'Ecuyer (1999), MRG32k3a, in plain Python integers: two order-3 recurrences
    x_k = (1403580 x_{k-2} - 810728 x_{k-3}) mod 4294967087,
    y_k = (527612 y_{k-1} - 1370589 y_{k-3}) mod 4294944443,
    u_k = z_k · norm with z_k = (x_k - y_k) mod m1 (m1 for z_k = 0) and the paper's
    norm = 2.328306549295727688e-10 ≈ 1 / (m1 + 1)."""
    m1, m2 = 4294967087, 4294944443
    x, y = list(seed[:3]), list(seed[3:])  # oldest first: x_{-3}, x_{-2}, x_{-1}
    out = []
    for _ in range(n):
        x.append((1403580 * x[-2] - 810728 * x[-3]) % m1)
        y.append((527612 * y[-1] - 1370589 * y[-3]) % m2)
        z = (x[-1] - y[-1]) % m1
        out.append((z if z > 0 else m1) * 2.328306549295727688e-10)
    return out


@pytest.mark.parametrize("seed", [(12345,) * 6, (1, 2, 3, 4294967086, 5, 4294944442)])
def test_uniforms_are_mrg32k3a(seed):
    """The generator's stream is MRG32k3a's, bit for bit, from Python and compiled."""
    import numba

    from robosmc.rng import uniform_next

    n = 2000
    expected = mrg32k3a_textbook(seed, n)
    state = np.array(seed, dtype=np.int64)
    got = [uniform_next(state) for _ in range(n)]
    assert got == expected

    @numba.njit
    def compiled(state, n):
        out = np.empty(n)
        for i in range(n):
            out[i] = uniform_next(state)
        return out

    np.testing.assert_array_equal(compiled(np.array(seed, dtype=np.int64), n), expected)


def test_mrg32k3a_reference_outputs():
    """L'Ecuyer's reference generator from the seed 12345 x 6 starts with the integers
    z = 545508589, 1368065410, 1327943761, i.e. u = 0.12701112204657714, …"""
    from robosmc.rng import uniform_next

    z = [545508589, 1368065410, 1327943761]
    state = np.full(6, 12345, dtype=np.int64)
    got = [uniform_next(state) for _ in z]
    assert got == mrg32k3a_textbook((12345,) * 6, 3)
    np.testing.assert_allclose(got, np.array(z) / 4294967088, rtol=1e-15)
    assert got[0] == pytest.approx(0.12701112204657714, rel=1e-15)


def test_gaussian_pairs_are_box_muller_of_the_uniforms():
    from robosmc._vmath import log, sin_cos
    from robosmc.rng import gauss_pair, rng_state, uniform_next

    a, b = rng_state(11), rng_state(11)
    for _ in range(500):
        u1, u2 = uniform_next(a), uniform_next(a)
        # Exactly the project's branch-free log and sine (the lanes vectorize them) ...
        r = math.sqrt(-2.0 * log(u1))
        sin, cos = sin_cos(2 * math.pi * u2)
        pair = gauss_pair(b)
        assert pair == (r * cos, r * sin)
        # ... and within a few ulp of Box–Muller on libm's.
        r_libm = math.sqrt(-2.0 * math.log(u1))
        libm = (r_libm * math.cos(2 * math.pi * u2), r_libm * math.sin(2 * math.pi * u2))
        np.testing.assert_allclose(pair, libm, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(a, b)


def test_seeded_states_are_valid_mrg32k3a_seeds():
    """Each component lies in [1, m) (L'Ecuyer's seed conditions), for many seeds."""
    from robosmc.rng import rng_state

    states = np.array([rng_state(seed) for seed in range(200)])
    assert np.all(states[:, :3] >= 1) and np.all(states[:, :3] < 4294967087)
    assert np.all(states[:, 3:] >= 1) and np.all(states[:, 3:] < 4294944443)
    assert len({tuple(s) for s in states}) == 200


def test_noise_enters_the_measurement_reproducibly():
    import robosmc

    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.05})
    noisy = base.replace(**{"noise.q_std": 1e-3, "noise.seed": 4})
    r0, r1, r2 = (robosmc.simulate(s) for s in (base, noisy, noisy))
    np.testing.assert_array_equal(r1.tau, r2.tau)
    assert np.max(np.abs(r1.tau - r0.tau)) > 1e-3
    other = robosmc.simulate(noisy.replace(**{"noise.seed": 5}))
    assert not np.array_equal(other.tau, r1.tau)

"""sin_cos, exp and log against the platform's libm, the cube roots against the exact value;
the same numbers compiled, vectorized or not."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from _cpu import SIMD_ASM
from robosmc._vmath import (
    cbrt,
    count_mod,
    exp,
    exp_pade,
    exp_pade_in_range,
    exponent_of_bits,
    inv_cbrt,
    log,
    log_normal,
    max_num,
    pow2,
    select,
    sin_cos,
)


def _close(got: float, want: float, x: float) -> bool:
    """Within 2 ulp of libm, or 1e-30 |x| in absolute terms (near the zeros of a large x,
    where the three-part reduction modulo pi/4 leaves its own absolute error)."""
    return abs(got - want) <= 2.0 * math.ulp(abs(want)) + 1e-30 * abs(x)


@settings(max_examples=3000, deadline=None)
@given(st.floats(min_value=-(2.0**30), max_value=2.0**30, allow_nan=False))
def test_within_two_ulp_of_libm(x):
    s, c = sin_cos(x)
    assert _close(s, math.sin(x), x)
    assert _close(c, math.cos(x), x)


def test_near_the_zeros_and_at_the_octant_edges():
    k = np.arange(-200_000, 200_001)
    x = np.concatenate([k * (math.pi / 2), k * (math.pi / 4), np.nextafter(k * math.pi / 4, 9e9)])
    for v in x[::7]:
        s, c = sin_cos(v)
        assert _close(s, math.sin(v), v) and _close(c, math.cos(v), v), v


def test_exact_values_and_symmetry():
    assert sin_cos(0.0) == (0.0, 1.0)
    for x in (0.1, 1.0, 2.5, 4.0, 100.0, 12345.678):
        s, c = sin_cos(x)
        ms, mc = sin_cos(-x)
        assert ms == -s and mc == c
        assert abs(s * s + c * c - 1.0) <= 4e-16
    with np.errstate(invalid="ignore"):  # inf - inf in the Python path, as intended
        for x in (math.nan, math.inf, -math.inf):
            assert all(math.isnan(v) for v in sin_cos(x))


def _loop(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = sin_cos(x[i])


def test_compiled_and_vectorized_loops_give_the_same_bits():
    """The batched engine runs sin_cos in SIMD lanes: each lane must equal the scalar value."""
    x = np.random.default_rng(3).uniform(-50.0, 50.0, 1003)
    s_py, c_py = np.empty_like(x), np.empty_like(x)
    _loop(x, s_py, c_py)
    s_jit, c_jit = np.empty_like(x), np.empty_like(x)
    compiled = njit(_loop)
    compiled(x, s_jit, c_jit)
    np.testing.assert_array_equal(s_jit, s_py)
    np.testing.assert_array_equal(c_jit, c_py)
    if SIMD_ASM:  # packed (SIMD) multiplies: vectorized
        assert "mulpd" in compiled.inspect_asm(compiled.signatures[0])


# --------------------------------------------------------------------------- exp


@settings(max_examples=3000, deadline=None)
@given(st.floats(min_value=-708.0, max_value=709.0, allow_nan=False))
def test_exp_within_two_ulp_of_libm(x):
    got, want = exp(x), math.exp(x)
    assert abs(got - want) <= 2.0 * math.ulp(want)


def test_exp_exact_values_and_range_ends():
    assert exp(0.0) == 1.0 and exp(-0.0) == 1.0
    assert exp(-1000.0) == 0.0 and exp(-math.inf) == 0.0
    assert exp(1000.0) == math.inf and exp(math.inf) == math.inf
    assert math.isnan(exp(math.nan))
    # The power of two built from its bits: the whole range of exponents, each within 2 ulp.
    for n in range(-1020, 1020, 7):
        x = n * math.log(2.0)
        if -708.0 <= x <= 709.0:
            assert abs(exp(x) - math.exp(x)) <= 2.0 * math.ulp(math.exp(x)), n


def _exp_loop(x, out):
    for i in range(x.shape[0]):
        out[i] = exp(x[i])


def test_exp_compiled_and_vectorized_give_the_same_bits():
    """The tables of references fill in SIMD loops: each lane must equal the Python value."""
    x = np.concatenate(
        [np.random.default_rng(4).uniform(-750.0, 750.0, 1003), [math.nan, math.inf, -math.inf]]
    )
    want = np.empty_like(x)
    _exp_loop(x, want)
    got = np.empty_like(x)
    compiled = njit(error_model="numpy")(_exp_loop)  # as robosmc._jit.compile_kernel does
    compiled(x, got)
    np.testing.assert_array_equal(got, want)
    if SIMD_ASM:  # packed (SIMD) divides: vectorized
        asm = compiled.inspect_asm(compiled.signatures[0])
        assert "divpd" in asm and ("ymm" in asm or "zmm" in asm)


def _pade_loop(x, out):
    for i in range(x.shape[0]):
        p, q, n = exp_pade(x[i])
        p_in, q_in, n_in = exp_pade_in_range(x[i])
        out[0, i] = p - p_in
        out[1, i] = q - q_in
        out[2, i] = n - n_in


def test_exp_pade_in_range_is_exp_pade_where_no_clamp_acts():
    """Friction's exponentials skip the clamp (their arguments lie in [-600, 40])."""
    x = np.concatenate(
        [np.random.default_rng(6).uniform(-708.0, 709.0, 2001), [-708.0, 709.0, 0.0, -0.0]]
    )
    for loop in (_pade_loop, njit(error_model="numpy")(_pade_loop)):
        out = np.ones((3, x.shape[0]))
        loop(x, out)
        np.testing.assert_array_equal(out, 0.0)


# --------------------------------------------------------------------------- log


@settings(max_examples=1000, deadline=None)
@given(st.floats(min_value=0.0, max_value=math.inf, exclude_min=True, exclude_max=True))
def test_log_within_two_ulp_of_libm(x):
    """Every positive finite double, subnormals included."""
    got, want = log(x), math.log(x)
    assert abs(got - want) <= 2.0 * math.ulp(want)


@settings(max_examples=500, deadline=None)
@given(st.floats(min_value=0.0, max_value=1.0, exclude_min=True))
def test_log_within_two_ulp_on_the_unit_interval(x):
    """Where the Box-Muller transform takes it (robosmc.rng.gauss_pair)."""
    assert abs(log(x) - math.log(x)) <= 2.0 * math.ulp(math.log(x))


def test_log_exact_values_and_specials():
    assert log(1.0) == 0.0
    for k in range(-1074, 1024, 13):  # powers of two: k ln 2, down to the subnormals
        x = math.ldexp(1.0, k)
        assert abs(log(x) - math.log(x)) <= 2.0 * math.ulp(math.log(x)), k
    # Either side of the mantissa's split at sqrt(1/2) and of 1.
    for x in (math.sqrt(0.5), math.sqrt(2.0), 1.0, 2.0, 0.5):
        for v in (np.nextafter(x, 0.0), x, np.nextafter(x, 9.0)):
            assert abs(log(v) - math.log(v)) <= 2.0 * math.ulp(math.log(v)), v
    assert log(0.0) == -math.inf and log(-0.0) == -math.inf and log(math.inf) == math.inf
    for x in (-1.0, -math.inf, math.nan, -5e-324):
        assert math.isnan(log(x))


def _log_loop(x, out):
    for i in range(x.shape[0]):
        out[i] = log(x[i])


def _log_normal_loop(x, out):
    for i in range(x.shape[0]):
        out[i] = log_normal(x[i])


def test_log_normal_is_log_on_the_normal_numbers():
    """The noise generator's log skips the special cases: its uniforms are >= 2^-32."""
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [
            rng.uniform(0.0, 1.0, 1001),
            np.exp(rng.uniform(-708.0, 709.0, 1001)),
            [2.2250738585072014e-308, 1.0, np.nextafter(1.0, 0.0), 2.0**-32, 1.7e308],
        ]
    )
    want = np.array([log(v) for v in x])
    for loop in (_log_normal_loop, njit(error_model="numpy")(_log_normal_loop)):
        got = np.empty_like(x)
        loop(x, got)
        np.testing.assert_array_equal(got, want)


def test_log_compiled_and_vectorized_give_the_same_bits():
    """Noise is drawn in SIMD lanes: each lane must equal the Python value."""
    rng = np.random.default_rng(5)
    x = np.concatenate(
        [
            rng.uniform(0.0, 1.0, 1003),
            np.exp(rng.uniform(-740.0, 709.0, 501)),
            [0.0, -1.0, math.nan, math.inf, 5e-324, 1.0],
        ]
    )
    want = np.empty_like(x)
    _log_loop(x, want)
    got = np.empty_like(x)
    compiled = njit(error_model="numpy")(_log_loop)
    compiled(x, got)
    np.testing.assert_array_equal(got, want)
    if SIMD_ASM:  # packed (SIMD) divides: vectorized
        asm = compiled.inspect_asm(compiled.signatures[0])
        assert "divpd" in asm and ("ymm" in asm or "zmm" in asm)


def _ulp_from_exact(got, exact):
    """|got - exact| in units of the last place of ``exact`` (a long double)."""
    ulp = np.spacing(exact.astype(np.float64)).astype(np.longdouble)
    return np.abs(got.astype(np.longdouble) - exact) / ulp


def _cube_root_args():
    rng = np.random.default_rng(11)
    return np.concatenate(
        [np.logspace(-323, 307, 6001), rng.uniform(0.5, 10.0, 2000), [1.0, 8.0, 0.125, 27.0]]
    )


def _cube_root_loop(x, root, inv):
    for i in range(x.shape[0]):
        root[i] = cbrt(x[i])
        inv[i] = inv_cbrt(x[i])


def test_cube_roots_within_an_ulp_and_a_bit_of_the_exact_value():
    """Against x^(1/3) in long double (64-bit significand): cbrt within 1 ulp, inv_cbrt
    within 1.2 (subnormal x included); exact on exact cubes; cbrt(0) = 0, cbrt(inf) = inf."""
    if np.finfo(np.longdouble).nmant < 60:  # pragma: no cover - no extended precision here
        pytest.skip("needs an extended-precision long double for the exact value")
    x = _cube_root_args()
    root, inv = np.empty_like(x), np.empty_like(x)
    _cube_root_loop(x, root, inv)
    exact = np.cbrt(x.astype(np.longdouble))
    assert _ulp_from_exact(root, exact).max() <= 1.0
    assert _ulp_from_exact(inv, 1 / exact).max() <= 1.2
    assert [cbrt(v) for v in (1.0, 8.0, 27.0, 0.0, math.inf)] == [1.0, 2.0, 3.0, 0.0, math.inf]
    assert [inv_cbrt(v) for v in (1.0, 8.0, 0.125)] == [1.0, 0.5, 2.0]


def test_cube_roots_compiled_and_vectorized_give_the_same_bits():
    """Levant's differentiator and the proposed law take them in the SIMD lanes."""
    x = _cube_root_args()
    want_root, want_inv = np.empty_like(x), np.empty_like(x)
    _cube_root_loop(x, want_root, want_inv)
    root, inv = np.empty_like(x), np.empty_like(x)
    compiled = njit(error_model="numpy")(_cube_root_loop)
    compiled(x, root, inv)
    np.testing.assert_array_equal(root, want_root)
    np.testing.assert_array_equal(inv, want_inv)
    if SIMD_ASM:
        asm = compiled.inspect_asm(compiled.signatures[0])
        assert "mulpd" in asm and ("ymm" in asm or "zmm" in asm)


def _helpers_loop(c, a, b, k, m, out, counts):
    for i in range(a.shape[0]):
        out[i, 0] = select(c[i], a[i], b[i])
        out[i, 1] = max_num(a[i], b[i])
        counts[i, 0] = select(c[i], k[i], m[i])
        counts[i, 1] = count_mod(k[i], m[i])


def test_select_max_num_and_count_mod_are_what_they_say_compiled_or_not():
    """The branch-free helpers of the lanes' loop: ``select`` is ``a if c else b`` (floats,
    integers), ``max_num`` IEEE maxNum (a NaN loses to a number), ``count_mod`` Python's
    ``%`` for counts; the same bits compiled as in Python."""
    rng = np.random.default_rng(3)
    a = np.concatenate([rng.normal(size=200), [math.nan, 1.0, math.inf, -math.inf, math.nan]])
    b = np.concatenate([rng.normal(size=200), [2.0, math.nan, 1.0, 0.0, math.nan]])
    c = rng.random(a.shape[0]) < 0.5
    k = rng.integers(0, 10**12, a.shape[0])
    m = rng.integers(1, 10**4, a.shape[0])
    want = np.stack([np.where(c, a, b), np.fmax(a, b)], axis=1)
    want_counts = np.stack([np.where(c, k, m), k % m], axis=1)
    for loop in (_helpers_loop, njit(error_model="numpy")(_helpers_loop)):
        out = np.empty((a.shape[0], 2))
        counts = np.empty((a.shape[0], 2), dtype=np.int64)
        loop(c, a, b, k, m, out, counts)
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(counts, want_counts)


def _conversions_loop(n, b, powers, exponents):
    for i in range(n.shape[0]):
        powers[i] = pow2(n[i])
    for i in range(b.shape[0]):
        exponents[i] = exponent_of_bits(b[i])


def test_pow2_and_exponent_of_bits_are_exact_and_convert_in_simd():
    """``pow2`` is ``2 ** n`` for every integer n in [-1022, 1023], ``exponent_of_bits`` the
    exponent of every non-negative float (-1023 for 0 and the subnormals, 1024 for inf);
    compiled, the same bits, with no conversion between an integer and a float made one
    lane at a time (AVX2 has none in SIMD: ``vcvttsd2si``, ``vcvtsi2sd``)."""
    n = np.arange(-1022.0, 1024.0)
    rng = np.random.default_rng(13)
    x = np.concatenate(
        [np.ldexp(1.0, np.arange(-1074, 1024)), rng.uniform(0.0, 10.0, 200), [0.0, math.inf]]
    )
    b = x.view(np.int64)
    want_powers = np.array([math.ldexp(1.0, int(v)) for v in n])
    normal = (x >= 2.2250738585072014e-308) & (x < math.inf)
    want_exponents = np.where(x == math.inf, 1024.0, -1023.0)
    want_exponents[normal] = [math.frexp(v)[1] - 1.0 for v in x[normal]]
    compiled = njit(error_model="numpy")(_conversions_loop)
    for loop in (_conversions_loop, compiled):
        powers, exponents = np.empty(n.shape[0]), np.empty(x.shape[0])
        loop(n, b, powers, exponents)
        np.testing.assert_array_equal(powers, want_powers)
        np.testing.assert_array_equal(exponents, want_exponents)
    if SIMD_ASM:
        asm = compiled.inspect_asm(compiled.signatures[0])
        assert "vcvttsd2si" not in asm and "vcvtsi2sd" not in asm
        assert "ymm" in asm or "zmm" in asm

"""Sine, cosine and exp in straight-line arithmetic, so that loops over SIMD lanes vectorize.

LLVM vectorizes a loop that calls ``math.sin`` only by calling the scalar libm routine once
per lane (numba's SVML path needs an llvmlite built with SVML, which the PyPI wheels of
llvmlite 0.50 are not: ``llvmlite.binding.has_svml`` is False). The two-link model takes
a sine and a cosine of both joint angles per evaluation, five evaluations per sample: with
libm they took about 40 % of the time of a scalar compiled loop (measured by replacing
them). :func:`sin_cos` is plain arithmetic, one range reduction
for both functions and two short polynomials, with no branch and no call, so the batched
engine's lane loop (:mod:`robosmc.sim.lanes`) computes it several lanes per instruction;
single runs call the same function, so every path gives the same numbers.

The reduction constants and the polynomials are those of the Cephes library
(S. L. Moshier, ``sin.c``): the argument is reduced modulo pi/2, with pi/2 split in three
parts (Cody–Waite), then sin and cos of the reduced argument are degree-13 and degree-14
minimax polynomials, evaluated by Estrin's scheme: one call in scalar code takes about as
long as libm's ``sincos`` (17–18 ns in a dependent chain on this project's 2-core test
machine). ``tests/test_vmath.py`` checks the result against the platform's libm for
|x| <= 2^30: within 2 units in the last place, except near the zeros of a large argument,
where the error is absolute, at most 1e-30 |x| (1e-26 at |x| = 1e4). Beyond 2^30 the
reduction loses accuracy (about 1e-6 at |x| = 1e10): far beyond any joint angle, and runs
stop at ``sim.state_bound``, 1e4 by default.

:func:`exp` does the same for the exponential (Cephes ``exp.c``: reduction by ln 2 in two
parts, a Padé form on [-ln2/2, ln2/2], and the power of two built from its bits), within
2 ulp of libm on its normal range. The references and the external torque use these
functions, so that the tables they fill for a block of samples vectorize too.

:func:`log` is the natural logarithm of fdlibm (``e_log.c``) without its branches: the
exponent and the mantissa in [sqrt(1/2), sqrt(2)) taken from the bits, ``s = f / (2 + f)``
with ``f`` the mantissa less one, a degree-14 polynomial in ``s``, and ``k ln 2`` in two
parts; within 2 ulp of libm. The noise generator's Box–Muller transform
(:func:`robosmc.rng.gauss_pair`) uses it (as :func:`log_normal`, without the special cases
its uniforms never reach) and :func:`sin_cos`, so that noise vectorizes in the batched
engine's lanes.
"""

from __future__ import annotations

import math

import llvmlite.ir as llvmir
import numpy as np
from numba import types
from numba.extending import intrinsic, overload

from robosmc._jit import jitable

# pi/2 = HALF_PI_1 + HALF_PI_2 + HALF_PI_3 (Cephes' split of pi/4, doubled): the first two
# have 24 significant bits, so m * HALF_PI_1 and m * HALF_PI_2 are exact for integers
# m < 2^29.
_HALF_PI_1 = 2.0 * 7.85398125648498535156e-1
_HALF_PI_2 = 2.0 * 3.77489470793079817668e-8
_HALF_PI_3 = 2.0 * 2.69515142907905952645e-15
_TWO_OVER_PI = 0.63661977236758134308
_ROUNDER = 6755399441055744.0  # 1.5 * 2^52: (u + R) - R rounds u to an integer
# sin z = z + z^3 S(z^2) and cos z = 1 - z^2 / 2 + z^4 C(z^2) on |z| <= pi/4 (Cephes sin.c).
_S0 = 1.58962301576546568060e-10
_S1 = -2.50507477628578072866e-8
_S2 = 2.75573136213857245213e-6
_S3 = -1.98412698295895385996e-4
_S4 = 8.33333333332211858878e-3
_S5 = -1.66666666666666307295e-1
_C0 = -1.13585365213876817300e-11
_C1 = 2.08757008419747316778e-9
_C2 = -2.75573141792967388112e-7
_C3 = 2.48015872888517045348e-5
_C4 = -1.38888888888730564116e-3
_C5 = 4.16666666666665929218e-2


@jitable
def sin_cos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` with one range reduction, in branch-free arithmetic.

    Parameters
    ----------
    x : float
        The angle [rad]. Accurate to 2 ulp, or 1e-30 |x| absolute, for |x| <= 2^30; NaN
        and ±inf give NaN.

    Returns
    -------
    tuple of float
        ``(sin x, cos x)``.

    Examples
    --------
    >>> s, c = sin_cos(0.5)
    >>> abs(s - 0.479425538604203) < 1e-15 and abs(c - 0.8775825618903728) < 1e-15
    True
    """
    # m = round(x / (pi/2)) by the add-and-subtract of 1.5 * 2^52 (exact below 2^51), then
    # z = x - m pi/2 in three parts: z in [-pi/4, pi/4]. Both are odd in x (rounding to
    # nearest is symmetric), so sin_cos(-x) = (-s, c) exactly.
    m = (x * _TWO_OVER_PI + _ROUNDER) - _ROUNDER
    z = ((x - m * _HALF_PI_1) - m * _HALF_PI_2) - m * _HALF_PI_3
    zz = z * z
    z4 = zz * zz
    z8 = z4 * z4
    # The polynomials by Estrin's scheme: a short chain of dependent operations.
    ps = ((_S5 + _S4 * zz) + z4 * (_S3 + _S2 * zz)) + z8 * (_S1 + _S0 * zz)
    pc = ((_C5 + _C4 * zz) + z4 * (_C3 + _C2 * zz)) + z8 * (_C1 + _C0 * zz)
    sin_z = z + (z * zz) * ps
    cos_z = (1.0 - 0.5 * zz) + z4 * pc
    # x = z + m pi/2: each quarter turn swaps sin and cos and flips a sign.
    quarter = m - 4.0 * np.floor(0.25 * m)  # m mod 4, in 0 ... 3 for negative m too
    swap = (quarter == 1.0) | (quarter == 3.0)
    s = cos_z if swap else sin_z
    c = sin_z if swap else cos_z
    s = -s if quarter >= 2.0 else s
    c = -c if (quarter == 1.0) | (quarter == 2.0) else c
    return s, c


# exp x = 2^n exp r, x = n ln2 + r, ln 2 = _LN2_1 + _LN2_2 (the first part exact times n).
_LOG2E = 1.4426950408889634073599
_LN2_1 = 6.93145751953125e-1
_LN2_2 = 1.42860682030941723212e-6
# exp r = 1 + 2 r P(r^2) / (Q(r^2) - r P(r^2)) on |r| <= ln2 / 2 (Cephes exp.c).
_P0 = 1.26177193074810590878e-4
_P1 = 3.02994407707441961300e-2
_P2 = 9.99999999999999999910e-1
_Q0 = 3.00198505138664455042e-6
_Q1 = 2.52448340349684104244e-3
_Q2 = 2.27265548208155028766e-1
_Q3 = 2.00000000000000000009e0
_EXP_HIGH = 709.0  # beyond: inf (exp 709.78 overflows)
_EXP_LOW = -708.0  # below: 0 (where libm gives a subnormal or 0)


def pow2(n: float) -> float:
    """``2 ** n`` for an integer-valued float ``n`` in [-1022, 1023], exactly.

    Called from Python it is ``math.ldexp``; compiled, it builds the float from its bits
    (no call, so that loops over it vectorize), and finds the biased exponent ``n + 1023``
    in the low bits of ``n + 2^52 + 1023`` (:data:`_TWO_52_PLUS_BIAS`) rather than by a
    conversion to an integer, which AVX2 has no SIMD instruction for (LLVM makes it one
    lane at a time).
    """
    return math.ldexp(1.0, int(n)) if n == n else n


# 2^52 + 1023: for an integer 0 <= m < 2^52, the float 2^52 + m has the bits of 2^52 plus m,
# so integers and floats convert by an addition or a subtraction and a bitcast (exactly).
_TWO_52_PLUS_BIAS = 4503599627371519.0
_TWO_52_BITS = 0x4330000000000000  # the bits of 2^52


def exponent_of_bits(b: int) -> float:
    """``(b >> 52) - 1023`` as a float, for the bits ``b >= 0`` of a non-negative float: its
    exponent.

    Compiled, ``(b >> 52) | bits(2^52)`` are the bits of the float ``2^52 + (b >> 52)``,
    from which ``2^52 + 1023`` is subtracted exactly: no conversion of an integer to a
    float, which AVX2 has no SIMD instruction for.
    """
    return float((b >> 52) - 1023)


@intrinsic
def _double_from_bits(typingctx, bits):
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvmir.DoubleType())

    return types.float64(bits), codegen


def float_bits(x: float) -> int:
    """The bits of the float ``x`` as a signed 64-bit integer (a bitcast when compiled)."""
    return int(np.float64(x).view(np.int64))


def float_from_bits(b: int) -> float:
    """The float whose bits are the signed 64-bit integer ``b`` (a bitcast when compiled)."""
    return float(np.int64(b).view(np.float64))


@intrinsic
def _bits_from_double(typingctx, x):
    if not isinstance(x, types.Float):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvmir.IntType(64))

    return types.int64(x), codegen


@overload(float_bits, jit_options={"forceinline": True})
def _float_bits_jit(x):
    def impl(x):
        return _bits_from_double(np.float64(x))

    return impl


@overload(float_from_bits, jit_options={"forceinline": True})
def _float_from_bits_jit(b):
    def impl(b):
        return _double_from_bits(np.int64(b))

    return impl


@overload(pow2, jit_options={"forceinline": True})
def _pow2_jit(n):
    def impl(n):
        # n + 1023 in the low bits of the float's bits; the shift drops those of 2^52.
        return _double_from_bits(_bits_from_double(np.float64(n) + _TWO_52_PLUS_BIAS) << 52)

    return impl


@overload(exponent_of_bits, jit_options={"forceinline": True})
def _exponent_of_bits_jit(b):
    def impl(b):
        field = (np.int64(b) >> 52) | _TWO_52_BITS
        return _double_from_bits(field) - _TWO_52_PLUS_BIAS

    return impl


def sqrt(x: float) -> float:
    """The square root of ``x`` (NaN for x < 0), as IEEE 754 rounds it: exactly ``math.sqrt``.

    numba compiles ``math.sqrt`` and ``np.sqrt`` into a call of libm's ``sqrt``, which LLVM
    replaces by the processor's instruction only where it can prove the argument is not
    negative (libm may set ``errno``); a loop over SIMD lanes that keeps the call does not
    vectorize. Compiled, this is LLVM's ``llvm.sqrt`` intrinsic: the same correctly rounded
    result, one instruction, no call.
    """
    return math.sqrt(x) if x >= 0.0 else math.nan


@intrinsic
def _llvm_sqrt(typingctx, x):
    if not isinstance(x, types.Float):
        return None

    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.sqrt", [llvmir.DoubleType()])
        return builder.call(fn, [args[0]])

    return types.float64(types.float64), codegen


@overload(sqrt, jit_options={"forceinline": True})
def _sqrt_jit(x):
    def impl(x):
        return _llvm_sqrt(np.float64(x))

    return impl


def count_mod(a: int, b: int) -> int:
    """``a % b`` for a count ``a >= 0`` and ``b >= 1``; compiled, one unsigned remainder
    and nothing else.

    numba compiles ``%`` with a branch around the division (for a zero divisor) and a
    fix-up for negative operands (Python rounds toward minus infinity). In the SIMD lanes'
    loop, a division under a branch is made one lane at a time, and what follows from its
    result, though the same in every lane, is then taken for a per-lane value (selects on
    it became stores under masks). Counts need neither the branch nor the fix-up.
    """
    return a % b


@intrinsic
def _urem_count(typingctx, a, b):
    if not (isinstance(a, types.Integer) and isinstance(b, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        return builder.urem(args[0], args[1])

    return types.int64(types.int64, types.int64), codegen


@overload(count_mod, jit_options={"forceinline": True})
def _count_mod_jit(a, b):
    def impl(a, b):
        return _urem_count(np.int64(a), np.int64(b))

    return impl


def select(c: bool, a: float, b: float) -> float:
    """``a if c else b`` for two floats or two integers; compiled, one LLVM ``select``
    instruction.

    numba compiles a conditional expression into two branches that join, which LLVM
    usually folds into a select, but not always: in a long loop body it may thread jumps
    through the branches instead and duplicate the stores that follow along both paths,
    which the SIMD lanes' vectorizer then makes masked stores (some ten times slower
    than plain ones). Where a value is stored, the stages and the metrics choose it by this.
    Both values are computed, compiled or not: neither may divide by zero where it is not
    chosen (:func:`robosmc.sim.stages.measure`'s encoder).
    """
    return a if c else b


@intrinsic
def _llvm_select(typingctx, c, a, b):
    if not (isinstance(c, types.Boolean) and a == b and a in (types.float64, types.int64)):
        return None

    def codegen(context, builder, signature, args):
        return builder.select(args[0], args[1], args[2])

    return a(c, a, b), codegen


@overload(select, jit_options={"forceinline": True})
def _select_jit(c, a, b):
    if isinstance(a, types.Integer) and isinstance(b, types.Integer):

        def impl_int(c, a, b):
            return _llvm_select(c, np.int64(a), np.int64(b))

        return impl_int

    def impl(c, a, b):
        return _llvm_select(c, np.float64(a), np.float64(b))

    return impl


def max_num(a: float, b: float) -> float:
    """The larger of ``a`` and ``b``, and of a NaN and a number the number (IEEE 754
    maxNum); compiled, LLVM's ``llvm.maxnum``. Of -0 and +0 either may come (the running
    peak of the metrics takes it of values >= +0 only).

    A running maximum written ``m = x if x > m else m`` is a store of a select between a
    new value and the stored one, which LLVM makes a masked store in the SIMD lanes' loop
    (some ten times slower than a plain one); a maximum is stored plainly.
    """
    if a != a:
        return b
    if b != b:
        return a
    return a if a > b else b


@intrinsic
def _llvm_maxnum(typingctx, a, b):
    if not (a == b == types.float64):
        return None

    def codegen(context, builder, signature, args):
        f64 = llvmir.DoubleType()
        fnty = llvmir.FunctionType(f64, [f64, f64])
        fn = builder.module.declare_intrinsic("llvm.maxnum", [f64], fnty)
        return builder.call(fn, [args[0], args[1]])

    return types.float64(types.float64, types.float64), codegen


@overload(max_num, jit_options={"forceinline": True})
def _max_num_jit(a, b):
    def impl(a, b):
        return _llvm_maxnum(np.float64(a), np.float64(b))

    return impl


@jitable
def exp_pade(x: float) -> tuple[float, float, float]:
    """The parts ``(p, q, n)`` of :func:`exp`: ``exp x = 2^n (q + p) / (q - p)``.

    ``x``, first clamped to [-708, 709] (NaN stays NaN), is ``n ln2 + r`` with ``|r| <=
    ln2 / 2``; ``p = r P(r^2)`` and ``q = Q(r^2)`` are Cephes' Padé form of ``exp r``. A
    caller that divides by a function of exp x anyway folds the Padé division into its own
    (:func:`robosmc.sim.stages.friction_torque`, through :func:`exp_pade_in_range`: one
    division for two exponentials).
    """
    return exp_pade_in_range(min(max(x, _EXP_LOW), _EXP_HIGH))


@jitable
def exp_pade_in_range(x: float) -> tuple[float, float, float]:
    """:func:`exp_pade` for an ``x`` the caller keeps in [-708, 709]: the same parts, without
    the clamp (four operations fewer, for a caller that bounds its argument anyway)."""
    n = np.floor(_LOG2E * x + 0.5)
    r = (x - n * _LN2_1) - n * _LN2_2
    rr = r * r
    p = r * ((_P0 * rr + _P1) * rr + _P2)
    q = ((_Q0 * rr + _Q1) * rr + _Q2) * rr + _Q3
    return p, q, n


@jitable
def exp(x: float) -> float:
    """``exp x`` in branch-free arithmetic (within 2 ulp of libm for -708 <= x <= 709).

    Below -708 it returns 0 (libm: a subnormal, at most 3.3e-308), above 709 inf; NaN gives
    NaN.

    Examples
    --------
    >>> round(float(exp(1.0)), 12)
    2.718281828459
    """
    p, q, n = exp_pade(x)
    y = (1.0 + 2.0 * (p / (q - p))) * pow2(n)
    y = 0.0 if x < _EXP_LOW else y
    y = np.inf if x > _EXP_HIGH else y
    return x if x != x else y


# log x = k ln2 + log(1 + f), 1 + f in [sqrt(1/2), sqrt(2)); ln 2 = _LN2_HI + _LN2_LO, the
# first part with 32 trailing zero bits (exact times k); log(1 + f) = f - hfsq + s (hfsq + R)
# with s = f / (2 + f), hfsq = f² / 2 and R(s²) a minimax polynomial (fdlibm e_log.c).
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # the bits of sqrt(1/2), rounded down
_MANTISSA_MASK = (1 << 52) - 1
_TWO_54 = 18014398509481984.0  # 2^54: scales a subnormal x into the normal range
_SMALLEST_NORMAL = 2.2250738585072014e-308


@jitable
def log(x: float) -> float:
    """``log x`` (natural) in branch-free arithmetic, within 2 ulp of libm for x > 0.

    Subnormal x are scaled by 2^54 first; ``log 0 = -inf``, ``log inf = inf``, x < 0 and
    NaN give NaN.

    Examples
    --------
    >>> bool(abs(log(2.0) - 0.6931471805599453) <= 1e-16)
    True
    """
    tiny = x < _SMALLEST_NORMAL
    y = _log_normal(x * _TWO_54 if tiny else x, 54.0 if tiny else 0.0)
    y = -np.inf if x == 0.0 else y
    y = np.inf if x == np.inf else y
    y = np.nan if x < 0.0 else y
    return x if x != x else y


@jitable
def log_normal(x: float) -> float:
    """:func:`log` of a positive, finite and normal ``x`` (2.2e-308 <= x < inf): the same
    value, without the special cases (the noise generator's uniform variates are such)."""
    return _log_normal(x, 0.0)


@jitable
def _log_normal(x, shift):
    """``log(x) - shift ln 2`` for a positive, finite, normal ``x`` (fdlibm ``e_log.c``)."""
    # Shift the bits so that mantissas from sqrt(1/2) up carry into the exponent: the
    # exponent field is then k + 1023 with x = 2^k (1 + f), 1 + f in [sqrt(1/2), sqrt(2)).
    ix = float_bits(x) + ((1023 << 52) - _SQRT_HALF_BITS)
    k = exponent_of_bits(ix) - shift
    f = float_from_bits((ix & _MANTISSA_MASK) + _SQRT_HALF_BITS) - 1.0
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    return k * _LN2_HI - ((hfsq - (s * (hfsq + r) + k * _LN2_LO)) - f)


# Cube roots: x = m 2^(3 q), m in [1, 8); x^(-1/3) = m^(-1/3) 2^(-q).
_ONE_BITS = 1023 << 52


@jitable
def _inv_cbrt_parts(x):
    """``(m, y, q)`` with ``x = m 2^(3 q)``, m in [1, 8), and ``y = m^(-1/3)`` (1 ulp) for a
    positive, finite ``x``.

    ``x = f 2^e`` with f in [1, 2) is split by its bits into ``(f 2^r) 2^(3 q)``, r in
    {0, 1, 2}; ``m^(-1/3)`` starts from a quadratic fit in f (within 0.4 %) times
    ``2^(-r/3)`` and takes three Newton steps ``y <- y (4 - m y^3) / 3`` (quadratic
    convergence, products only). A subnormal x is split as ``x 2^54 = m 2^(3 (q + 18))``.
    """
    tiny = x < _SMALLEST_NORMAL
    b = float_bits(x * _TWO_54 if tiny else x)
    e = exponent_of_bits(b) - (54.0 if tiny else 0.0)
    f = float_from_bits((b & _MANTISSA_MASK) | _ONE_BITS)
    q = np.floor((e + 0.5) * (1.0 / 3.0))  # e // 3, by a product (a division is slow)
    r = e - 3.0 * q
    m = f * (1.0 + r + 0.5 * r * (r - 1.0))  # f 2^r for r in {0, 1, 2}, without a branch
    # Written out, with no loop left for the lanes' vectorizer.
    c = 1.0 if r == 0.0 else (0.7937005259840998 if r == 1.0 else 0.6299605249474366)
    y = (1.37912303 + f * (-0.47289623 + f * 0.09056579)) * c
    m3 = m * (1.0 / 3.0)
    y = y * (4.0 / 3.0 - m3 * (y * y * y))
    y = y * (4.0 / 3.0 - m3 * (y * y * y))
    y = y * (4.0 / 3.0 - m3 * (y * y * y))
    return m, y, q


@jitable
def cbrt(x: float) -> float:
    """The real cube root of ``x >= 0`` in branch-free arithmetic, without a division
    (within 1 ulp of the exact cube root; libm's ``cbrt`` is within 3).

    From :func:`_inv_cbrt_parts`: ``x^(1/3) = m y^2 2^q``, corrected by one Newton step.
    0 gives 0, inf inf; subnormal x too.

    Examples
    --------
    >>> float(cbrt(27.0))
    3.0
    """
    m, y, q = _inv_cbrt_parts(x)
    yy = y * y
    x3 = m * yy
    y = x3 - (x3 * x3 * x3 - m) * (yy * (1.0 / 3.0))
    y = y * pow2(q)
    y = 0.0 if x == 0.0 else y
    return x if x > 1.7976931348623157e308 else y


@jitable
def inv_cbrt(x: float) -> float:
    """``x^(-1/3)`` for a positive, finite ``x``, in branch-free arithmetic and without a
    division: ``m^(-1/3) 2^(-q)`` of :func:`_inv_cbrt_parts` after a last Newton step in
    the form of a residual, subnormal x too. Within 1.2 ulp of the exact value
    (``1 / np.cbrt(x)`` is within 5).

    The proposed law's ``e / |e|^(2/3)`` (docs/model.md §3) takes it, once per control
    sample: libm's ``cbrt`` is a call, which the batched engine's lanes make one lane at a
    time.

    Examples
    --------
    >>> float(inv_cbrt(0.125))
    2.0
    """
    m, y, q = _inv_cbrt_parts(x)
    y = y + y * ((1.0 - m * (y * y * y)) * (1.0 / 3.0))  # a last Newton step, by its residual
    return y * pow2(-q)

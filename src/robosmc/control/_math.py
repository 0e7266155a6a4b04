"""Elementwise helpers shared by the laws (docs/model.md §3 conventions).

``sig(x)^a = |x|^a sign(x)``; ``sat(y) = clip(y, -1, 1)``; ``x / ‖x‖^p`` is 0 at x = 0.
"""

from __future__ import annotations

from robosmc._jit import jitable
from robosmc._vmath import inv_cbrt, sqrt


@jitable
def abs_pow(x, a):
    """``x^a`` for x >= 0, with exact fast paths for the exponents the laws use."""
    if a == 0.5:
        return sqrt(x)
    if a == 1.5:
        return x * sqrt(x)
    if a == 1.0:
        return x
    return x**a


@jitable
def sig_pow(x, a):
    """``|x|^a sign(x)`` for a scalar x (0 at x = 0 for every a > 0)."""
    if x > 0.0:
        return abs_pow(x, a)
    if x < 0.0:
        return -abs_pow(-x, a)
    return 0.0


@jitable
def sat(y):
    """``clip(y, -1, 1)`` for a scalar y."""
    if y > 1.0:
        return 1.0
    if y < -1.0:
        return -1.0
    return y


@jitable
def norm2(x):
    """Euclidean norm of a vector."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * x[i]
    return sqrt(acc)


@jitable
def inv_norm_pow(x, p):
    """``1 / ‖x‖^p``, taken as 0 at x = 0 so that ``x / ‖x‖^p`` is 0 there.

    Computed from the squared norm, with exact fast paths for p = 1, 1/2 and 2/3 (the
    exponents of the proposed law): one square root or inverse cube root
    (:func:`robosmc._vmath.inv_cbrt`, without a library call) instead of a power.
    """
    sq = 0.0
    for i in range(x.shape[0]):
        sq += x[i] * x[i]
    if sq == 0.0:
        return 0.0
    if p == 1.0:
        return 1.0 / sqrt(sq)
    if p == 0.5:
        return 1.0 / sqrt(sqrt(sq))
    if p == 2.0 / 3.0:
        return inv_cbrt(sq)
    return sq ** (-0.5 * p)

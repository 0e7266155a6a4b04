"""A seeded Gaussian source that runs identically in Python and in compiled kernels.

Measurement noise must be reproducible per scenario, independent of batching and threads,
and must not need memory that grows with the horizon. robosmc therefore draws it inside the
loop from L'Ecuyer's combined multiple-recursive generator MRG32k3a (period ≈ 2^191; P.
L'Ecuyer, "Good parameters and implementations for combined multiple recursive random number
generators", Operations Research 47(1), 1999), whose state fits in six integers below 2^32.
Its step is computed in floating point, as in L'Ecuyer's own implementation: every product
and difference is an integer below 2^53, so the arithmetic is exact and the stream is that
of the integer recursion, bit for bit, on every path. The reduction modulo m uses a
division, a floor and a select, with no branch and no integer division, so that a loop over
the batched engine's lanes computes it several lanes per instruction.

Normal variates come from the Box–Muller transform, with the branch-free ``log`` and
``sin_cos`` of :mod:`robosmc._vmath` (within 2 ulp of libm) instead of libm's, which a
vectorized loop would call once per lane. A scenario's seed is expanded into the generator
state with ``numpy.random.SeedSequence`` (:func:`rng_state`).
"""

from __future__ import annotations

import math

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import log_normal, sin_cos, sqrt

M1 = 4294967087
M2 = 4294944443
A12 = 1403580
A13N = 810728
A21 = 527612
A23N = 1370589
NORM = 1.0 / (M1 + 1)
RNG_STATE_SIZE = 6
TWO_PI = 2.0 * math.pi


def rng_state(seed: int) -> np.ndarray:
    """A fresh generator state for ``seed``: int64 array of size :data:`RNG_STATE_SIZE`.

    Words 0-2 are in [1, M1), words 3-5 in [1, M2), so neither component is all zero.
    """
    words = np.random.SeedSequence(int(seed)).generate_state(6, dtype=np.uint32).astype(np.int64)
    state = np.zeros(RNG_STATE_SIZE, dtype=np.int64)
    state[0:3] = words[0:3] % (M1 - 1) + 1
    state[3:6] = words[3:6] % (M2 - 1) + 1
    return state


@jitable
def mod_exact(p: float, m: float) -> float:
    """``p mod m`` in [0, m) for integer-valued floats with ``|p| < 2^53``, exactly.

    ``p (1 / m)`` is within 2^-31 of the true quotient ``p / m`` (``|p / m| < 2^21``, two
    roundings), so its floor is the true quotient's or one off either way, and
    ``p - floor(p (1 / m)) m`` lies in [-m, 2m): two selects bring it into [0, m). Every
    product is exact below 2^53; with ``m`` a constant, ``1 / m`` is one too, and the step
    has no division (the slowest arithmetic of a SIMD lane).
    """
    r = p - np.floor(p * (1.0 / m)) * m
    r = r + m if r < 0.0 else r
    return r - m if r >= m else r


@jitable
def uniform_next(state):
    """The next uniform variate in (0, 1), advancing ``state`` in place.

    L'Ecuyer's MRG32k3a step: ``p1 = (a12 s1 - a13n s0) mod m1``,
    ``p2 = (a21 s5 - a23n s3) mod m2``, the output ``(p1 - p2) mod m1`` (m1 for 0) over
    ``m1 + 1``. Branch-free, exact in float arithmetic (:func:`mod_exact`): the state may
    be int64 or float64, holding the same integers.
    """
    s0 = np.float64(state[0])
    s1 = np.float64(state[1])
    s3 = np.float64(state[3])
    s5 = np.float64(state[5])
    p1 = mod_exact(A12 * s1 - A13N * s0, M1)
    p2 = mod_exact(A21 * s5 - A23N * s3, M2)
    state[0] = state[1]
    state[1] = state[2]
    state[2] = p1
    state[3] = state[4]
    state[4] = state[5]
    state[5] = p2
    diff = p1 - p2
    diff = diff + M1 if diff <= 0.0 else diff
    return diff * NORM


@jitable
def gauss_pair(state):
    """Two independent standard normal variates (Box–Muller), advancing ``state``.

    ``r = sqrt(-2 log u1)``, ``phi = 2 pi u2``; returns ``(r cos phi, r sin phi)``.
    """
    u1 = uniform_next(state)
    u2 = uniform_next(state)
    r = sqrt(-2.0 * log_normal(u1))  # u1 >= 1 / (m1 + 1): positive and normal
    s, c = sin_cos(TWO_PI * u2)
    return r * c, r * s

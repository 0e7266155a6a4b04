"""A seeded Gaussian source that runs identically in Python and in compiled kernels.

Measurement noise must be reproducible per scenario, independent of batching and threads,
and must not need memory that grows with the horizon. robosmc therefore draws it inside the
loop from L'Ecuyer's combined multiple-recursive generator MRG32k3a (period ≈ 2^191; P.
L'Ecuyer, "Good parameters and implementations for combined multiple recursive random number
generators", Operations Research 47(1), 1999), whose state fits in six integers below 2^32
and whose arithmetic is exact in 64-bit integers — so the plain-Python and the numba paths
give bit-identical streams. Normal variates come from the Box–Muller transform.

A scenario's seed is expanded into the generator state with ``numpy.random.SeedSequence``
(:func:`rng_state`).
"""

from __future__ import annotations

import math

import numpy as np

from robosmc._jit import jitable

M1 = 4294967087
M2 = 4294944443
A12 = 1403580
A13N = 810728
A21 = 527612
A23N = 1370589
NORM = 1.0 / (M1 + 1)
RNG_STATE_SIZE = 6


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
def uniform_next(state):
    """The next uniform variate in (0, 1), advancing ``state`` in place."""
    p1 = (A12 * state[1] - A13N * state[0]) % M1
    state[0] = state[1]
    state[1] = state[2]
    state[2] = p1
    p2 = (A21 * state[5] - A23N * state[3]) % M2
    state[3] = state[4]
    state[4] = state[5]
    state[5] = p2
    diff = p1 - p2
    if diff <= 0:
        diff += M1
    return diff * NORM


@jitable
def gauss_pair(state):
    """Two independent standard normal variates (Box–Muller), advancing ``state``."""
    u1 = uniform_next(state)
    u2 = uniform_next(state)
    r = math.sqrt(-2.0 * math.log(u1))
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi)

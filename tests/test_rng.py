"""The noise generator (robosmc.rng): the MRG32k3a stream of its integer recursion, the same
bits on every path, and a Box–Muller draw that vectorizes."""

from __future__ import annotations

import math
import re

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from _cpu import SIMD_ASM
from robosmc._jit import copy2, copy3, kernel_codegen, stack_array
from robosmc.rng import (
    A12,
    A13N,
    A21,
    A23N,
    M1,
    M2,
    NORM,
    RNG_STATE_SIZE,
    gauss_pair,
    mod_exact,
    rng_state,
    uniform_next,
)


def _uniform_integers(state: list[int]) -> float:
    """MRG32k3a in Python's exact integers (L'Ecuyer 1999): the reference recursion."""
    p1 = (A12 * state[1] - A13N * state[0]) % M1
    p2 = (A21 * state[5] - A23N * state[3]) % M2
    state[:] = [state[1], state[2], p1, state[4], state[5], p2]
    return ((p1 - p2) if p1 > p2 else p1 - p2 + M1) * NORM


def test_the_stream_is_the_integer_recursion_bit_for_bit():
    for seed in (0, 1, 12345):
        ref = [int(v) for v in rng_state(seed)]
        state = rng_state(seed)
        for _ in range(20_000):
            assert uniform_next(state) == _uniform_integers(ref)
        assert state.tolist() == ref


@settings(max_examples=400, deadline=None)
@given(
    st.integers(min_value=1, max_value=M1 - 1),
    st.integers(min_value=1, max_value=M1 - 1),
    st.sampled_from([M1, M2]),
)
def test_mod_exact_is_the_integer_remainder(s0, s1, m):
    """Over the whole range of the recursion's products (below 2^53)."""
    p = A12 * s1 - A13N * s0
    assert mod_exact(float(p), float(m)) == float(p % m)


def test_mod_exact_at_multiples_of_m():
    for m in (M1, M2):
        for j in (-810728, -3, -1, 0, 1, 2, 1403580):
            for d in (-1, 0, 1):
                p = j * m + d
                assert mod_exact(float(p), float(m)) == float(p % m), (j, d)


def _draw(state, n, out):
    for i in range(n):
        out[i, 0], out[i, 1] = gauss_pair(state)


def test_python_compiled_and_float_state_give_the_same_bits():
    n = 4000
    want = np.empty((n, 2))
    _draw(rng_state(3), n, want)
    compiled = njit(error_model="numpy")(_draw)
    for state in (rng_state(3), rng_state(3).astype(np.float64)):
        got = np.empty((n, 2))
        compiled(state, n, got)
        np.testing.assert_array_equal(got, want)
    # A standard normal pair: the sample's moments within 5 standard errors.
    assert np.all(np.abs(want.mean(axis=0)) < 5.0 / math.sqrt(n))
    assert np.all(np.abs(want.var(axis=0) - 1.0) < 5.0 * math.sqrt(2.0 / n))
    assert abs(np.mean(want[:, 0] * want[:, 1])) < 5.0 / math.sqrt(n)


LANES = 8
N_LANE_DRAWS = 64


def _draw_lanes(states, out):
    """As the batched engine draws: state and draws on the stack, lane last, a runtime lane
    count (robosmc.sim.lanes)."""
    s = stack_array(states, (RNG_STATE_SIZE, LANES))
    o = stack_array(out, (N_LANE_DRAWS, 2, LANES))
    copy2(s, states, s)
    n_lanes = min(LANES, states.shape[1])
    for i in range(N_LANE_DRAWS):
        for lane in range(n_lanes):
            o[i, 0, lane], o[i, 1, lane] = gauss_pair(s[:, lane])
    copy3(out, o, o)
    copy2(states, s, s)


def test_lanes_draw_each_stream_and_vectorize():
    n = N_LANE_DRAWS
    states = np.ascontiguousarray(np.stack([rng_state(s) for s in range(LANES)], axis=1))
    out = np.empty((n, 2, LANES))
    compiled = njit(error_model="numpy")(_draw_lanes)
    with kernel_codegen():
        compiled(states, out)
    for lane in range(LANES):
        want = np.empty((n, 2))
        _draw(rng_state(lane), n, want)
        np.testing.assert_array_equal(out[:, :, lane], want)
    if SIMD_ASM:  # packed square roots and divides
        asm = compiled.inspect_asm(compiled.signatures[0])
        assert re.search(r"\bv(?:sqrt|div)pd\s+%[yz]mm", asm)

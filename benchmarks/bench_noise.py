"""What measurement noise costs the batched engine's lanes, in one run.

Two figures, each beside its baseline:

* the engine: scenario-steps per second of B paper runs of the proposed law (true masses
  ±20 %) without noise and with noise on q and dq, in SIMD lanes;
* the draw itself: normal pairs per second of :func:`robosmc.rng.gauss_pair` in a loop over
  8 lanes, beside the same loop over the libm form of the Box–Muller transform
  (``math.log``, ``math.cos``, ``math.sin`` and the integer MRG32k3a step), which numba
  calls once per lane.

Run: ``python benchmarks/bench_noise.py [--batch 256] [--t-final 2] [--threads 2]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from robosmc._jit import copy1, copy2, kernel_codegen, stack_array
from robosmc.bench import _mc_scenarios
from robosmc.rng import A12, A13N, A21, A23N, M1, M2, NORM, RNG_STATE_SIZE, gauss_pair, rng_state
from robosmc.sim.simulate import simulate_batch

LANES = 8


@numba.njit(inline="always")
def _uniform_libm(state):  # the integer MRG32k3a step: Python's % and a branch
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


@numba.njit(inline="always")
def _gauss_pair_libm(state):
    u1 = _uniform_libm(state)
    u2 = _uniform_libm(state)
    r = math.sqrt(-2.0 * math.log(u1))
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi)


# The lanes' layout of the engine (robosmc.sim.lanes): state on the stack, lane last.
@numba.njit(error_model="numpy")
def _draw_lanes(states, n_pairs, out):
    s = stack_array(states, (RNG_STATE_SIZE, LANES))
    acc = stack_array(out, (LANES,))
    copy2(s, states, s)
    n_lanes = min(LANES, states.shape[1])  # a runtime count, as in the engine: vectorized
    for _ in range(n_pairs):
        for lane in range(n_lanes):
            a, b = gauss_pair(s[:, lane])
            acc[lane] += a + b
    copy1(out, acc, acc)
    copy2(states, s, s)


@numba.njit(error_model="numpy")
def _draw_lanes_libm(states, n_pairs, out):
    s = stack_array(states, (RNG_STATE_SIZE, LANES))
    acc = stack_array(out, (LANES,))
    copy2(s, states, s)
    n_lanes = min(LANES, states.shape[1])  # a runtime count, as in the engine: vectorized
    for _ in range(n_pairs):
        for lane in range(n_lanes):
            a, b = _gauss_pair_libm(s[:, lane])
            acc[lane] += a + b
    copy1(out, acc, acc)
    copy2(states, s, s)


def _pairs_per_s(kernel, n_pairs: int, dtype) -> float:
    states = np.ascontiguousarray(
        np.stack([rng_state(s) for s in range(LANES)], axis=1).astype(dtype)
    )
    out = np.zeros(LANES)
    with kernel_codegen():
        kernel(states.copy(), 10, out)  # compile
    best = math.inf
    for _ in range(3):
        s = states.copy()
        t0 = time.perf_counter()
        kernel(s, n_pairs, out)
        best = min(best, time.perf_counter() - t0)
    return LANES * n_pairs / best


def _engine_rate(scenarios, threads: int | None) -> float:
    simulate_batch(scenarios[: 2 * LANES], threads=threads)  # compile or load the cache
    t0 = time.perf_counter()
    simulate_batch(scenarios, threads=threads)
    return len(scenarios) * scenarios[0].sim.n_steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--t-final", type=float, default=2.0)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--pairs", type=int, default=2_000_000, help="pairs per lane drawn")
    args = p.parse_args()
    ideal = _mc_scenarios(args.batch, args.t_final)
    noisy = [s.replace(**{"noise.q_std": 1e-4, "noise.dq_std": 1e-3}) for s in ideal]
    r_ideal = _engine_rate(ideal, args.threads)
    r_noisy = _engine_rate(noisy, args.threads)
    print(f"engine, {args.batch} runs of {args.t_final:g} s in lanes:")
    print(f"  ideal        {r_ideal:10.3e} scenario-steps/s")
    print(f"  with noise   {r_noisy:10.3e} scenario-steps/s   ({r_noisy / r_ideal:.2f}x ideal)")
    state_dtype = rng_state(0).dtype
    new = _pairs_per_s(_draw_lanes, args.pairs, state_dtype)
    old = _pairs_per_s(_draw_lanes_libm, args.pairs, np.int64)
    print(f"normal pairs in a loop over {LANES} lanes (one thread):")
    print(f"  robosmc.rng.gauss_pair    {new:10.3e} pairs/s   ({new / old:.2f}x libm)")
    print(f"  libm Box-Muller, int MRG  {old:10.3e} pairs/s")
    assert RNG_STATE_SIZE == 6


if __name__ == "__main__":
    main()

"""The batched engine's SIMD lanes are vectorized by LLVM (robosmc.sim.lanes).

Its own file, so that the test runner can run these compilations beside the rest of the
batched engine's tests.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import llvmlite.binding as llvm
import pytest

VECTORIZED_PROBE = """
import re, sys, numpy as np, robosmc
from robosmc.bench import HARDWARE
from robosmc.sim import batch
fields = HARDWARE if sys.argv[1] == "hardware" else {}
base = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.01, **fields})
robosmc.simulate_batch(base, {"robot.m2": np.full(9, 1.5)}, lanes=True)
asm = "".join(batch._batch_lanes_jit.inspect_asm(s) for s in batch._batch_lanes_jit.signatures)
print(len(re.findall(r"\\bv(?:mul|add|sub|div)pd\\s+%[yz]mm", asm)))
"""


@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64")
    or not llvm.get_host_cpu_features().flatten().count("+avx2"),
    reason="the count of AVX packed instructions is an x86 check",
)
@pytest.mark.parametrize("plant", ["ideal", "hardware"])
def test_the_lane_loop_is_vectorized(tmp_path, plant):
    """The lanes are worth having only if LLVM vectorizes their loop: a change to a kernel
    that leaves an inner loop, a call or a division in it silently falls back to scalar
    code (same numbers, 2-3x slower). For the ideal plant and for every hardware stage and
    the noise on at once (:data:`robosmc.bench.HARDWARE`), compiled afresh (an empty numba
    cache) to read its assembly."""
    proc = subprocess.run(
        [sys.executable, "-c", VECTORIZED_PROBE, plant],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
    )
    packed = int(proc.stdout.strip().splitlines()[-1])
    assert packed > 500, packed

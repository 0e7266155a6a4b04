"""Which CPU the tests run on, for the few asserts that read a small kernel's assembly.

The asserts that a small loop compiles to packed (SIMD) instructions hold on x86-64 with
AVX2 or AVX-512, where robosmc's lanes are meant to run; elsewhere (another CPU, an x86-64
without AVX2) the numbers are still checked, and the assembly is not read. The lanes'
kernels themselves are probed by the diagnostic ``benchmarks/lanes_probe.py``.
"""

from __future__ import annotations

import platform

import llvmlite.binding as llvm

SIMD_ASM: bool = platform.machine() in ("x86_64", "AMD64") and bool(
    llvm.get_host_cpu_features().flatten().count("+avx2")
)

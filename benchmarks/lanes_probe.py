"""Diagnostic: the batched engine's SIMD lanes are vectorized, and nothing in them is masked.

Run: ``python benchmarks/lanes_probe.py`` (x86-64 with AVX2 or AVX-512; about a minute a
kernel: each is compiled afresh, in a subprocess with an empty numba cache, to read its
assembly).

The lanes are worth having only if LLVM vectorizes their loop: a change to a kernel that
leaves an inner loop, a call or a division in it silently falls back to scalar code (the
same numbers, 2-3x slower). For four kernels of :func:`robosmc.sim.batch._batch_lanes_jit`
— the ideal plant, every hardware stage and the noise on at once
(:data:`robosmc.bench.HARDWARE`), both under the proposed law, the paper's SMC written
as a plugin law (``tests/_plugin_smc.py``, docs/laws.md) and the paper's CTC written as a
torque-level plugin law (``tests/_plugin_torque.py``) — this prints the packed
arithmetic instructions (``v{mul,add,sub,div}pd`` on ``%ymm``/``%zmm``: expected hundreds)
and the vector loads and stores under a mask (AVX2's ``vmaskmovpd``, AVX-512's moves to or
from memory under a ``{%k}`` mask, scatters: expected none). A store under a condition,
where the condition is the same in every lane (a control sample, the noise on) or rarely
true (a run that stops), costs some ten times a plain store at every sample
(:data:`robosmc.sim.loop.HINT_CONTROL`, :func:`robosmc._vmath.select`,
:func:`robosmc._vmath.max_num`). AVX-512's masked moves between registers are its selects
(AVX2's ``vblendvpd``) and do not count; a loop with a conditional store, compiled in the
same process for the same CPU, shows that the count sees that CPU's masked stores
(docs/conventions.md). The generated code depends on the CPU, so this is a diagnostic, not a
test: it exits 1 where a kernel is not vectorized or holds a masked access, 0 otherwise.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import re, sys, numba, numpy as np, robosmc
from robosmc._jit import kernel_codegen
from robosmc.bench import HARDWARE
from robosmc.config import with_controller
from robosmc.sim import batch
sys.path.insert(0, sys.argv[2])
import _plugin_smc, _plugin_torque
MASKED = re.compile(
    r"^\s*v(?:p?maskmov\w*\s.*%ymm|p?scatter\w*\s"
    r"|mov\w*\s.*(?:\(.*%[yz]mm\d+.*\{%k|%[yz]mm\d+, [^%].*\{%k))",
    re.MULTILINE,
)
def asm_of(dispatcher):
    return "".join(dispatcher.inspect_asm(s) for s in dispatcher.signatures)
@numba.njit
def conditional_store(a, b):  # the control: this CPU's masked store, as LLVM emits it
    for i in range(a.shape[0]):
        if b[i] > 0.0:
            a[i] = b[i]
x = np.zeros(64)
with kernel_codegen():
    conditional_store(x, x)
print(len(MASKED.findall(asm_of(conditional_store))))
kind = sys.argv[1]
fields = HARDWARE if kind == "hardware" else {}
law = {"plugin": "smc", "torque": "ctc"}.get(kind, "stismc")
base = robosmc.paper_scenario(law).replace(**{"sim.t_final": 0.01, **fields})
if kind == "plugin":
    base = with_controller(base, "smc_plugin", _plugin_smc.SMCPluginGains())
if kind == "torque":
    base = with_controller(base, "ctc_torque", _plugin_torque.CTCTorqueGains())
robosmc.simulate_batch(base, {"robot.m2": np.full(9, 1.5)}, lanes=True)
asm = asm_of(batch._batch_lanes_jit)
print(len(MASKED.findall(asm)))
print(len(re.findall(r"\bv(?:mul|add|sub|div)pd\s+%[yz]mm", asm)))
"""

KERNELS = ("ideal", "hardware", "plugin", "torque")
MIN_PACKED = 500  # packed arithmetic instructions of a vectorized lanes kernel


def probe(kind: str) -> tuple[int, int, int]:
    """(masked stores of the control loop, masked accesses, packed instructions) of one
    lanes kernel, compiled afresh in a subprocess."""
    with tempfile.TemporaryDirectory() as cache:
        proc = subprocess.run(
            [sys.executable, "-c", PROBE, kind, str(ROOT / "tests")],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "NUMBA_CACHE_DIR": cache},
        )
    control, masked, packed = (int(x) for x in proc.stdout.strip().splitlines()[-3:])
    return control, masked, packed


def main() -> int:
    import llvmlite.binding as llvm

    avx2 = llvm.get_host_cpu_features().flatten().count("+avx2")
    if platform.machine() not in ("x86_64", "AMD64") or not avx2:
        print("the count of AVX packed instructions is an x86-64 AVX2 check: nothing to probe")
        return 0
    ok = True
    for kind in KERNELS:
        control, masked, packed = probe(kind)
        good = control > 0 and masked == 0 and packed > MIN_PACKED
        ok &= good
        print(
            f"{kind:9s} packed {packed:5d}  masked {masked:3d}  "
            f"(control loop's masked stores: {control})  {'ok' if good else 'NOT OK'}"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

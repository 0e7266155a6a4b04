"""numba's on-disk cache of the kernels follows every edit of the package (robosmc._jit).

A copy of the package, in a folder of its own, runs a short compiled CTC run in a fresh
process; an edit to the law's module (not the module of the compiled loop) must reach the
compiled path, and a run without an edit must load the kernels from the cache.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc import _jit
from robosmc.control import ctc

_PROBE = """
import json
import numpy as np
import robosmc
from robosmc.sim import batch

scenario = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.05})
compiled = robosmc.simulate(scenario)
stats = batch._single_block_jit.stats  # the kernel of the analytic arm's single runs
out = {
    "package": robosmc.__file__,
    "tau": compiled.tau.tolist(),
    "hits": sum(stats.cache_hits.values()),
    "misses": sum(stats.cache_misses.values()),
}
if WITH_PYTHON:
    out["tau_python"] = robosmc.simulate(scenario, backend="python").tau.tolist()
print(json.dumps(out))
"""

# The CTC law's proportional term (control/ctc.py); the edit doubles its gain.
_TERM = "-P[i, CTC_KP] * e[i]"


def _run(root: Path, *, with_python: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(root)
    env["NUMBA_CACHE_DIR"] = str(root / "numba_cache")
    code = f"WITH_PYTHON = {with_python}\n{_PROBE}"
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_an_edit_to_an_inlined_module_recompiles_and_an_unedited_run_hits_the_cache(tmp_path):
    package = Path(robosmc.__file__).resolve().parent
    copy = tmp_path / "robosmc"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    law = copy / Path(ctc.__file__).resolve().relative_to(package)
    source = law.read_text()
    assert source.count(_TERM) == 1

    first = _run(tmp_path, with_python=False)
    assert Path(first["package"]).resolve().parent == copy  # the copy, not the tree
    assert first["misses"] > 0 and first["hits"] == 0  # a cache of its own, empty at first

    law.write_text(source.replace(_TERM, "-2.0 * P[i, CTC_KP] * e[i]"))
    edited = _run(tmp_path, with_python=True)
    assert edited["misses"] > 0 and edited["hits"] == 0
    tau_before, tau, tau_python = (
        np.array(r) for r in (first["tau"], edited["tau"], edited["tau_python"])
    )
    assert np.max(np.abs(tau - tau_before)) > 1.0  # [N·m] the edit reached the compiled path
    scale = max(1.0, float(np.max(np.abs(tau_python))))
    np.testing.assert_allclose(tau, tau_python, rtol=0.0, atol=1e-12 * scale)

    again = _run(tmp_path, with_python=False)
    assert again["misses"] == 0 and again["hits"] > 0
    assert again["tau"] == edited["tau"]


def test_package_stamp_follows_contents_not_location_nor_caches(tmp_path, monkeypatch):
    package = Path(robosmc.__file__).resolve().parent
    copy = tmp_path / "robosmc"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    stamp = _jit.package_stamp()

    def stamp_of(root: Path) -> str:
        monkeypatch.setattr(_jit, "_PACKAGE_ROOT", root)
        _jit.package_stamp.cache_clear()
        try:
            return _jit.package_stamp()
        finally:
            monkeypatch.undo()
            _jit.package_stamp.cache_clear()

    assert stamp_of(copy) == stamp  # same files elsewhere: same stamp
    (copy / "__pycache__").mkdir(exist_ok=True)
    (copy / "__pycache__" / "kernel-1.py311.nbi").write_bytes(b"index")
    (copy / ".kernel.py.swp").write_bytes(b"editor")
    assert stamp_of(copy) == stamp  # caches and hidden files are not sources
    vmath = copy / "_vmath.py"
    vmath.write_text(vmath.read_text() + "\n")
    assert stamp_of(copy) != stamp  # one byte anywhere in the package
    assert _jit.package_stamp() == stamp


_PARALLEL = """
import json
import numpy as np
from numba import prange
from robosmc._jit import compile_kernel


def twice(x, out):
    for i in prange(x.shape[0]):
        out[i] = 2.0 * x[i]


twice_jit = compile_kernel(twice, parallel=True)
x = np.arange(64.0)
out = np.empty_like(x)
twice_jit(x, out)
assert np.array_equal(out, 2.0 * x)
stats = twice_jit.stats
print(json.dumps([sum(stats.cache_hits.values()), sum(stats.cache_misses.values())]))
"""


def test_parallel_kernels_are_cached_too(tmp_path):
    (tmp_path / "parallel_probe.py").write_text(_PARALLEL)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba_cache")
    runs = [
        subprocess.run(
            [sys.executable, "parallel_probe.py"],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        for _ in range(2)
    ]
    (hits0, misses0), (hits1, misses1) = (json.loads(r.stdout) for r in runs)
    assert (hits0, misses1) == (0, 0)
    assert misses0 > 0 and hits1 > 0

"""numba's on-disk cache of the kernels follows every edit of the code they compile (robosmc._jit).

A copy of the package, in a folder of its own, runs a short compiled CTC run in a fresh
process; an edit to the law's module (not the module of the compiled loop) must reach the
compiled path, a run without an edit must load the kernels from the cache, and so must a run
after edits that cannot change the compiled code (a module no kernel reaches, prose).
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

    # an edit to a module no kernel compiles, and to the prose of one it does: still cached
    plots = copy / "plots.py"
    plots.write_text(plots.read_text() + "\n\ndef _unused():\n    return 1\n")
    law.write_text(law.read_text().replace('"""', '"""Edited. ', 1))
    prose = _run(tmp_path, with_python=False)
    assert prose["misses"] == 0 and prose["hits"] > 0


_STAMP_PROBE = """
import json
from robosmc import _jit
from robosmc.sim import batch

kernel = batch._batch_lanes_jit.py_func
print(json.dumps([_jit.kernel_stamp(kernel), sorted(_jit.compiled_modules(kernel))]))
"""


def _stamp_in(root: Path) -> tuple[str, list[str]]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(root)
    done = subprocess.run(
        [sys.executable, "-c", _STAMP_PROBE],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    stamp, modules = json.loads(done.stdout.strip().splitlines()[-1])
    return stamp, modules


def test_kernel_stamp_follows_the_code_it_compiles_not_prose_nor_other_modules(tmp_path):
    from robosmc.sim import batch

    package = Path(robosmc.__file__).resolve().parent
    copy = tmp_path / "robosmc"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    stamp = _jit.kernel_stamp(batch._batch_lanes_jit.py_func)
    modules = set(_jit.compiled_modules(batch._batch_lanes_jit.py_func))
    # the batch kernel reaches the laws, the maths and the loop, not plots, reports or the CLI
    assert {"robosmc.control.ctc", "robosmc._vmath", "robosmc.sim.loop"} <= modules
    assert not modules & {"robosmc.plots", "robosmc.animate", "robosmc.cli", "robosmc.outdir"}

    assert _stamp_in(tmp_path)[0] == stamp  # the same code elsewhere: the same stamp
    (copy / "__pycache__").mkdir(exist_ok=True)
    (copy / "__pycache__" / "kernel-1.py311.nbi").write_bytes(b"index")
    plots = copy / "plots.py"
    plots.write_text(plots.read_text() + "\n\ndef _unused():\n    return 1\n")
    vmath = copy / "_vmath.py"
    source = vmath.read_text()
    assert source.startswith('"""')
    vmath.write_text('"""Edited prose."""  # and a comment\n' + source.split('"""', 2)[2])
    assert _stamp_in(tmp_path)[0] == stamp  # caches, a module it cannot reach, prose: kept
    vmath.write_text(source + "\n_EDIT = 1\n")
    assert _stamp_in(tmp_path)[0] != stamp  # code in a module it compiles in

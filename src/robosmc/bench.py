"""``robosmc bench``: speed figures, each beside a baseline measured in the same run.

Single runs: the warm wall time of one paper run per controller through the compiled loop,
beside the very same loop run as plain Python (``simulate(..., backend="python")``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from robosmc.control.laws import LAW_NAMES
from robosmc.experiments.paper import paper_scenario
from robosmc.sim.simulate import simulate


def _best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_single(
    t_final: float = 20.0,
    *,
    repeat: int = 5,
    reference_t_final: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Time one paper run per controller: compiled loop vs the same loop in plain Python.

    Parameters
    ----------
    t_final : float
        Horizon of each run [s] (paper: 20 s at dt = 1e-4, i.e. 200 001 samples).
    repeat : int
        Timed repetitions of the compiled run; the best is reported.
    reference_t_final : float, optional
        Horizon of the plain-Python reference run (default ``t_final``). When shorter, its
        time is scaled to ``t_final`` by the step count, and the output says so.

    Returns
    -------
    dict
        ``{"single_run_ms": {law: ms}, "python_reference_ms": {law: ms}, ...}``.
    """
    ref_t = t_final if reference_t_final is None else reference_t_final
    out: dict[str, Any] = {
        "t_final": t_final,
        "dt": 1e-4,
        "single_run_ms": {},
        "python_reference_ms": {},
        "python_reference_t_final": ref_t,
        "speedup": {},
    }
    for name in LAW_NAMES:
        sc = paper_scenario(name).replace(**{"sim.t_final": t_final})
        simulate(sc)  # compile or load the cache
        jit_s = _best_of(lambda sc=sc: simulate(sc), repeat)
        sc_ref = sc.replace(**{"sim.t_final": ref_t})
        t0 = time.perf_counter()
        simulate(sc_ref, backend="python")
        py_s = (time.perf_counter() - t0) * (sc.sim.n_steps / sc_ref.sim.n_steps)
        out["single_run_ms"][name] = 1e3 * jit_s
        out["python_reference_ms"][name] = 1e3 * py_s
        out["speedup"][name] = py_s / jit_s
        if progress:
            print(f"  {name}: compiled {1e3 * jit_s:.1f} ms, python {py_s:.2f} s", file=sys.stderr)
    return out


def format_single(res: dict[str, Any]) -> str:
    """A plain-text table of :func:`bench_single`'s result."""
    scaled = res["python_reference_t_final"] != res["t_final"]
    note = f" (measured over {res['python_reference_t_final']:g} s, scaled)" if scaled else ""
    lines = [
        f"One {res['t_final']:g} s paper run at dt = {res['dt']:g} s "
        f"({round(res['t_final'] / res['dt']) + 1} samples), warm:",
        f"{'controller':<10} {'compiled [ms]':>14} {'plain Python [ms]':>18} {'ratio':>8}",
    ]
    for name, ms in res["single_run_ms"].items():
        lines.append(
            f"{name:<10} {ms:>14.1f} {res['python_reference_ms'][name]:>18.0f} "
            f"{res['speedup'][name]:>7.0f}x"
        )
    lines.append(f"plain Python = the same loop source without numba{note}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """CLI entry of ``robosmc bench``."""
    res = bench_single(
        args.t_final,
        repeat=args.repeat,
        reference_t_final=args.reference_t_final,
        progress=not args.json,
    )
    print(json.dumps(res, indent=2) if args.json else format_single(res))
    return 0

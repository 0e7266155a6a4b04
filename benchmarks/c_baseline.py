"""The batched engine beside a scalar C implementation of the same loop with OpenMP.

Run: ``python benchmarks/c_baseline.py [--batch 1024] [--t-final 20] [--threads 2] [--repeat 1]
[--single-repeat 11]``

Compiles ``benchmarks/c_baseline/stismc_batch.c`` with the system C compiler
(``cc -O3 -march=native -ffp-contract=off -fopenmp``), runs the paper's 20 s run of the
proposed law for B scenarios with true masses within ±20 % through both, in this process,
and prints scenario-steps per second side by side. The C loop does the same work per step
(shared reference and disturbance tables, the law with the engine's inverse cube root, the
nominal inverse dynamics, RK4 on the true model with the engine's sine and cosine, the metric
sums of the paper's table and the disturbance-estimate error, the divergence check); both
give the same RMS errors and estimate errors (checked and printed). The C loop is scalar:
one scenario at a time per thread, where the engine runs eight in SIMD lanes
(:mod:`robosmc.sim.lanes`).

It also times one run the way a user makes it, ``robosmc.simulate`` with every signal
recorded, beside the C loop on that one scenario and one thread (best of
``--single-repeat``, the two interleaved). The C loop does less there, and the output says
how much of it is measurable:

* its reference and disturbance tables are filled before it starts, outside its time
  (printed: the time robosmc's table kernel takes to fill them), where ``simulate`` fills
  its own, block by block, inside the run;
* it keeps no traces, where ``simulate`` records ten signals per joint at every sample;
* it leaves out two metrics that ``simulate`` also accumulates at every sample: the
  high-pass filter of ``chatter_hf`` and the control-sample sum of ``chatter_tv``;
* ``simulate`` also packs the scenario and builds the result (Python).
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import robosmc
from robosmc.bench import _mc_scenarios
from robosmc.sim.batch import _fill_tables_jit
from robosmc.sim.kernel_io import pack
from robosmc.sim.simulate import simulate_batch

SOURCE = Path(__file__).resolve().parent / "c_baseline" / "stismc_batch.c"


def build(tmp: Path) -> ctypes.CDLL:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("no C compiler (cc/gcc) on PATH")
    lib = tmp / "stismc_batch.so"
    cmd = [cc, "-O3", "-march=native", "-ffp-contract=off", "-fopenmp", "-shared", "-fPIC"]
    subprocess.run([*cmd, str(SOURCE), "-o", str(lib), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


def run_c(
    lib: ctypes.CDLL, scenarios, threads: int
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Run the C loop: (RMS error (B, 2), RMS of d_hat - d (B, 2), wall seconds of the loop,
    wall seconds of filling its tables beforehand)."""
    inputs = [pack(s) for s in scenarios]
    first = inputs[0]
    sig, grid = first.signals, first.grid
    n_steps, dt = grid.n_steps, grid.dt
    ref_tab = np.zeros((3, 2, n_steps + 1))
    dist_tab = np.zeros((2, 2, n_steps + 1))
    t0 = time.perf_counter()
    _fill_tables_jit(
        sig.ref_kind, sig.ref_offset, sig.ref_terms, sig.dist_terms, dt, 0, n_steps + 1,
        ref_tab, dist_tab,
    )  # fmt: skip
    fill_seconds = time.perf_counter() - t0
    # The C loop reads them sample first: (N + 1, 3, n) and (N + 1, 2, n).
    ref_tab = np.ascontiguousarray(ref_tab.transpose(2, 0, 1))
    dist_tab = np.ascontiguousarray(dist_tab.transpose(2, 0, 1))
    tau_ext0 = np.sum(sig.dist_terms[:, :, 0] * np.sin(sig.dist_terms[:, :, 2]), axis=1)
    p_true = np.ascontiguousarray([i.plant.robot_true[:7] for i in inputs])
    p_nom = np.ascontiguousarray(first.plant.robot_nom[:7])
    gains = np.ascontiguousarray(first.P[0, :6])
    q0 = np.ascontiguousarray([i.plant.q0 for i in inputs])
    B = len(inputs)
    rms = np.zeros((B, 2))
    acc = np.zeros((B, 10, 2))
    status = np.zeros(B, dtype=np.int32)
    dbl = ctypes.POINTER(ctypes.c_double)

    def ptr(a):
        return a.ctypes.data_as(dbl)

    lib.run_batch.restype = None
    t0 = time.perf_counter()
    lib.run_batch(
        ctypes.c_int(B), ptr(p_true), ptr(p_nom), ptr(gains), ptr(q0), ctypes.c_double(dt),
        ctypes.c_long(n_steps), ctypes.c_long(grid.first_scored), ptr(ref_tab),
        ptr(dist_tab), ptr(tau_ext0),
        ctypes.c_double(first.plant.bound), ctypes.c_int(threads), ptr(rms), ptr(acc),
        status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    return rms, np.sqrt(acc[:, 8] / acc[:, 9]), seconds, fill_seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--t-final", type=float, default=20.0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--repeat", type=int, default=1, help="timed runs of each, interleaved (best is kept)"
    )
    parser.add_argument(
        "--single-repeat",
        type=int,
        default=11,
        help="timed single runs of each (robosmc.simulate, full traces, against the C loop "
        "on one scenario and one thread), interleaved; best is kept (0: skip)",
    )
    args = parser.parse_args(argv)
    scenarios = _mc_scenarios(args.batch, args.t_final)
    n_steps = scenarios[0].sim.n_steps
    c_times, engine_times = [], []
    single = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": args.t_final})
    single_times, c_single_times, fill_times = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        lib = build(Path(tmp))
        run_c(lib, scenarios[:2], args.threads)
        simulate_batch(scenarios[:2], threads=args.threads)
        robosmc.simulate(single)
        for _ in range(max(args.single_repeat, 0)):
            t0 = time.perf_counter()
            one = robosmc.simulate(single)
            single_times.append(time.perf_counter() - t0)
            c_one_rms, _, c_one_s, fill_s = run_c(lib, [single], 1)
            c_single_times.append(c_one_s)
            fill_times.append(fill_s)
        for _ in range(max(args.repeat, 1)):
            c_rms, c_est, c_s, _ = run_c(lib, scenarios, args.threads)
            c_times.append(c_s)
            t0 = time.perf_counter()
            res = simulate_batch(scenarios, threads=args.threads)
            engine_times.append(time.perf_counter() - t0)
    c_s, engine_s = min(c_times), min(engine_times)
    rel = lambda a, b: float(np.max(np.abs(a - b) / np.abs(b)))  # noqa: E731
    agree = rel(c_rms, res.metrics["rms"])
    agree_est = rel(c_est, res.metrics["d_hat_error_rms"])
    work = args.batch * n_steps
    print(
        f"B = {args.batch} paper runs of the proposed law, T = {args.t_final:g} s, "
        f"{args.threads} thread(s), best of {len(c_times)}:"
    )
    print(f"{'path':<34} {'scenario-steps/s':>17} {'wall [s]':>9}")
    print(f"{'robosmc batched engine (numba)':<34} {work / engine_s:>17.3e} {engine_s:>9.2f}")
    print(f"{'scalar C + OpenMP, same loop':<34} {work / c_s:>17.3e} {c_s:>9.2f}")
    print(
        f"engine / C speed: {c_s / engine_s:.2f}; max relative difference: RMS error "
        f"{agree:.1e}, RMS of d_hat - d {agree_est:.1e}"
    )
    if single_times:
        s_one, c_one = min(single_times), min(c_single_times)
        print(
            f"\none {args.t_final:g} s run of the proposed law, best of {len(single_times)}, "
            "interleaved:"
        )
        print(f"{'robosmc.simulate (full traces)':<34} {s_one * 1e3:>9.1f} ms")
        print(f"{'scalar C loop, metrics only':<34} {c_one * 1e3:>9.1f} ms")
        print(
            f"{'  its tables, filled before it':<34} {min(fill_times) * 1e3:>9.1f} ms "
            "(not in its time)"
        )
        print(
            f"simulate / C time: {s_one / c_one:.2f}; RMS error difference "
            f"{rel(c_one_rms[0], one.loop_metrics['rms']):.1e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

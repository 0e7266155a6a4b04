"""The Panda under the proposed law: whole loop against its Pinocchio calls, in one run.

Run: ``python benchmarks/bench_pinocchio.py [--t-final 10] [--repeat 3] [--batch 16]``

Prints, side by side and from the same process:

1. the 10 s Panda run at dt = 1e-4 (100 001 ``rnea`` + 400 001 ``aba`` calls): the wall time
   of the whole loop (best of ``--repeat``), the time inside the Pinocchio calls measured
   around each call during an instrumented run, the same calls replayed alone in a tight
   loop, and the ratios (target: loop ≤ 1.5 × its Pinocchio calls);
2. the readable plain-Python loop on a short horizon, scaled to the same horizon;
3. a gain sweep of ``--batch`` scenarios (1 s each): one fast run at a time against
   :func:`~robosmc.sim.doors.batch.simulate_lock_step` (``ModelPool`` + ``abaInParallel``)
   with 1 and 2 threads.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from robosmc.config import load_run_file, with_controller
from robosmc.control.stismc import STISMCGains
from robosmc.robots.build import build_robots
from robosmc.sim.doors import single as ps
from robosmc.sim.doors.batch import simulate_lock_step

PANDA = Path(__file__).resolve().parent.parent / "examples" / "panda.toml"


def _with_horizon(scenario, t_final: float):
    return scenario.replace(**{"sim.t_final": t_final})


def _replay(true, nominal, result) -> float:
    """The run's Pinocchio calls alone: one rnea and four aba per step on its states."""
    import pinocchio as pin

    m_t, d_t, _, _ = true.dynamics_views()
    m_n, d_n, _, _ = nominal.dynamics_views()
    q, dq, tau = (np.ascontiguousarray(x) for x in (result.q, result.dq, result.tau))
    rnea, aba = pin.rnea, pin.aba
    tic = time.perf_counter()
    for k in range(q.shape[0] - 1):
        qk, dqk, tk = q[k], dq[k], tau[k]
        rnea(m_n, d_n, qk, dqk, tk)
        aba(m_t, d_t, qk, dqk, tk)
        aba(m_t, d_t, qk, dqk, tk)
        aba(m_t, d_t, qk, dqk, tk)
        aba(m_t, d_t, qk, dqk, tk)
    return time.perf_counter() - tic


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=10.0, help="horizon [s]")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions (best is kept)")
    parser.add_argument("--python-t-final", type=float, default=0.1, help="readable path [s]")
    parser.add_argument("--batch", type=int, default=16, help="scenarios in the gain sweep")
    parser.add_argument("--batch-t-final", type=float, default=1.0, help="sweep horizon [s]")
    args = parser.parse_args(argv)

    scenario = _with_horizon(load_run_file(PANDA).scenario, args.t_final)
    true, nominal = build_robots(scenario.robot)
    n_steps = scenario.sim.n_steps
    ps.simulate_robot(_with_horizon(scenario, 0.001), true, nominal)  # compile / load

    loop_best, timed_best, replay_best = np.inf, None, np.inf
    result = None
    for _ in range(args.repeat):
        tic = time.perf_counter()
        result = ps.simulate_robot(scenario, true, nominal)
        loop_best = min(loop_best, time.perf_counter() - tic)
        timings = ps.DoorTimings()
        ps.simulate_robot(scenario, true, nominal, timings=timings)
        if timed_best is None or timings.loop_s < timed_best.loop_s:
            timed_best = timings
        replay_best = min(replay_best, _replay(true, nominal, result))
    assert timed_best is not None and result is not None

    short = _with_horizon(scenario, args.python_t_final)
    tic = time.perf_counter()
    ps.simulate_robot(short, true, nominal, backend="python")
    python_s = (time.perf_counter() - tic) * n_steps / short.sim.n_steps

    print(
        f"Panda (7 joints), stismc, T = {args.t_final:g} s, dt = {scenario.sim.dt:g} s: "
        f"{timed_best.n_rnea} rnea + {timed_best.n_aba} aba calls; cpu count {os.cpu_count()}"
    )
    print(f"{'':44s} {'seconds':>9s} {'x Pinocchio':>12s}")
    rows = [
        ("whole run, simulate_robot (best)", loop_best, loop_best / timed_best.pinocchio_s),
        ("instrumented run: whole loop", timed_best.loop_s, timed_best.ratio),
        ("instrumented run: inside Pinocchio calls", timed_best.pinocchio_s, 1.0),
        ("Pinocchio calls replayed alone", replay_best, replay_best / timed_best.pinocchio_s),
        ("readable Python loop (scaled)", python_s, python_s / timed_best.pinocchio_s),
    ]
    for label, sec, ratio in rows:
        print(f"{label:44s} {sec:9.3f} {ratio:12.2f}")
    print(
        f"whole run / replayed Pinocchio calls = {loop_best / replay_best:.2f} "
        f"(target <= 1.5); per step: {loop_best / n_steps * 1e6:.1f} us, "
        f"Pinocchio {timed_best.pinocchio_s / n_steps * 1e6:.1f} us"
    )

    if args.batch > 0:
        base = _with_horizon(scenario, args.batch_t_final)
        scale = np.linspace(0.5, 2.0, args.batch)
        sweep = [
            with_controller(base, "stismc", STISMCGains(k1=2.1 * f, k2=40.0 * f)) for f in scale
        ]
        tic = time.perf_counter()
        one_by_one = [ps.simulate_robot(sc, true, nominal) for sc in sweep]
        seq_s = time.perf_counter() - tic
        print(f"\ngain sweep: {args.batch} scenarios x {args.batch_t_final:g} s")
        print(f"{'one fast run at a time':44s} {seq_s:9.3f} {'1.00x':>12s}")
        for threads in (1, 2):
            tic = time.perf_counter()
            batch = simulate_lock_step(sweep, true, nominal, threads=threads)
            bat_s = time.perf_counter() - tic
            err = max(abs(a.q - b.q).max() for a, b in zip(one_by_one, batch, strict=True))
            label = f"simulate_batch, ModelPool, {threads} thread(s)"
            print(f"{label:44s} {bat_s:9.3f} {seq_s / bat_s:11.2f}x  (max |Δq| {err:.1e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

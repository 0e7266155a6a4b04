"""``Controller.step`` from Python beside ``simulate``'s cost per sample, in one run.

Run: ``python benchmarks/controller_step.py [--steps 100000] [--repeat 5] [--t-final 1]``

For the paper's two-link arm (the law and the nominal model compiled in) and the 7-joint
Panda of ``examples/panda.toml`` (Pinocchio's ``rnea`` between two kernels), prints:

1. ``ctrl.step(t, q, dq)`` called from a Python loop, per call (best of ``--repeat`` loops of
   ``--steps`` calls, on the states of a recorded run so that the law sees realistic
   errors); targets: ≤ 5 µs for the two-link arm, ≤ 10 µs for the Panda;
2. the same control samples by the kernel's entry point alone (no argument checks), with
   the guard ``step`` runs (the state kept, the output checked, docs/controller.md) and
   without it (``MODE_STEP`` / ``MODE_LAW`` alone, as the MuJoCo loop calls it);
3. ``robosmc.simulate`` of the same scenario, per sample (warm, best of ``--repeat``):
   what one sample of the compiled loop costs, plant and metrics included;
4. the floor of any compiled call from Python: a numba no-op taking one array, per call.

Every figure comes from the same process, so the ratios hold on any machine.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import robosmc
from robosmc.config import load_run_file
from robosmc.controller import Controller
from robosmc.sim.control_step import MODE_GUARD, MODE_LAW, MODE_STEP

PANDA = Path(__file__).resolve().parent.parent / "examples" / "panda.toml"
TARGET_US = {"two-link": 5.0, "panda": 10.0}


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        tic = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - tic)
    return best


def call_floor_us(steps: int, repeat: int) -> float:
    """µs per call of a compiled no-op taking one array, from a Python loop."""
    from numba import njit

    noop = njit(lambda x: 0)
    x = np.zeros(2)
    noop(x)

    def run() -> None:
        for _ in range(steps):
            noop(x)

    return _best(run, repeat) / steps * 1e6


def measure(name: str, scenario, steps: int, repeat: int) -> dict[str, float]:
    """Per-call and per-sample times [µs] of one scenario."""
    res = robosmc.simulate(scenario)  # compiles (or loads) the loop; its states feed the steps
    n_samples = scenario.sim.n_steps + 1
    loop_s = _best(lambda: robosmc.simulate(scenario), repeat)

    ctrl = Controller.from_scenario(scenario)
    period = ctrl.control_period
    rows = np.arange(steps) % res.q.shape[0]
    q = np.ascontiguousarray(res.q[rows])
    dq = np.ascontiguousarray(res.dq[rows])
    times = [k * period for k in range(steps)]
    step = ctrl.step

    def run_steps() -> None:
        ctrl.reset(0.0, q[0], dq[0])
        for k in range(steps):
            step(times[k], q[k], dq[k])

    step_s = _best(run_steps, repeat)

    control = ctrl._control  # the engine's side: robosmc.sim.control_step.ControlStep
    kernel, fixed = control.kernel, control.fixed
    torque, torque_args = control.torque, control.torque_args
    rnea = control.rnea

    def run_kernel(guard: int) -> None:
        ctrl.reset(0.0, q[0], dq[0])
        if rnea is None:
            mode = MODE_STEP | guard
            for k in range(steps):
                kernel(mode, times[k], q[k], dq[k], *fixed)
        else:
            fn, model, data = rnea
            qm, dqm, ddq = control.q_measured, control.dq_measured, control.ddq_cmd
            mode = MODE_LAW | guard
            for k in range(steps):
                kernel(mode, times[k], q[k], dq[k], *fixed)
                fn(model, data, qm, dqm, ddq)
                torque(*torque_args)

    kernel_s = _best(lambda: run_kernel(MODE_GUARD), repeat)
    unguarded_s = _best(lambda: run_kernel(0), repeat)
    return {
        "step_us": step_s / steps * 1e6,
        "kernel_us": kernel_s / steps * 1e6,
        "unguarded_us": unguarded_s / steps * 1e6,
        "simulate_sample_us": loop_s / n_samples * 1e6,
        "target_us": TARGET_US[name],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="calls per timed loop")
    parser.add_argument("--repeat", type=int, default=5, help="timed loops; the best counts")
    parser.add_argument("--t-final", type=float, default=2.0, help="horizon of simulate [s]")
    args = parser.parse_args(argv)
    horizon = {"sim.t_final": args.t_final}
    cases = {"two-link": robosmc.paper_scenario("stismc").replace(**horizon)}
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        print("panda: skipped (needs the [robots] extra: Pinocchio, example-robot-data)")
    else:
        cases["panda"] = load_run_file(PANDA).scenario.replace(**horizon)
    head = f"{'robot':<10} {'step':>9} {'kernel':>9} {'unguarded':>10} {'simulate':>10}"
    print(f"{head} {'target':>8}")
    print(f"{'':<10} {'µs/call':>9} {'µs/call':>9} {'µs/call':>10} {'µs/sample':>10} {'µs':>8}")
    for name, scenario in cases.items():
        r = measure(name, scenario, args.steps, args.repeat)
        flag = "ok" if r["step_us"] <= r["target_us"] else "over"
        print(
            f"{name:<10} {r['step_us']:>9.2f} {r['kernel_us']:>9.2f} {r['unguarded_us']:>10.2f} "
            f"{r['simulate_sample_us']:>10.2f} {r['target_us']:>8.1f}  {flag}"
        )
    floor = call_floor_us(args.steps, args.repeat)
    print("step: ctrl.step from a Python loop; kernel: its compiled calls alone;")
    print("unguarded: the same calls without the guard (state kept, output checked);")
    print("simulate: one sample of the compiled loop (plant, RK4 and metrics included);")
    print(f"floor: a compiled no-op called from Python with one array, {floor:.2f} µs/call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

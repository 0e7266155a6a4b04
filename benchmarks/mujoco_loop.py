"""The MuJoCo loop per step against its MuJoCo calls alone, in one run.

Run: ``python benchmarks/mujoco_loop.py [--t-final 2] [--repeat 3]``

For the Panda of ``examples/panda.toml`` (as a MuJoCo plant, contacts and limits on, under
the proposed law) and for the paper's arm, each with MuJoCo's RK4 and with the model's own
integrator, prints side by side and from the same process:

1. the whole loop (:func:`robosmc.sim.mujoco_loop.simulate_mujoco`, best of ``--repeat``)
   per step;
2. the time inside ``mj_forward`` and the integrator, measured around each call during an
   instrumented run (:class:`~robosmc.sim.mujoco_loop.MujocoTimings`);
3. the same number of bare ``mj_step`` calls in a tight Python loop on the same model;
4. the ratios of 1 to 2 and of 1 to 3 (target: the loop ≤ 1.5 × its MuJoCo calls).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from robosmc.config import Scenario, load_run_file
from robosmc.experiments.paper import paper_scenario
from robosmc.robots.build import build_robots
from robosmc.robots.mujoco_robot import mujoco_module
from robosmc.sim.mujoco_loop import MujocoTimings, plant_for_run, simulate_mujoco

PANDA = Path(__file__).resolve().parent.parent / "examples" / "mujoco_panda.toml"


def _bare_steps(plant, scenario: Scenario, n_steps: int, tau: np.ndarray) -> float:
    """``n_steps`` calls of ``mj_step`` alone, from the initial state, ``tau`` held."""
    mujoco = mujoco_module()
    run = plant_for_run(plant, scenario)
    m, d = run.model, run.data
    d.qpos[:] = scenario.initial.q0
    d.qfrc_applied[:] = tau
    step = mujoco.mj_step
    tic = time.perf_counter()
    for _ in range(n_steps):
        step(m, d)
    return time.perf_counter() - tic


def _measure(name: str, scenario: Scenario, repeat: int) -> dict[str, float]:
    plant, nominal = build_robots(scenario.robot)
    simulate_mujoco(scenario.replace(**{"sim.t_final": 1e-3}), plant, nominal)  # compile
    n = scenario.sim.n_steps
    best = np.inf
    result = None
    for _ in range(repeat):
        tic = time.perf_counter()
        result = simulate_mujoco(scenario, plant, nominal)
        best = min(best, time.perf_counter() - tic)
    timings = MujocoTimings()
    simulate_mujoco(scenario, plant, nominal, timings=timings)
    bare = min(_bare_steps(plant, scenario, n, result.tau[0]) for _ in range(repeat))
    return {
        "name": name,
        "loop_us": best / n * 1e6,
        "inside_us": timings.mujoco_s / timings.n_steps * 1e6,
        "bare_us": bare / n * 1e6,
        "vs_inside": best / timings.mujoco_s,
        "vs_bare": best / bare,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=2.0, help="horizon [s]")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions (best is kept)")
    args = parser.parse_args(argv)

    horizon = {"sim.t_final": args.t_final}
    panda = load_run_file(PANDA).scenario.replace(**horizon)
    arm = paper_scenario("stismc").replace(**{"robot.kind": "mujoco", **horizon})
    cases = [
        ("Panda, RK4", panda.replace(**{"robot.integrator": "RK4"})),
        ("Panda, model's (Euler)", panda.replace(**{"robot.integrator": "model"})),
        ("paper arm, RK4", arm),
    ]
    rows = [_measure(name, s, args.repeat) for name, s in cases]
    print(
        f"MuJoCo loop, {args.t_final:g} s at dt = {panda.sim.dt:g} "
        f"({panda.sim.n_steps} steps; best of {args.repeat}; {os.cpu_count()} cores, "
        f"Python {sys.version.split()[0]}, mujoco {mujoco_module().__version__})"
    )
    head = f"{'case':<24}{'loop':>10}{'MuJoCo in loop':>16}{'bare mj_step':>14}"
    print(head + f"{'loop/in':>10}{'loop/bare':>11}   [us per step]")
    for r in rows:
        print(
            f"{r['name']:<24}{r['loop_us']:>10.2f}{r['inside_us']:>16.2f}{r['bare_us']:>14.2f}"
            f"{r['vs_inside']:>10.2f}{r['vs_bare']:>11.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

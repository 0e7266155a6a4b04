"""The MuJoCo loop per step against its MuJoCo calls alone, in one run.

Run: ``python benchmarks/mujoco_loop.py [--t-final 2] [--repeat 3]``

For the Panda of ``examples/mujoco_panda.toml`` (as a MuJoCo plant, contacts and limits on,
under the proposed law; the nominal model Pinocchio's ``rnea``), with MuJoCo's RK4 and with
the model's own integrator, and for the paper's arm with RK4 (a Pinocchio nominal, and the
MJCF alone: ``mj_inverse`` on the nominal copy), prints side by side and from the same
process, the two loops run in turn within each repetition:

1. the loop of :func:`robosmc.sim.mujoco_loop.simulate_mujoco` per step (its wall time,
   :class:`~robosmc.sim.mujoco_loop.MujocoTimings` without the clock; best of
   ``--repeat``), with the compiled loop (``compiled=True``) and with the loop driven from
   Python (``compiled=False``: one :meth:`robosmc.Controller.step` and one call per MuJoCo
   function per sample, as a user's own MuJoCo loop does); what a run costs outside its
   loop (the controller, the packing, the result) is printed apart, per run;
2. the time inside ``mj_forward`` and the integrator during an instrumented run of the
   compiled loop (:class:`~robosmc.sim.mujoco_loop.MujocoTimings`: a clock read around
   each call);
3. as many bare ``mj_step`` calls in a tight Python loop on the same model;
4. the ratios of each loop to 2 and to 3 (target: the loop ≤ 1.5 × its MuJoCo calls).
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
from robosmc.robots.mujoco_robot import mujoco_module, two_link_mjcf_path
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
    short = scenario.replace(**{"sim.t_final": 1e-3})
    for compiled in (True, False):  # compile (or load) every kernel first
        simulate_mujoco(short, plant, nominal, compiled=compiled)
    n = scenario.sim.n_steps
    best = {True: np.inf, False: np.inf, "setup": np.inf, "inside": np.inf, "bare": np.inf}
    for _ in range(repeat):
        for compiled in (True, False):
            loop = MujocoTimings(clock=False)  # the loop's wall time alone, run as untimed
            tic = time.perf_counter()
            result = simulate_mujoco(scenario, plant, nominal, compiled=compiled, timings=loop)
            whole = time.perf_counter() - tic
            best[compiled] = min(best[compiled], loop.loop_s)
            best["setup"] = min(best["setup"], whole - loop.loop_s)
        timings = MujocoTimings()
        simulate_mujoco(scenario, plant, nominal, compiled=True, timings=timings)
        best["inside"] = min(best["inside"], timings.mujoco_s / timings.n_steps * n)
        best["bare"] = min(best["bare"], _bare_steps(plant, scenario, n, result.tau[0]))
    us = {key: value / n * 1e6 for key, value in best.items()}
    return {
        "name": name,
        "loop_us": us[True],
        "python_us": us[False],
        "inside_us": us["inside"],
        "bare_us": us["bare"],
        "setup_ms": best["setup"] * 1e3,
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
        ("paper arm, RK4, MJCF", arm.replace(**{"robot.mjcf": str(two_link_mjcf_path())})),
    ]
    rows = [_measure(name, s, args.repeat) for name, s in cases]
    print(
        f"MuJoCo loop, {args.t_final:g} s at dt = {panda.sim.dt:g} "
        f"({panda.sim.n_steps} steps; best of {args.repeat}; {os.cpu_count()} cores, "
        f"Python {sys.version.split()[0]}, mujoco {mujoco_module().__version__})"
    )
    print(
        f"{'':<24}{'loop':>9}{'Python':>9}{'MuJoCo':>9}{'bare':>9}"
        f"{'loop/':>8}{'loop/':>8}{'Python/':>9}{'Python/':>9}"
    )
    print(
        f"{'case':<24}{'':>9}{'loop':>9}{'in loop':>9}{'mj_step':>9}"
        f"{'in':>8}{'bare':>8}{'in':>9}{'bare':>9}   [us per step]"
    )
    for r in rows:
        loop, python, inside, bare = r["loop_us"], r["python_us"], r["inside_us"], r["bare_us"]
        print(
            f"{r['name']:<24}{loop:>9.2f}{python:>9.2f}{inside:>9.2f}{bare:>9.2f}"
            f"{loop / inside:>8.2f}{loop / bare:>8.2f}{python / inside:>9.2f}{python / bare:>9.2f}"
        )
    setup = ", ".join(f"{r['setup_ms']:.1f}" for r in rows)
    print(f"per run, outside the loop (controller, packing, result) [ms]: {setup}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

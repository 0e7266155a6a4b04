"""Drive a MuJoCo Panda with robosmc's controller from your own simulation loop.

Run: ``python examples/mujoco_panda.py [--t-final 2] [--law stismc]``

The loop below is the shape of any user's MuJoCo code: the model and its ``MjData`` are
MuJoCo's own, robosmc only turns a measurement into a torque (:class:`robosmc.Controller`,
built from ``examples/mujoco_panda.toml``: the law, its gains, the reference and the
nominal model, Pinocchio on the Panda's URDF with the masses 20 % low). The torque goes
into ``qfrc_applied``; the model's actuators are switched off. The external disturbance of
the scenario is the plant's, not the controller's, so this loop applies it itself.

``robosmc run examples/mujoco_panda.toml`` runs the same closed loop through robosmc's own
MuJoCo driver (:mod:`robosmc.sim.mujoco_loop`), with the metrics and the record; the final
lines below compare the two.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np

import robosmc
from robosmc.config import load_run_file, with_controller
from robosmc.controller import Controller
from robosmc.disturbances import sinusoid_sum_into
from robosmc.robots.build import build_robots

SCENARIO = Path(__file__).resolve().parent / "mujoco_panda.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=2.0, help="horizon [s]")
    parser.add_argument("--law", default="stismc", help="one of the file's laws")
    args = parser.parse_args(argv)

    run_file = load_run_file(SCENARIO)
    gains = (run_file.compare or {}).get(args.law, run_file.scenario.controller.gains)
    scenario = with_controller(run_file.scenario, args.law, gains)
    scenario = scenario.replace(**{"sim.t_final": args.t_final})

    # Your MuJoCo model: here the Panda's URDF compiled by MuJoCo (any MjModel with the
    # same seven joints would do), actuators off, stepped at the scenario's dt with RK4.
    plant, _ = build_robots(scenario.robot)
    model = plant.model.__copy__()
    model.opt.timestep = scenario.sim.dt
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    data = mujoco.MjData(model)
    data.qpos[:] = scenario.initial.q0
    data.qvel[:] = scenario.initial.dq0

    controller = Controller.from_scenario(scenario)
    disturbance = np.array(scenario.disturbance.terms, dtype=float)
    tau_ext = np.zeros(controller.n)
    errors = []
    controller.reset(data.time, data.qpos, data.qvel)
    for k in range(scenario.sim.n_steps):
        t = k * scenario.sim.dt
        if k % scenario.sim.control_every == 0:
            tau = controller.step(t, data.qpos, data.qvel)  # held until the next call
            errors.append(data.qpos - controller.q_ref)
        sinusoid_sum_into(disturbance, t, tau_ext)
        data.qfrc_applied[:] = tau + tau_ext
        mujoco.mj_step(model, data)

    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    ours = robosmc.simulate(scenario.replace(**{"robot.integrator": "RK4"}))
    print(f"{args.law} on the MuJoCo Panda, {args.t_final:g} s at dt = {scenario.sim.dt:g}")
    print("RMS tracking error per joint [rad], this loop:    ", np.array2string(rms, precision=5))
    print(
        "RMS tracking error per joint [rad], robosmc.simulate:",
        np.array2string(ours.loop_metrics["rms"], precision=5),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""One run of a Pinocchio robot through the door loop (:mod:`robosmc.sim.doors.derive`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from robosmc.config import Scenario
from robosmc.robots.build import build_robots
from robosmc.sim.doors.derive import (
    DOOR_ABA_NOM,
    DOOR_ABA_TRUE,
    DOOR_RNEA_NOM,
    DOOR_RNEA_TRUE,
    door_loop,
)
from robosmc.sim.drive import (
    BACKENDS,
    Backend,
    LoopOutput,
    OnDivergence,
    check_choice,
    result_from_loop,
    run_loop,
)
from robosmc.sim.kernel_io import RunInputs, pack, whole_run_args
from robosmc.sim.result import SimResult


@dataclass
class DoorTimings:
    """Where the time of one compiled run went (filled when ``timings=`` is given)."""

    loop_s: float = 0.0  # [s] the whole loop, Pinocchio calls included
    pinocchio_s: float = 0.0  # [s] inside the rnea / aba calls (perf_counter around each)
    n_rnea: int = 0
    n_aba: int = 0

    @property
    def ratio(self) -> float:
        """Whole loop over Pinocchio calls (1 = no overhead at all)."""
        return self.loop_s / self.pinocchio_s if self.pinocchio_s > 0 else math.inf


def check_robots(inp: RunInputs, robot_true: Any, robot_nom: Any) -> None:
    """Refuse robots that are not Pinocchio robots of the scenario's size."""
    for name, robot in (("robot_true", robot_true), ("robot_nom", robot_nom)):
        if not hasattr(robot, "dynamics_views"):
            raise TypeError(f"{name} must be a PinocchioRobot, got {type(robot).__name__}")
        if robot.n != inp.n:
            raise ValueError(f"{name} has n = {robot.n} joints, the scenario has {inp.n}")


def door_args(inp: RunInputs, record_every: int, doors: tuple) -> tuple[tuple, Any, Any]:
    """``(args, state, record)`` of the door loop over the whole horizon of ``inp``.

    ``doors`` are the eight buffers of :data:`~robosmc.sim.doors.derive.DOOR_ARGS`. The
    robots in ``inp.plant`` are replaced by placeholders: the driver serves the dynamics.
    """
    placeholder = inp.replace(robot_true=0, robot_nom=0)
    args, state, record = whole_run_args(placeholder, record_every)
    return (*args, *doors), state, record


def run_loop_doors(
    inp: RunInputs,
    robot_true: Any,
    robot_nom: Any,
    *,
    record_every: int = 1,
    timings: DoorTimings | None = None,
) -> LoopOutput:
    """Run the compiled loop over a whole horizon with Pinocchio robots.

    Parameters
    ----------
    inp : RunInputs
        The packed run (its robots are ignored).
    robot_true, robot_nom : PinocchioRobot
        The plant (``aba``) and the controller's model (``rnea``); n joints each. They may
        be the same object.
    record_every : int
        Keep every ``record_every``-th sample (0: keep none, metrics only).
    timings : DoorTimings, optional
        If given, filled with the loop's wall time and the time inside Pinocchio calls.
    """
    import pinocchio as pin

    check_robots(inp, robot_true, robot_nom)
    n = inp.n
    door_q, door_v, door_u = np.zeros(n), np.zeros(n), np.zeros(n)
    outcome = np.zeros(2, dtype=np.int64)
    m_true, d_true, true_tau, true_ddq = robot_true.dynamics_views()
    m_nom, d_nom, nom_tau, nom_ddq = robot_nom.dynamics_views()
    # Compiled without numba's runtime, the generator holds no references: ``args`` keeps
    # every buffer alive until the loop is done.
    doors = (door_q, door_v, door_u, nom_tau, nom_ddq, true_tau, true_ddq, outcome)
    args, state, record = door_args(inp, record_every, doors)
    gen = door_loop()(*args)
    rnea, aba = pin.rnea, pin.aba
    calls = {
        DOOR_ABA_TRUE: (aba, m_true, d_true),
        DOOR_RNEA_NOM: (rnea, m_nom, d_nom),
        DOOR_RNEA_TRUE: (rnea, m_true, d_true),
        DOOR_ABA_NOM: (aba, m_nom, d_nom),
    }
    if timings is None:
        for door in gen:
            if door == DOOR_ABA_TRUE:
                aba(m_true, d_true, door_q, door_v, door_u)
            elif door == DOOR_RNEA_NOM:
                rnea(m_nom, d_nom, door_q, door_v, door_u)
            else:
                fn, model, data = calls[door]
                fn(model, data, door_q, door_v, door_u)
    else:
        perf = time.perf_counter
        t_pin = 0.0
        counts = dict.fromkeys(calls, 0)
        tic = perf()
        for door in gen:
            fn, model, data = calls[door]
            t0 = perf()
            fn(model, data, door_q, door_v, door_u)
            t_pin += perf() - t0
            counts[door] += 1
        timings.loop_s += perf() - tic
        timings.pinocchio_s += t_pin
        timings.n_rnea += counts[DOOR_RNEA_NOM] + counts[DOOR_RNEA_TRUE]
        timings.n_aba += counts[DOOR_ABA_TRUE] + counts[DOOR_ABA_NOM]
    del gen, args
    return LoopOutput(
        status=int(outcome[0]),
        k_next=int(outcome[1]),
        rec=record.rec,
        acc=state.acc,
        work=state.work,
        every=record.every,
    )


def simulate_robot(
    scenario: Scenario,
    robot_true: Any = None,
    robot_nom: Any = None,
    *,
    backend: Backend = "jit",
    on_divergence: OnDivergence = "return",
    timings: DoorTimings | None = None,
) -> SimResult:
    """Run ``scenario`` with Pinocchio robots and return its record.

    :func:`robosmc.simulate` calls this for URDF robots; call it directly to pass robots
    built elsewhere.

    Parameters
    ----------
    scenario : Scenario
        Law, reference, disturbance, noise, initial state and timing, all of size n.
    robot_true, robot_nom : PinocchioRobot, optional
        The plant and the controller's model. Default: built from ``scenario.robot``
        (:func:`robosmc.robots.build.build_robots`).
    backend : {"jit", "python"}
        ``"jit"``: the compiled loop, stopping at each Pinocchio call (default);
        ``"python"``: the same loop as plain Python (readable, ~50x slower).
    on_divergence : {"return", "raise"}
        A run that stops early: a value on the result, or raised.
    timings : DoorTimings, optional
        ``backend="jit"`` only: filled with the loop's and Pinocchio's time.
    """
    check_choice("backend", backend, BACKENDS)
    if robot_true is None or robot_nom is None:
        built_true, built_nom = build_robots(scenario.robot)
        robot_true = built_true if robot_true is None else robot_true
        robot_nom = built_nom if robot_nom is None else robot_nom
    inp = pack(scenario, robots=(robot_true, robot_nom))
    check_robots(inp, robot_true, robot_nom)
    if backend == "jit":
        out = run_loop_doors(inp, robot_true, robot_nom, timings=timings)
    else:
        out = run_loop(inp, backend="python")
    return result_from_loop(scenario, inp, out, on_divergence=on_divergence)

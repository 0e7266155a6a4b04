"""Many scenarios on one URDF model at once: Pinocchio's ``ModelPool`` and ``*InParallel``.

A gain sweep runs B scenarios that share the robot (one true model, one nominal model) and
the time grid. Their loops then reach the same door at the same moment — one ``rnea`` per
control sample, four ``aba`` per step — so :func:`simulate_lock_step` runs the B compiled door
loops of :mod:`robosmc.sim.doors.derive` in lock step and serves each door of all of them
with one call: ``rneaInParallel`` / ``abaInParallel`` over a ``ModelPool``, with the B
configurations as the columns of one (n, B) matrix. That saves the Python-binding overhead
of B separate calls (most of a 7-joint ``aba``'s 2 µs from Python) and spreads the
rigid-body work over ``threads`` OpenMP threads.

Each scenario's result equals its own :func:`~robosmc.sim.doors.single.simulate_robot` run
to rounding (Pinocchio's batched and single calls are the same algorithm; tested).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from robosmc.config import Scenario
from robosmc.sim.doors.derive import (
    DOOR_ABA_NOM,
    DOOR_ABA_TRUE,
    DOOR_RNEA_NOM,
    DOOR_RNEA_TRUE,
    door_loop,
)
from robosmc.sim.doors.single import check_robots, door_args
from robosmc.sim.drive import LoopOutput, OnDivergence, result_from_loop
from robosmc.sim.kernel_io import GRID_FIELDS, check_shared, pack
from robosmc.sim.result import SimResult


def simulate_lock_step(
    scenarios: Sequence[Scenario],
    robot_true: Any,
    robot_nom: Any,
    *,
    threads: int | None = None,
    record_every: int = 1,
    on_divergence: OnDivergence = "return",
) -> list[SimResult]:
    """Run B scenarios on one true and one nominal model, batching the Pinocchio calls.

    :func:`robosmc.simulate_batch` calls this for URDF robots, once per distinct robot.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Size B; same dt, horizon and control period (laws, gains, references, disturbances,
        noise and initial states may differ). Sizes n of the robots.
    robot_true, robot_nom : PinocchioRobot
        The plant and the controller's model, shared by all scenarios.
    threads : int, optional
        OpenMP threads of ``abaInParallel`` / ``rneaInParallel`` (default: the CPU count).
    record_every : int
        Keep every ``record_every``-th sample of every run (0: metrics only).
    on_divergence : {"return", "raise"}
        A run that stops early: a value on its result, or raised (the first).

    Returns
    -------
    list of SimResult
        One per scenario, in order.
    """
    import pinocchio as pin

    if not scenarios:
        return []
    check_shared(scenarios, GRID_FIELDS)
    inputs = [pack(sc, robots=(robot_true, robot_nom)) for sc in scenarios]
    for inp in inputs:
        check_robots(inp, robot_true, robot_nom)
    b_count = len(scenarios)
    n = robot_true.n
    threads = int(threads or os.cpu_count() or 1)
    pool_true = pin.ModelPool(robot_true.model, b_count)
    pool_nom = pin.ModelPool(robot_nom.model, b_count)
    # Column b is scenario b; Fortran order makes each column a contiguous vector.
    door_q, door_v, door_u = (np.zeros((n, b_count), order="F") for _ in range(3))
    out_tau, out_ddq = np.zeros((n, b_count), order="F"), np.zeros((n, b_count), order="F")
    keep: list[tuple] = []  # every buffer a generator reads, alive until the end
    gens = []
    for b, inp in enumerate(inputs):
        outcome = np.zeros(2, dtype=np.int64)
        doors = (
            door_q[:, b],
            door_v[:, b],
            door_u[:, b],
            out_tau[:, b],  # rnea of the nominal model
            out_ddq[:, b],  # aba of the nominal model
            out_tau[:, b],
            out_ddq[:, b],
            outcome,
        )
        args, state, record = door_args(inp, record_every, doors)
        keep.append((args, state, record, outcome))
        gens.append(door_loop()(*args))

    active = list(gens)
    while active:
        doors_now = [next(g, -1) for g in active]  # -1: that loop has ended
        if -1 in doors_now:  # the horizon, or a divergence
            active = [g for g, d in zip(active, doors_now, strict=True) if d != -1]
            doors_now = [d for d in doors_now if d != -1]
            if not doors_now:
                break
        door = doors_now[0]
        if doors_now.count(door) != len(doors_now):  # pragma: no cover - lock step by design
            raise RuntimeError("batched loops left lock step")
        if door == DOOR_ABA_TRUE:
            pin.abaInParallel(threads, pool_true, door_q, door_v, door_u, out_ddq)
        elif door == DOOR_RNEA_NOM:
            pin.rneaInParallel(threads, pool_nom, door_q, door_v, door_u, out_tau)
        elif door == DOOR_RNEA_TRUE:
            pin.rneaInParallel(threads, pool_true, door_q, door_v, door_u, out_tau)
        elif door == DOOR_ABA_NOM:
            pin.abaInParallel(threads, pool_nom, door_q, door_v, door_u, out_ddq)

    results = []
    for sc, inp, (_, state, record, outcome) in zip(scenarios, inputs, keep, strict=True):
        out = LoopOutput(
            status=int(outcome[0]),
            k_next=int(outcome[1]),
            rec=record.rec,
            acc=state.acc,
            work=state.work,
            every=record.every,
        )
        results.append(result_from_loop(sc, inp, out, on_divergence=on_divergence))
    del gens, active, keep
    return results

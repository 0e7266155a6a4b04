"""Many scenarios on one URDF model at once: Pinocchio's ``ModelPool`` and ``*InParallel``.

A gain sweep runs B scenarios that share the robot (one true model, one nominal model) and
the time grid. Their loops then reach the same door at the same moment — one ``rnea`` per
control sample, four ``aba`` per step — so :func:`simulate_batch` runs the B compiled door
loops of :mod:`robosmc.sim.pinocchio_sim` in lock step and serves each door of all of them
with one call: ``rneaInParallel`` / ``abaInParallel`` over a ``ModelPool``, with the B
configurations as the columns of one (n, B) matrix. That saves the Python-binding overhead
of B separate calls (most of a 7-joint ``aba``'s 2 µs from Python) and spreads the
rigid-body work over ``num_threads`` OpenMP threads.

Each scenario's result equals its own :func:`~robosmc.sim.pinocchio_sim.simulate_robot` run
to rounding (Pinocchio's batched and single calls are the same algorithm; tested).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from robosmc.config import Scenario
from robosmc.errors import SimulationDiverged
from robosmc.sim.pinocchio_sim import (
    DOOR_ABA_NOM,
    DOOR_ABA_TRUE,
    DOOR_RNEA_NOM,
    DOOR_RNEA_TRUE,
    _check_robots,
    door_loop,
)
from robosmc.sim.result import SimResult
from robosmc.sim.simulate import (
    LoopOutput,
    kernel_inputs,
    loop_args,
    result_from_loop,
)


def _same_grid(scenarios: Sequence[Scenario]) -> None:
    first = scenarios[0].sim
    for i, sc in enumerate(scenarios[1:], start=1):
        s = sc.sim
        if (s.dt, s.n_steps, s.control_every) != (first.dt, first.n_steps, first.control_every):
            raise ValueError(
                f"scenario {i} has another time grid (dt, n_steps, control_every) = "
                f"{(s.dt, s.n_steps, s.control_every)} than scenario 0 "
                f"{(first.dt, first.n_steps, first.control_every)}; a batch runs in lock step"
            )


def simulate_batch(
    scenarios: Sequence[Scenario],
    robot_true: Any,
    robot_nom: Any,
    *,
    num_threads: int | None = None,
    record_every: int = 1,
    raise_on_divergence: bool = True,
) -> list[SimResult | SimulationDiverged]:
    """Run B scenarios on one true and one nominal model, batching the Pinocchio calls.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Size B; same dt, horizon and control period (laws, gains, references, disturbances,
        noise and initial states may differ). Sizes n of the robots.
    robot_true, robot_nom : PinocchioRobot
        The plant and the controller's model, shared by all scenarios.
    num_threads : int, optional
        OpenMP threads of ``abaInParallel`` / ``rneaInParallel`` (default: the CPU count).
    record_every : int
        Keep every ``record_every``-th sample of every run (0: metrics only).
    raise_on_divergence : bool
        Raise the first :class:`SimulationDiverged`; otherwise return it in that slot.

    Returns
    -------
    list of SimResult (or SimulationDiverged)
        One per scenario, in order.
    """
    import pinocchio as pin

    if not scenarios:
        return []
    _same_grid(scenarios)
    inputs = [kernel_inputs(sc) for sc in scenarios]
    for inp in inputs:
        _check_robots(inp, robot_true, robot_nom)
    b_count = len(scenarios)
    n = robot_true.n
    threads = int(num_threads or os.cpu_count() or 1)
    pool_true = pin.ModelPool(robot_true.model, b_count)
    pool_nom = pin.ModelPool(robot_nom.model, b_count)
    # Column b is scenario b; Fortran order makes each column a contiguous vector.
    door_q, door_v, door_u = (np.zeros((n, b_count), order="F") for _ in range(3))
    out_tau, out_ddq = np.zeros((n, b_count), order="F"), np.zeros((n, b_count), order="F")
    keep: list[tuple] = []  # every buffer a generator reads, alive until the end
    gens = []
    for b, inp in enumerate(inputs):
        outcome = np.zeros(2, dtype=np.int64)
        args, (rec, acc, work) = loop_args(inp, record_every=record_every, robots=(0, 0))
        args = (
            *args,
            door_q[:, b],
            door_v[:, b],
            door_u[:, b],
            out_tau[:, b],  # rnea of the nominal model
            out_ddq[:, b],  # aba of the nominal model
            out_tau[:, b],
            out_ddq[:, b],
            outcome,
        )
        keep.append((args, rec, acc, work, outcome))
        gens.append(door_loop()(*args))

    active = list(gens)
    while active:
        doors = [next(g, -1) for g in active]  # -1: that loop has ended
        if -1 in doors:  # the horizon, or a divergence
            active = [g for g, d in zip(active, doors, strict=True) if d != -1]
            doors = [d for d in doors if d != -1]
            if not doors:
                break
        door = doors[0]
        if doors.count(door) != len(doors):  # pragma: no cover - lock step is by construction
            raise RuntimeError("batched loops left lock step")
        if door == DOOR_ABA_TRUE:
            pin.abaInParallel(threads, pool_true, door_q, door_v, door_u, out_ddq)
        elif door == DOOR_RNEA_NOM:
            pin.rneaInParallel(threads, pool_nom, door_q, door_v, door_u, out_tau)
        elif door == DOOR_RNEA_TRUE:
            pin.rneaInParallel(threads, pool_true, door_q, door_v, door_u, out_tau)
        elif door == DOOR_ABA_NOM:
            pin.abaInParallel(threads, pool_nom, door_q, door_v, door_u, out_ddq)

    results: list[SimResult | SimulationDiverged] = []
    for sc, inp, (_, rec, acc, work, outcome) in zip(scenarios, inputs, keep, strict=True):
        out = LoopOutput(int(outcome[0]), int(outcome[1]), rec, acc, work)
        try:
            results.append(result_from_loop(sc, inp, out))
        except SimulationDiverged as exc:
            if raise_on_divergence:
                raise
            results.append(exc)
    del gens, active, keep
    return results

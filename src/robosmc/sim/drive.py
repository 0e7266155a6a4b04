"""One whole run of the loop, and its :class:`~robosmc.sim.result.SimResult`.

The analytic arm's single runs (:func:`run_loop`) and the Pinocchio door loop
(:mod:`robosmc.sim.doors`) both end here: :func:`result_from_loop` turns what the loop left
behind into a result, with one divergence policy for every driver (docs/model.md §4): a run
that stops early is a value on the result (``status``, ``t_stop``, ``divergence``), raised
on request (``on_divergence="raise"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from robosmc._jit import kernel_codegen
from robosmc.config import Scenario
from robosmc.control.laws import HAS_ESTIMATE, HAS_SLIDING_VARIABLE
from robosmc.errors import SimulationDiverged
from robosmc.metrics import N_METRICS, metrics_finalize, table_to_dict
from robosmc.robots.base import Array
from robosmc.sim.batch import run_single
from robosmc.sim.kernel_io import RunInputs, whole_run_args
from robosmc.sim.lanes import N_TWO_LINK
from robosmc.sim.loop import RECORDED, STATUS_OK, W_DQ, W_Q, advance, advance_jit, stop_reason
from robosmc.sim.result import SimResult

Backend = Literal["jit", "python"]
OnDivergence = Literal["return", "raise"]
BACKENDS: tuple[str, ...] = ("jit", "python")
ON_DIVERGENCE: tuple[str, ...] = ("return", "raise")


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")


@dataclass(frozen=True)
class LoopOutput:
    """What one call of the loop over a whole run leaves behind."""

    status: int
    k_next: int
    rec: Array  # (R, N_RECORDED, n)
    acc: Array  # (n, ACC_WIDTH)
    work: Array  # (WORK_ROWS, n): the final (or offending) state in rows W_Q, W_DQ
    every: int = 1  # the record keeps every ``every``-th sample
    reason: str = ""  # why the run stopped, where the driver words it (else from status)


def run_loop(inp: RunInputs, *, backend: Backend = "jit", record_every: int = 1) -> LoopOutput:
    """Run the loop over the whole horizon of ``inp``.

    ``backend="jit"`` runs the analytic arm as a batch of one
    (:func:`robosmc.sim.batch.run_single`: the state on the stack, the reference and the
    external torque from tables filled per block by vectorized loops), bit for bit the
    same numbers as the loop compiled as it is (:data:`~robosmc.sim.loop.advance_jit`,
    used for other packed robots).
    ``backend="python"`` runs :func:`~robosmc.sim.loop.advance` as plain Python, and also
    accepts robot objects with ``inverse_dynamics_into`` and ``forward_dynamics_into`` in
    ``inp.plant`` in place of the packed two-link parameters (any plant whose dynamics are
    not compiled, e.g. a URDF robot).
    """
    check_choice("backend", backend, BACKENDS)
    if backend == "jit" and isinstance(inp.plant.robot_true, np.ndarray) and inp.n == N_TWO_LINK:
        status, k_next, state, record = run_single(inp, record_every)
        return LoopOutput(
            status=status,
            k_next=k_next,
            rec=record.rec,
            acc=state.acc,
            work=state.work,
            every=record.every,
        )
    args, state, record = whole_run_args(inp, record_every)
    if backend == "jit":
        with kernel_codegen():
            status, k_next = advance_jit(*args)
    else:
        status, k_next = advance(*args)
    return LoopOutput(
        status=int(status),
        k_next=int(k_next),
        rec=record.rec,
        acc=state.acc,
        work=state.work,
        every=record.every,
    )


def result_from_loop(
    scenario: Scenario,
    inp: RunInputs,
    out: LoopOutput,
    *,
    on_divergence: OnDivergence = "return",
) -> SimResult:
    """The :class:`SimResult` of a finished loop.

    A run that stopped early keeps its traces up to the last sample reached, NaN metrics,
    and the :class:`~robosmc.errors.SimulationDiverged` that says why, raised here when
    ``on_divergence="raise"``.
    """
    check_choice("on_divergence", on_divergence, ON_DIVERGENCE)
    name = scenario.controller.name
    table = np.full((inp.n, N_METRICS), np.nan)
    status, t_stop, divergence = int(out.status), float("nan"), None
    if status == STATUS_OK:
        metrics_finalize(out.acc, inp.grid.dt, table)
        n_kept = out.rec.shape[0]
    else:
        t_stop = out.k_next * inp.grid.dt
        reason = out.reason or stop_reason(status, scenario.sim.state_bound)
        divergence = SimulationDiverged(
            name, t_stop, out.work[W_Q].copy(), out.work[W_DQ].copy(), reason
        )
        if on_divergence == "raise":
            raise divergence
        n_kept = min(out.rec.shape[0], (out.k_next - 1) // out.every + 1)
    traces = {sig: out.rec[:n_kept, j] for j, sig in enumerate(RECORDED)}
    return SimResult(
        scenario=scenario,
        t=np.arange(0, n_kept * out.every, out.every) * inp.grid.dt,  # t_k = k dt
        q=traces["q"],
        dq=traces["dq"],
        q_ref=traces["q_ref"],
        dq_ref=traces["dq_ref"],
        ddq_ref=traces["ddq_ref"],
        tau=traces["tau"],
        w=traces["w"],
        s=traces["s"] if HAS_SLIDING_VARIABLE[name] else None,
        d_hat=traces["d_hat"] if HAS_ESTIMATE[name] else None,
        d=traces["d"],
        loop_metrics=table_to_dict(table, HAS_ESTIMATE[name]),
        status=status,
        t_stop=t_stop,
        divergence=divergence,
    )

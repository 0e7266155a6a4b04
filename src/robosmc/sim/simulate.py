"""``simulate(scenario)``: one sampled-data closed-loop run (SPEC §4)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from robosmc._jit import kernel_codegen
from robosmc.config import Scenario
from robosmc.control.laws import HAS_ESTIMATE, HAS_SLIDING_VARIABLE, law_id
from robosmc.errors import SimulationDiverged
from robosmc.metrics import (
    ACC_WIDTH,
    N_METRICS,
    first_scored_index,
    metrics_finalize,
    table_to_dict,
)
from robosmc.references import REFERENCE_KINDS
from robosmc.rng import rng_state
from robosmc.robots.base import Array
from robosmc.robots.build import build_robots as _build_robots
from robosmc.sim.loop import (
    N_RECORDED,
    STATUS_BOUND,
    STATUS_OK,
    STATUS_REASONS,
    W_DQ,
    W_Q,
    advance,
    advance_jit,
    new_workspace,
)
from robosmc.sim.result import SimResult

Backend = Literal["jit", "python"]


def build_robots(scenario: Scenario) -> tuple[Any, Any]:
    """The true plant and the controller's nominal model of ``scenario``."""
    return _build_robots(scenario.robot)


@dataclass(frozen=True)
class KernelInputs:
    """The per-run constants of :func:`~robosmc.sim.loop.advance`, packed from a scenario."""

    robot_true: Array
    robot_nom: Array
    law: int
    P: Array
    ref_kind: int
    ref_offset: Array
    ref_terms: Array
    dist_terms: Array
    q0: Array
    dq0: Array
    dt: float
    n_steps: int
    control_every: int
    noise_std: Array
    seed: int
    tau_max: Array
    filter_alpha: float
    bound: float
    first_scored: int

    @property
    def n(self) -> int:
        return int(self.q0.shape[0])

    def head_args(self) -> tuple:
        """Arguments of ``advance`` before ``rng`` (every run-constant but the noise state)."""
        return (
            self.robot_true,
            self.robot_nom,
            self.law,
            self.P,
            self.ref_kind,
            self.ref_offset,
            self.ref_terms,
            self.dist_terms,
            self.q0,
            self.dq0,
            self.dt,
            self.n_steps,
            self.control_every,
            self.noise_std,
        )

    def tail_args(self) -> tuple:
        """Arguments of ``advance`` between ``rng`` and ``k_start``."""
        return (self.tau_max, self.filter_alpha, self.bound, self.first_scored)


def kernel_inputs(scenario: Scenario) -> KernelInputs:
    """Pack ``scenario`` into the arrays and scalars of :func:`~robosmc.sim.loop.advance`.

    The analytic arm enters as its packed parameter vector (what the compiled loop takes);
    a URDF robot as the robot object itself (what the Pinocchio driver takes).
    """
    true, nominal = build_robots(scenario)
    n = true.n
    packed = scenario.robot.kind == "two_link"
    sim = scenario.sim
    dist = np.array(scenario.disturbance.terms, dtype=float).reshape(n, -1, 3)
    dist[:, :, 0] *= scenario.disturbance.amplitude_scale
    dist[:, :, 1] *= scenario.disturbance.frequency_scale
    ref = scenario.reference
    tau_max = np.full(n, np.inf) if sim.tau_max is None else np.array(sim.tau_max, dtype=float)
    t_control = sim.dt * sim.control_every
    alpha = 0.0 if sim.tau_filter_tc is None else math.exp(-t_control / sim.tau_filter_tc)
    return KernelInputs(
        robot_true=true.packed.copy() if packed else true,
        robot_nom=nominal.packed.copy() if packed else nominal,
        law=law_id(scenario.controller.name),
        P=scenario.controller.gains.to_array(n),
        ref_kind=REFERENCE_KINDS[ref.kind],
        ref_offset=np.array(ref.offset, dtype=float),
        ref_terms=np.array(ref.terms, dtype=float).reshape(n, -1, 3),
        dist_terms=np.ascontiguousarray(dist),
        q0=np.array(scenario.initial.q0, dtype=float),
        dq0=np.array(scenario.initial.dq0, dtype=float),
        dt=float(sim.dt),
        n_steps=int(sim.n_steps),
        control_every=int(sim.control_every),
        noise_std=np.array([scenario.noise.q_std, scenario.noise.dq_std], dtype=float),
        seed=int(scenario.noise.seed),
        tau_max=tau_max,
        filter_alpha=alpha,
        bound=float(sim.state_bound),
        first_scored=first_scored_index(sim.dt),
    )


EMPTY_TABLE = np.zeros((0, 3, 1))
EMPTY_DIST_TABLE = np.zeros((0, 2, 1))


@dataclass(frozen=True)
class LoopOutput:
    """What one call of the loop over a whole run leaves behind."""

    status: int
    k_next: int
    rec: Array  # (N_RECORDED, R, n)
    acc: Array  # (n, ACC_WIDTH)
    work: Array  # (WORK_ROWS, n): the final (or offending) state in rows W_Q, W_DQ


def loop_args(
    inp: KernelInputs, *, record_every: int = 1, robots: tuple[Any, Any] | None = None
) -> tuple[tuple, tuple[Array, Array, Array]]:
    """The arguments of :func:`~robosmc.sim.loop.advance` for the whole horizon of ``inp``.

    Parameters
    ----------
    inp : KernelInputs
        The packed run.
    record_every : int
        Keep every ``record_every``-th sample (0: keep none, metrics only).
    robots : (robot_true, robot_nom), optional
        Replace the robots of ``inp`` (e.g. placeholders for a driver that serves the
        dynamics itself).

    Returns
    -------
    args : tuple
        Ready for ``advance(*args)``.
    buffers : (rec, acc, work)
        The record (N_RECORDED, R, n), the metric sums (n, ACC_WIDTH) and the state.
    """
    n, n_steps = inp.n, inp.n_steps
    n_rec = 0 if record_every == 0 else n_steps // record_every + 1
    rec = np.empty((N_RECORDED, n_rec, n))
    acc = np.zeros((n, ACC_WIDTH))
    work, aux, z = new_workspace(n)
    head = inp.head_args()
    if robots is not None:
        head = (*robots, *head[2:])
    args = (
        *head,
        rng_state(inp.seed),
        *inp.tail_args(),
        0,
        n_steps + 1,
        EMPTY_TABLE,
        EMPTY_DIST_TABLE,
        max(record_every, 1),
        rec,
        acc,
        work,
        aux,
        z,
    )
    return args, (rec, acc, work)


def run_loop(inp: KernelInputs, *, backend: Backend = "jit", record_every: int = 1) -> LoopOutput:
    """Run the loop over a whole horizon for packed inputs ``inp``.

    ``backend="python"`` also accepts robot objects with ``inverse_dynamics_into`` and
    ``forward_dynamics_into`` in place of the packed two-link parameters (any plant whose
    dynamics are not compiled, e.g. a URDF robot).
    """
    if backend not in ("jit", "python"):
        raise ValueError(f"backend must be 'jit' or 'python', got {backend!r}")
    args, (rec, acc, work) = loop_args(inp, record_every=record_every)
    if backend == "jit":
        with kernel_codegen():
            status, k_next = advance_jit(*args)
    else:
        status, k_next = advance(*args)
    return LoopOutput(int(status), int(k_next), rec, acc, work)


def simulate(scenario: Scenario, *, backend: Backend = "jit") -> SimResult:
    """Run ``scenario`` and return its immutable record.

    Parameters
    ----------
    scenario : Scenario
        The run (robot, law, reference, disturbance, noise, initial state, timing).
    backend : {"jit", "python"}
        ``"jit"`` runs the numba-compiled loop; ``"python"`` runs the very same loop source
        as plain Python (the readable reference path; ~100x slower).

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationDiverged
        If the state becomes non-finite or exceeds ``scenario.sim.state_bound``; the message
        names the controller, the time and the state.

    Examples
    --------
    >>> import robosmc
    >>> sc = robosmc.paper_scenario(controller="ctc").replace(**{"sim.t_final": 0.01})
    >>> res = robosmc.simulate(sc)
    >>> res.q.shape
    (101, 2)
    """
    if scenario.robot.kind != "two_link":
        from robosmc.sim.pinocchio_sim import simulate_robot

        return simulate_robot(scenario, backend="fast" if backend == "jit" else "python")
    inp = kernel_inputs(scenario)
    return result_from_loop(scenario, inp, run_loop(inp, backend=backend))


def result_from_loop(scenario: Scenario, inp: KernelInputs, out: LoopOutput) -> SimResult:
    """The :class:`SimResult` of a finished loop.

    Raises
    ------
    SimulationDiverged
        If the loop stopped early; names the controller, the time and the state.
    """
    name = scenario.controller.name
    if out.status != STATUS_OK:
        reason = STATUS_REASONS[out.status]
        if out.status == STATUS_BOUND:
            reason += f" = {scenario.sim.state_bound:g}"
        raise SimulationDiverged(name, out.k_next * inp.dt, out.work[W_Q], out.work[W_DQ], reason)
    table = np.zeros((inp.n, N_METRICS))
    metrics_finalize(out.acc, inp.dt, table)
    q, dq, q_ref, dq_ref, ddq_ref, tau, w, s, d_hat, d = out.rec
    return SimResult(
        scenario=scenario,
        t=np.arange(inp.n_steps + 1) * inp.dt,
        q=q,
        dq=dq,
        q_ref=q_ref,
        dq_ref=dq_ref,
        ddq_ref=ddq_ref,
        tau=tau,
        w=w,
        s=s if HAS_SLIDING_VARIABLE[name] else None,
        d_hat=d_hat if HAS_ESTIMATE[name] else None,
        d=d,
        loop_metrics=table_to_dict(table, HAS_ESTIMATE[name]),
    )

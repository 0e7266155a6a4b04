"""``simulate(scenario)``: one sampled-data closed-loop run (SPEC §4)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from robosmc.config import Scenario
from robosmc.control.laws import HAS_ESTIMATE, HAS_SLIDING_VARIABLE, law_id
from robosmc.disturbances import measurement_noise
from robosmc.errors import SimulationDiverged
from robosmc.references import REFERENCE_KINDS
from robosmc.robots.base import Array
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams
from robosmc.sim.loop import (
    STATUS_NONFINITE,
    STATUS_OK,
    new_workspace,
    sampled_data_loop,
    sampled_data_loop_jit,
)
from robosmc.sim.result import SimResult

Backend = Literal["jit", "python"]
N_RECORDS = 10


def build_robots(scenario: Scenario) -> tuple[TwoLinkArm, TwoLinkArm]:
    """The true plant and the controller's nominal model of ``scenario``."""
    r = scenario.robot
    true = TwoLinkParams(l1=r.l1, l2=r.l2, m1=r.m1, m2=r.m2, J1=r.J1, J2=r.J2, g=r.g)
    nominal = TwoLinkParams(
        l1=r.l1, l2=r.l2, m1=r.m1_nominal, m2=r.m2_nominal, J1=r.J1, J2=r.J2, g=r.g
    )
    return TwoLinkArm(true, r.model), TwoLinkArm(nominal, r.model)


@dataclass(frozen=True)
class KernelInputs:
    """Everything the loop takes besides the record and scratch buffers, packed."""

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
    noise: Array
    tau_max: Array
    filter_alpha: float
    bound: float

    def as_args(self) -> tuple:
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
            self.noise,
            self.tau_max,
            self.filter_alpha,
            self.bound,
        )


def kernel_inputs(scenario: Scenario) -> KernelInputs:
    """Pack ``scenario`` into the arrays and scalars of :func:`sampled_data_loop`."""
    true, nominal = build_robots(scenario)
    n = true.n
    sim = scenario.sim
    dist = np.array(scenario.disturbance.terms, dtype=float).reshape(n, -1, 3)
    dist[:, :, 0] *= scenario.disturbance.amplitude_scale
    dist[:, :, 1] *= scenario.disturbance.frequency_scale
    ref = scenario.reference
    n_control = sim.n_steps // sim.control_every + 1
    noise = measurement_noise(
        n_control, n, scenario.noise.q_std, scenario.noise.dq_std, scenario.noise.seed
    )
    tau_max = np.full(n, np.inf) if sim.tau_max is None else np.array(sim.tau_max, dtype=float)
    t_control = sim.dt * sim.control_every
    alpha = 0.0 if sim.tau_filter_tc is None else math.exp(-t_control / sim.tau_filter_tc)
    return KernelInputs(
        robot_true=true.packed.copy(),
        robot_nom=nominal.packed.copy(),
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
        noise=noise,
        tau_max=tau_max,
        filter_alpha=alpha,
        bound=float(sim.state_bound),
    )


def simulate(scenario: Scenario, *, backend: Backend = "jit") -> SimResult:
    """Run ``scenario`` and return its immutable record.

    Parameters
    ----------
    scenario : Scenario
        The run (robot, law, reference, disturbance, noise, initial state, timing).
    backend : {"jit", "python"}
        ``"jit"`` runs the numba-compiled loop; ``"python"`` runs the very same loop source
        as plain Python (the readable reference path; ~300x slower).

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
    if backend not in ("jit", "python"):
        raise ValueError(f"backend must be 'jit' or 'python', got {backend!r}")
    inputs = kernel_inputs(scenario)
    n, n_steps = inputs.q0.shape[0], inputs.n_steps
    records = [np.zeros((n_steps + 1, n)) for _ in range(N_RECORDS)]
    loop = sampled_data_loop_jit if backend == "jit" else sampled_data_loop
    status, k_last = loop(*inputs.as_args(), *records, *new_workspace(n))
    q, dq, q_ref, dq_ref, ddq_ref, tau, w, s, d_hat, d = records
    name = scenario.controller.name
    if status != STATUS_OK:
        reason = (
            "state became non-finite"
            if status == STATUS_NONFINITE
            else f"|q| or |dq| exceeded state_bound = {scenario.sim.state_bound:g}"
        )
        raise SimulationDiverged(name, k_last * inputs.dt, q[k_last], dq[k_last], reason)
    return SimResult(
        scenario=scenario,
        t=np.arange(n_steps + 1) * inputs.dt,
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
    )

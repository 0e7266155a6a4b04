"""The sampled-data loop with MuJoCo as the plant (docs/model.md §4; ``docs/robots.md``).

The control side is :class:`robosmc.Controller`, the same object a user's own MuJoCo code
steps (``examples/mujoco_panda.py``): the reference, the law, the nominal inverse dynamics,
the torque filter and limit. The plant side is MuJoCo. The time grid and the hold are the
loop's (:mod:`robosmc.sim.loop`):

* ``t_k = k dt``, ``k = 0 … N``; the controller runs at every ``control_every``-th sample,
  the first at ``t = 0`` (``Controller.reset`` then ``Controller.step`` on the initial
  state);
* the torque is held over the sample (zero-order hold); MuJoCo's step is ``dt``
  (``opt.timestep``) and the integrator is the scenario's ``robot.integrator`` (``"model"``:
  the file's own; the cross-checks use ``"RK4"``);
* per sample: ``qfrc_applied = tau + tau_ext(t_k)``, ``mj_forward`` (its ``qacc`` is the true
  acceleration at ``t_k`` that defines ``d = ddq - ddq_ref - w``, as RK4's first stage does in
  the loop), then the integrator's half of ``mj_step`` (``mj_RungeKutta``, ``mj_Euler`` or
  ``mj_implicit``: together the very computation ``mj_step`` makes, without its automatic
  reset of a bad state, which the loop reports as a divergence instead); the metrics'
  running sums (:func:`robosmc.metrics.metrics_update`) and the record every
  ``record_every`` samples, by one compiled kernel per sample.

The external torque is held too
-------------------------------
``qfrc_applied`` is constant over a MuJoCo step, so ``tau_ext`` is held at its value at
``t_k``, where the loop's RK4 evaluates it at the stage times ``t_k``, ``t_k + dt/2`` and
``t_k+1``. The held signal is ``tau_ext(t) - (t - t_k) tau_ext'(t_k) + O(dt²)`` on the step:
on average a delay of ``dt/2``, so the difference between the two plants is first order
in ``dt``: a torque error ``(dt/2) |tau_ext'|`` (``tests/test_mujoco.py`` bounds its effect on
the paper's run).

What MuJoCo adds and the loop has not: the model's joint damping, ``frictionloss``, limits
and contacts (switched off by ``robot.disable``). What the loop has and this path does not
(yet): measurement noise and the hardware sections (``[friction]``, ``[sensing]``,
``[actuation]``); a scenario that sets them is refused, naming the field.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from robosmc._jit import compile_kernel
from robosmc.config import Scenario
from robosmc.controller import Controller, _entry_point
from robosmc.disturbances import sinusoid_sum_into
from robosmc.errors import ConfigError
from robosmc.metrics import ACC_WIDTH, metrics_update
from robosmc.robots.mujoco_robot import INTEGRATORS, MujocoModel, mujoco_module
from robosmc.sim.drive import (
    ON_DIVERGENCE,
    LoopOutput,
    OnDivergence,
    check_choice,
    result_from_loop,
)
from robosmc.sim.kernel_io import pack
from robosmc.sim.loop import (
    N_RECORDED,
    R_D,
    R_D_HAT,
    R_DDQ_REF,
    R_DQ,
    R_DQ_REF,
    R_Q,
    R_Q_REF,
    R_S,
    R_TAU,
    R_W,
    STATUS_OK,
    W_DQ,
    W_Q,
    WORK_ROWS,
    check_state,
)
from robosmc.sim.result import SimResult

# Rows of the sample kernel's vectors (size n each).
V_TAU_EXT, V_E, V_EST = range(3)
N_VECTORS = 3


@dataclass
class MujocoTimings:
    """Where the time of one MuJoCo run went (filled when ``timings=`` is given)."""

    loop_s: float = 0.0  # [s] the whole loop, MuJoCo calls included
    mujoco_s: float = 0.0  # [s] inside mj_forward and the integrator (perf_counter)
    n_steps: int = 0  # samples integrated

    @property
    def ratio(self) -> float:
        """Whole loop over MuJoCo calls (1 = no overhead at all)."""
        return self.loop_s / self.mujoco_s if self.mujoco_s > 0 else math.inf


def mujoco_sample(
    k, qpos, qvel, qacc, ctrl, vec, dist_terms, dt, scored, grid, bound, acc, rec, every
):
    """Book sample ``k`` after ``mj_forward``: the state check, metrics, record, the next
    external torque.

    Parameters
    ----------
    k : int
        The sample index (``t_k = k dt``).
    qpos, qvel, qacc : array (n,)
        MuJoCo's state at ``t_k`` and its acceleration there (after ``mj_forward``).
    ctrl : tuple of 7 arrays (n,)
        The controller's latest step (read-only views): the held torque, q_ref, dq_ref,
        ddq_ref, w, s and d_hat (zeros for a law without s or d_hat).
    vec : array (N_VECTORS, n)
        ``V_TAU_EXT`` receives ``tau_ext(t_k+1)``; the rest is scratch.
    dist_terms : array (n, K, 3)
        The external torque's sinusoids (:mod:`robosmc.disturbances`).
    dt : float
        The sample time [s].
    scored, grid : what :func:`~robosmc.metrics.metrics_update` takes: the estimate error
        counts at this sample; the loop's time grid.
    bound : float
        The divergence bound on |q| and |dq|.
    acc : array (n, ACC_WIDTH)
        The metrics' running sums.
    rec, every : array (R, N_RECORDED, n), int
        The record, one row every ``every`` samples (R = 0: none).

    Returns
    -------
    int
        ``STATUS_OK``, or why the state at ``t_k`` (k > 0) ends the run: then nothing is
        booked, as the loop stops after the step that left it.
    """
    tau, q_ref, dq_ref, ddq_ref, w, s, d_hat = ctrl
    if k > 0:
        status = check_state(qpos, qvel, bound)
        if status != STATUS_OK:
            return status
    n = qpos.shape[0]
    e = vec[V_E]
    est = vec[V_EST]
    for i in range(n):
        e[i] = qpos[i] - q_ref[i]
        est[i] = d_hat[i] - (qacc[i] - ddq_ref[i] - w[i])
    metrics_update(acc, k, e, tau, est, scored, grid)
    if rec.shape[0] > 0 and k % every == 0:
        r = k // every
        for i in range(n):
            rec[r, R_Q, i] = qpos[i]
            rec[r, R_DQ, i] = qvel[i]
            rec[r, R_Q_REF, i] = q_ref[i]
            rec[r, R_DQ_REF, i] = dq_ref[i]
            rec[r, R_DDQ_REF, i] = ddq_ref[i]
            rec[r, R_TAU, i] = tau[i]
            rec[r, R_W, i] = w[i]
            rec[r, R_S, i] = s[i]
            rec[r, R_D_HAT, i] = d_hat[i]
            rec[r, R_D, i] = qacc[i] - ddq_ref[i] - w[i]
    sinusoid_sum_into(dist_terms, (k + 1) * dt, vec[V_TAU_EXT])
    return STATUS_OK


mujoco_sample_jit = compile_kernel(mujoco_sample)


def check_mujoco_scenario(scenario: Scenario) -> None:
    """Refuse what the MuJoCo loop does not simulate (yet), naming the field.

    Raises
    ------
    ConfigError
        For measurement noise, or a hardware section (``friction``, ``sensing``,
        ``actuation``) that differs from its default.
    """
    for field in ("q_std", "dq_std"):
        if getattr(scenario.noise, field) != 0.0:
            raise ConfigError(
                f"noise.{field}", "measurement noise is not simulated with a MuJoCo plant"
            )
    for section in ("friction", "sensing", "actuation"):
        value = getattr(scenario, section, None)
        if value is not None and value != type(value)():
            raise ConfigError(
                section,
                f"[{section}] is not simulated with a MuJoCo plant (MuJoCo's own joint "
                "damping and frictionloss are)",
            )


def _integrator(mujoco: Any, model: Any) -> Any:
    """The integrator half of ``mj_step`` for ``model`` (after ``mj_forward``)."""
    kind = int(model.opt.integrator)
    if kind == int(mujoco.mjtIntegrator.mjINT_RK4):
        rk = mujoco.mj_RungeKutta
        return lambda m, d: rk(m, d, 4)
    if kind == int(mujoco.mjtIntegrator.mjINT_EULER):
        return mujoco.mj_Euler
    implicit = (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    if kind in (int(i) for i in implicit):
        return mujoco.mj_implicit
    return mujoco.mj_step  # any other integrator: the whole step (its forward again)


def plant_for_run(plant: MujocoModel, scenario: Scenario) -> MujocoModel:
    """A copy of ``plant`` with the run's step ``dt`` and the scenario's integrator."""
    choice = getattr(scenario.robot, "integrator", "model")
    integrator = None if choice == "model" else choice
    if integrator is not None and integrator not in INTEGRATORS:
        raise ConfigError("robot.integrator", f"unknown integrator {integrator!r}")
    return plant.copy_with(integrator=integrator, timestep=scenario.sim.dt)


def run_loop_mujoco(
    scenario: Scenario,
    plant: MujocoModel,
    controller: Controller,
    *,
    record_every: int = 1,
    timings: MujocoTimings | None = None,
) -> LoopOutput:
    """Run ``scenario`` over its whole horizon with a MuJoCo plant and ``controller``.

    Parameters
    ----------
    scenario : Scenario
        The run: initial state, disturbance, time grid, divergence bound.
    plant : MujocoModel
        The plant; a copy with the run's step and integrator is advanced
        (:func:`plant_for_run`).
    controller : Controller
        The control side, of the same scenario; it is reset at ``t = 0``.
    record_every : int
        Keep every ``record_every``-th sample (0: keep none, metrics only).
    timings : MujocoTimings, optional
        If given, filled with the loop's wall time and the time inside MuJoCo.
    """
    mujoco = mujoco_module()
    check_mujoco_scenario(scenario)
    inp = pack(scenario, robots=(plant, controller.nominal))
    run = plant_for_run(plant, scenario)
    m, d = run.model, run.data
    n, dt, n_steps = inp.n, inp.grid.dt, inp.grid.n_steps
    control_every, first_scored = inp.grid.control_every, inp.grid.first_scored
    if controller.n != n:
        raise ValueError(f"controller has n = {controller.n} joints, the plant has {n}")
    mujoco.mj_resetData(m, d)
    qpos, qvel, qacc, qfrc = d.qpos, d.qvel, d.qacc, d.qfrc_applied
    qpos[:] = inp.plant.q0
    qvel[:] = inp.plant.dq0
    d.time = 0.0

    vec = np.zeros((N_VECTORS, n))
    acc = np.zeros((n, ACC_WIDTH))
    n_rec = n_steps // record_every + 1 if record_every else 0
    rec = np.zeros((n_rec, N_RECORDED, n))
    every = max(record_every, 1)
    work = np.zeros((WORK_ROWS, n))
    dist = inp.signals.dist_terms
    sinusoid_sum_into(dist, 0.0, vec[V_TAU_EXT])
    tau_ext = vec[V_TAU_EXT]

    # In place of a missing s or d_hat: zeros typed as the controller's read-only, strided
    # views of them, so that every law shares one compiled sample kernel.
    zero = np.zeros((n, 2))[:, 0]
    zero.flags.writeable = False
    s_view = controller.s if controller.s is not None else zero
    d_hat = controller.d_hat if controller.d_hat is not None else zero
    grid = inp.grid
    bound = inp.plant.bound
    step_ctrl = controller.step
    forward = mujoco.mj_forward
    integrate = _integrator(mujoco, m)
    add = np.add
    perf = time.perf_counter
    t_mj = 0.0

    controller.reset(0.0, inp.plant.q0, inp.plant.dq0)
    tau = controller.tau
    ctrl = (tau, controller.q_ref, controller.dq_ref, controller.ddq_ref, controller.w)
    ctrl += (s_view, d_hat)
    args = (0, qpos, qvel, qacc, ctrl, vec, dist, dt, False, grid, bound, acc, rec, every)
    mujoco_sample_jit(*args)  # compile (or load) once, then skip numba's type dispatch
    acc[:] = 0.0  # what that call booked is undone: the sums, and tau_ext back at t = 0
    sinusoid_sum_into(dist, 0.0, tau_ext)
    sample = _entry_point(mujoco_sample_jit, args)
    tic = perf()

    status, k_next = STATUS_OK, n_steps + 1
    phase = 0
    for k in range(n_steps + 1):
        if phase == 0:
            step_ctrl(k * dt, qpos, qvel)
        phase += 1
        if phase == control_every:
            phase = 0
        add(tau, tau_ext, out=qfrc)
        if timings is None:
            forward(m, d)
        else:
            t0 = perf()
            forward(m, d)
            t_mj += perf() - t0
        status = sample(
            k,
            qpos,
            qvel,
            qacc,
            ctrl,
            vec,
            dist,
            dt,
            k >= first_scored,
            grid,
            bound,
            acc,
            rec,
            every,
        )
        if status != STATUS_OK:
            k_next = k
            break
        if k == n_steps:
            break
        if timings is None:
            integrate(m, d)
        else:
            t0 = perf()
            integrate(m, d)
            t_mj += perf() - t0
    if timings is not None:
        timings.loop_s += perf() - tic
        timings.mujoco_s += t_mj
        timings.n_steps += min(k_next, n_steps)
    work[W_Q] = qpos
    work[W_DQ] = qvel
    return LoopOutput(int(status), int(k_next), rec, acc, work, every)


def simulate_mujoco(
    scenario: Scenario,
    plant: MujocoModel | None = None,
    nominal: Any = None,
    *,
    record_every: int = 1,
    on_divergence: OnDivergence = "return",
    timings: MujocoTimings | None = None,
) -> SimResult:
    """Run ``scenario`` with a MuJoCo plant and return its record.

    :func:`robosmc.simulate` calls this for ``robot.kind = "mujoco"``; call it directly to
    pass models built elsewhere.

    Parameters
    ----------
    scenario : Scenario
        Law, reference, disturbance, initial state and timing, all of size n.
    plant : MujocoModel, optional
        The plant. Default: built from ``scenario.robot``.
    nominal : robot, optional
        The controller's model. Default: the scenario's
        (:func:`~robosmc.robots.mujoco_robot.build_mujoco_robots`).
    record_every : int
        Keep every ``record_every``-th sample (0: metrics only).
    on_divergence : {"return", "raise"}
        A run that stops early: a value on the result, or raised.
    timings : MujocoTimings, optional
        Filled with the loop's and MuJoCo's time.
    """
    from robosmc.robots.build import build_robots

    check_choice("on_divergence", on_divergence, ON_DIVERGENCE)
    check_mujoco_scenario(scenario)
    if plant is None or nominal is None:
        built_plant, built_nominal = build_robots(scenario.robot)
        plant = built_plant if plant is None else plant
        nominal = built_nominal if nominal is None else nominal
    controller = Controller(scenario, nominal=nominal)
    inp = pack(scenario, robots=(plant, nominal))
    out = run_loop_mujoco(scenario, plant, controller, record_every=record_every, timings=timings)
    return result_from_loop(scenario, inp, out, on_divergence=on_divergence)

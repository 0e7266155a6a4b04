"""The sampled-data loop with MuJoCo as the plant (docs/model.md §4; ``docs/robots.md``).

The control side is the controller's control sample (:mod:`robosmc.sim.control_step`),
the one :class:`robosmc.Controller` runs for a user's own MuJoCo code
(``examples/mujoco_panda.py``): the reference, the law, the nominal inverse dynamics, the
torque filter and limit. The plant side is MuJoCo. The time grid and the hold are the
loop's (:mod:`robosmc.sim.loop`):

* ``t_k = k dt``, ``k = 0 … N``; the controller runs at every ``control_every``-th sample,
  the first at ``t = 0`` (``ControlStep.reset`` then ``ControlStep.step`` on the initial
  state, as ``Controller.reset`` and ``Controller.step`` run them);
* the torque is held over the sample (zero-order hold); MuJoCo's step is ``dt``
  (``opt.timestep``) and the integrator is the scenario's ``robot.integrator`` (``"model"``:
  the file's own; the cross-checks use ``"RK4"``);
* the hardware stages of every other plant (docs/model.md §7, ``docs/hardware.md``), split
  at the controller as :func:`robosmc.sim.control_step.split_stages` splits them: at a control
  sample the sensor's stages (measurement noise, encoder, measurement delay:
  :func:`robosmc.sim.stages.measure`) turn MuJoCo's ``qpos``, ``qvel`` into what the
  controller sees, and the actuator's (transport delay, motor lag, rate limit, saturation:
  :func:`robosmc.sim.stages.actuate`) its torque into the one applied; the joint friction
  ``[friction]`` (:func:`robosmc.sim.stages.friction_sub`) is subtracted at ``dq(t_k)`` and
  held over the sample, as the external torque is (below);
* per sample: ``qfrc_applied = tau + tau_ext(t_k) - tau_f(dq_k)``, ``mj_forward`` (its
  ``qacc`` is the true acceleration at ``t_k`` that defines ``d = ddq - ddq_ref - w``, as
  RK4's first stage does in the loop), then the integrator's half of ``mj_step``
  (``mj_RungeKutta``, ``mj_Euler`` or ``mj_implicit``: together the very computation
  ``mj_step`` makes, without its automatic reset of a bad state, which the loop reports as
  a divergence instead); the metrics' running sums (:func:`robosmc.metrics.metrics_update`)
  and the record every ``record_every`` samples (:func:`mujoco_sample`), against the
  reference at ``t_k`` (between control samples evaluated again, as the loop does).

Two drivers of one loop
-----------------------
The compiled loop (:func:`mujoco_run`, the default) runs those statements in one numba
kernel that calls MuJoCo's C functions itself, by address: ``libmujoco`` from the
``mujoco`` package's folder (:func:`mujoco_functions`), the ``mjModel``/``mjData`` structs
at ``MjModel._address``/``MjData._address``, the state through the bindings' own views of
``qpos``, ``qvel``, ``qacc``, ``qfrc_applied``. The controller's part is its two kernels
(:func:`~robosmc.sim.control_step.controller_sample`,
:func:`~robosmc.sim.control_step.controller_torque`), the very compiled versions
``Controller.step`` calls, on the buffers of a
:class:`~robosmc.sim.control_step.ControlStep`. The nominal inverse dynamics run inside the
kernel where they are compiled code (the analytic arm; ``mj_inverse`` on the nominal copy
of an MJCF alone); Pinocchio's ``rnea`` (or any Python robot) is called back from the
kernel, once per control sample, as ``ControlStep.step`` calls it between the kernels: a
``functools.partial`` of it on the controller's buffers, called through the CPython API
with the GIL taken around the call (:func:`py_call`), as a C extension calls a Python
callback.
The loop driven from Python (``compiled=False``) makes the same calls one by one: one
``ControlStep.step`` per control sample (what ``Controller.step`` runs once it has checked
its arguments), ``mj_forward`` and the integrator through the
bindings, :func:`mujoco_sample` (and, where a scenario sets them, the stages'
:func:`plant_measure` and :func:`plant_torque`, compiled); it is the shape of a user's own
MuJoCo loop. The two give the same numbers bit for bit (``tests/test_mujoco.py``,
``tests/test_mujoco_loop.py``).

A state that is not finite stops both as a divergence (the Python loop learns it from
``ControlStep.step``'s refusal), its reason followed by the warnings MuJoCo counted during
the run, if any. So does an engine error of MuJoCo (``mju_error``: its stack out of memory,
for a model whose ``<size memory>`` is too small for its contacts): a divergence
(``STATUS_ENGINE``) whose reason is MuJoCo's message, at the sample whose call failed. The
Python loop catches the bindings' ``mujoco.FatalError``; the compiled loop makes each MuJoCo
call through a trampoline that catches the error (:mod:`robosmc.sim.mujoco_guard`), where
MuJoCo's default handler would end the process.

The external torque is held too
-------------------------------
``qfrc_applied`` is constant over a MuJoCo step, so ``tau_ext`` is held at its value at
``t_k``, where the loop's RK4 evaluates it at the stage times ``t_k``, ``t_k + dt/2`` and
``t_k+1``. The held signal is ``tau_ext(t) - (t - t_k) tau_ext'(t_k) + O(dt²)`` on the step:
on average a delay of ``dt/2``, so the difference between the two plants is first order
in ``dt``: a torque error ``(dt/2) |tau_ext'|`` (``tests/test_mujoco.py`` bounds its effect on
the paper's run).

Friction is held the same way: where the loop's RK4 evaluates it at each stage's velocity,
the MuJoCo loop subtracts ``tau_f(dq_k)`` over the whole step, a difference of first order
in dt as well. What MuJoCo adds and the loop has not: the model's joint damping,
``frictionloss``, limits and contacts (switched off by ``robot.disable``).

Joints by name
--------------
The plant's joints are the scenario's, in the plant's order. A nominal model that names its
joints (``joint_names``: Pinocchio's, MuJoCo's) must name the same ones: in another order
they are mapped by name (:class:`ReorderedNominal`), other names are refused, naming both
lists (:func:`match_nominal`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import llvmlite.ir as llvmir
import numpy as np
from numba import typeof, types
from numba.core import cgutils
from numba.extending import intrinsic

from robosmc._jit import compile_kernel, jitable, kernel_codegen
from robosmc.config import Scenario
from robosmc.control.laws import law_kernel
from robosmc.disturbances import sinusoid_sum_into
from robosmc.errors import ConfigError
from robosmc.metrics import ACC_WIDTH, is_control_sample, metrics_update
from robosmc.references import reference_into
from robosmc.rng import rng_state
from robosmc.robots.mujoco_robot import INTEGRATORS, MujocoModel, mujoco_module
from robosmc.sim import mujoco_guard
from robosmc.sim.control_step import (
    C_DDQ_CMD,
    C_DDQ_REF,
    C_DQ_REF,
    C_DQM,
    C_Q_REF,
    C_QM,
    C_TAU,
    C_W,
    MODE_LAW,
    MODE_STEP,
    ControlStep,
    controller_sample_jit,
    controller_torque_jit,
    entry_point,
    state_views,
)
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
    STATUS_ENGINE,
    STATUS_OK,
    W_DQ,
    W_Q,
    WORK_ROWS,
    check_state,
    stop_reason,
)
from robosmc.sim.result import SimResult
from robosmc.sim.stages import (
    ACTUATOR_ROWS,
    SENSOR_ROWS,
    actuate,
    friction_sub,
    measure,
)

# Rows of the sample kernel's vectors (size n each).
V_TAU_EXT, V_E, V_EST, V_Q_REF, V_DQ_REF, V_DDQ_REF = range(6)
N_VECTORS = 6
# Rows of the hardware stages' buffer ``hw`` (HW_ROWS, n): what the sensor gives the
# controller, the torque applied to the plant, then the sensor's and the actuator's state.
H_QM, H_DQM, H_TAU = range(3)
H_SENSOR = 3
H_ACTUATOR = H_SENSOR + SENSOR_ROWS
HW_ROWS = H_ACTUATOR + ACTUATOR_ROWS


@dataclass
class MujocoTimings:
    """Where the time of one MuJoCo run went (filled when ``timings=`` is given).

    With ``clock`` (the default) a clock is read around each MuJoCo call: from Python
    (``time.perf_counter``) in the Python-driven loop, ``clock_gettime`` in the compiled
    one; without it only the loop's wall time is taken, the loop running as untimed.
    """

    loop_s: float = 0.0  # [s] the whole loop, MuJoCo calls included
    mujoco_s: float = 0.0  # [s] inside mj_forward and the integrator (with clock)
    n_steps: int = 0  # samples integrated
    clock: bool = True  # time each MuJoCo call

    @property
    def ratio(self) -> float:
        """Whole loop over MuJoCo calls (1 = no overhead at all)."""
        return self.loop_s / self.mujoco_s if self.mujoco_s > 0 else math.inf


@jitable
def mujoco_sample(
    k, qpos, qvel, qacc, ctrl, ref, vec, dist_terms, dt, scored, grid, bound, acc, rec, every
):
    """Book sample ``k`` after ``mj_forward``: the state check, the reference at ``t_k``,
    metrics, record, the next external torque.

    Parameters
    ----------
    k : int
        The sample index (``t_k = k dt``).
    qpos, qvel, qacc : array (n,)
        MuJoCo's state at ``t_k`` and its acceleration there (after ``mj_forward``).
    ctrl : tuple of 7 arrays (n,)
        The torque applied over the sample and the controller's latest step (read-only
        views): q_ref, dq_ref, ddq_ref, w, s and d_hat (zeros for a law without s or
        d_hat).
    ref : tuple
        The reference (``ref_kind``, ``ref_offset``, ``ref_terms``: :mod:`robosmc.references`):
        the loop records and scores it at every sample, so between control samples (where
        the controller's is that of its latest step) it is evaluated at ``t_k`` into
        ``vec[V_Q_REF:]``; at a control sample the controller's is that of ``t_k``.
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
    tau, q_ref_c, dq_ref_c, ddq_ref_c, w, s, d_hat = ctrl
    ref_kind, ref_offset, ref_terms = ref
    if k > 0:
        status = check_state(qpos, qvel, bound)
        if status != STATUS_OK:
            return status
    n = qpos.shape[0]
    q_ref = vec[V_Q_REF]
    dq_ref = vec[V_DQ_REF]
    ddq_ref = vec[V_DDQ_REF]
    at_control = is_control_sample(k, grid)
    if at_control:
        for i in range(n):
            q_ref[i] = q_ref_c[i]
            dq_ref[i] = dq_ref_c[i]
            ddq_ref[i] = ddq_ref_c[i]
    else:
        reference_into(ref_kind, ref_offset, ref_terms, k * dt, q_ref, dq_ref, ddq_ref)
    e = vec[V_E]
    est = vec[V_EST]
    for i in range(n):
        e[i] = qpos[i] - q_ref[i]
        est[i] = d_hat[i] - (qacc[i] - ddq_ref[i] - w[i])
    metrics_update(acc, k, e, tau, est, scored, k == 0, at_control, grid)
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


@jitable
def plant_measure(sensor, first, t_control, qpos, qvel, rng, hw):
    """The sensor's stages at a control sample: MuJoCo's ``qpos``, ``qvel`` as the
    controller sees them, into ``hw[H_QM]``, ``hw[H_DQM]``.

    :func:`robosmc.sim.stages.measure` with the sensor's part of the scenario's sensing
    (:attr:`robosmc.sim.control_step.StageSplit.sensor`: noise drawn from ``rng``, the encoder,
    the measurement delay; the dq estimator is the controller's), its state in
    ``hw[H_SENSOR:H_ACTUATOR]``; ``first``: the first control sample (t = 0).
    """
    sens = hw[H_SENSOR:H_ACTUATOR]
    measure(sensor, first, t_control, qpos, qvel, rng, sens, hw[H_QM], hw[H_DQM])


@jitable
def plant_torque(
    actuator, control, first, act_on, tau_cmd, hw, tau_ext, friction, fric, qvel, qfrc
):
    """What MuJoCo is driven by over the sample: ``qfrc_applied``.

    At a control sample (``control``) the actuator's stages turn the controller's torque
    ``tau_cmd`` into the applied one ``hw[H_TAU]`` (:func:`robosmc.sim.stages.actuate` with
    :attr:`robosmc.sim.control_step.StageSplit.actuator`: transport delay, motor lag, rate limit,
    saturation, its state in ``hw[H_ACTUATOR:]``; ``act_on`` False: none of them acts, the
    torque is the controller's); between control samples the applied torque is held. Then
    ``qfrc = tau + tau_ext - tau_f(qvel)``, the friction (``fric``: on) at the sample's
    velocity (docs/model.md §7).
    """
    tau = hw[H_TAU]
    n = tau.shape[0]
    if control:
        if act_on:
            actuate(actuator, first, tau_cmd, hw[H_ACTUATOR:HW_ROWS], tau)
        else:
            for i in range(n):
                tau[i] = tau_cmd[i]
    for i in range(n):
        qfrc[i] = tau[i] + tau_ext[i]
    if fric:
        friction_sub(friction, qvel, qfrc)


plant_measure_jit = compile_kernel(plant_measure)
plant_torque_jit = compile_kernel(plant_torque)


# --------------------------------------------------------------------------- the compiled loop
#
# MuJoCo's C functions, called from compiled code by address: ``fn(m, d)`` with the
# addresses of the ``mjModel`` and ``mjData`` structs (``MjModel._address``), through the
# trampolines of robosmc.sim.mujoco_guard that catch MuJoCo's engine errors. The addresses
# are arguments, not constants, so that the kernel stays in numba's on-disk cache.


@intrinsic
def mj_call(typingctx, guard, fn, m, d):
    """``guard(fn, m, d)``: the MuJoCo function at address ``fn`` (``void f(const mjModel*,
    mjData*)``: ``mj_forward``, ``mj_Euler``, ``mj_implicit``, ``mj_step``, ``mj_inverse``)
    on the structs at addresses ``m`` and ``d``, through the trampoline at ``guard``
    (:data:`robosmc.sim.mujoco_guard.GUARD_IR`): 0, or 1 where MuJoCo raised an engine
    error (compiled kernels only)."""
    if not all(isinstance(t, types.Integer) for t in (guard, fn, m, d)):
        return None

    def codegen(context, builder, signature, args):
        ptr = llvmir.IntType(8).as_pointer()
        i64 = llvmir.IntType(64)
        fnty = llvmir.FunctionType(i64, [ptr, ptr, ptr])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        pointers = [builder.inttoptr(a, ptr) for a in args[1:]]
        return builder.call(f, pointers)

    return types.int64(guard, fn, m, d), codegen


@intrinsic
def mj_call_int(typingctx, guard, fn, m, d, count):
    """``guard(fn, m, d, count)``, :func:`mj_call` with an ``int`` last argument
    (``mj_RungeKutta(m, d, 4)``): 0, or 1 after an engine error."""
    if not all(isinstance(t, types.Integer) for t in (guard, fn, m, d, count)):
        return None

    def codegen(context, builder, signature, args):
        ptr = llvmir.IntType(8).as_pointer()
        i32, i64 = llvmir.IntType(32), llvmir.IntType(64)
        fnty = llvmir.FunctionType(i64, [ptr, ptr, ptr, i32])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        pointers = [builder.inttoptr(a, ptr) for a in args[1:4]]
        return builder.call(f, [*pointers, builder.trunc(args[4], i32)])

    return types.int64(guard, fn, m, d, count), codegen


@intrinsic
def clock_ns(typingctx, fn, clock_id):
    """``clock_gettime(clock_id, &ts)`` through its address ``fn``, in integer nanoseconds."""
    if not all(isinstance(t, types.Integer) for t in (fn, clock_id)):
        return None

    def codegen(context, builder, signature, args):
        i64, i32 = llvmir.IntType(64), llvmir.IntType(32)
        spec = llvmir.LiteralStructType([i64, i64])  # struct timespec on LP64
        fnty = llvmir.FunctionType(i32, [i32, spec.as_pointer()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        ts = cgutils.alloca_once(builder, spec, zfill=True)
        builder.call(f, [builder.trunc(args[1], i32), ts])
        zero = i32(0)
        sec = builder.load(builder.gep(ts, [zero, i32(0)]))
        nsec = builder.load(builder.gep(ts, [zero, i32(1)]))
        return builder.add(builder.mul(sec, i64(1_000_000_000)), nsec)

    return types.int64(fn, clock_id), codegen


@intrinsic
def py_call(typingctx, api, obj):
    """Call the Python object at address ``obj`` without arguments, the GIL taken around
    the call; 1 if it returned, 0 if it raised (the exception then cleared).

    ``api`` is an int64 array of the addresses of ``PyGILState_Ensure``,
    ``PyObject_CallNoArgs``, ``Py_DecRef``, ``PyErr_Clear`` and ``PyGILState_Release``
    (:func:`python_api`), in that order. The kernels run without the GIL (``nogil``), so
    it is taken as a C extension's callback takes it. Compiled kernels only.
    """
    if not (isinstance(api, types.Array) and isinstance(obj, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        i8p, i32, i64 = llvmir.IntType(8).as_pointer(), llvmir.IntType(32), llvmir.IntType(64)
        table = context.make_array(signature.args[0])(context, builder, args[0])
        base = table.data

        def address(i):
            return builder.load(builder.gep(base, [i64(i)]))

        def function(i, ret, params):
            fnty = llvmir.FunctionType(ret, params)
            return builder.inttoptr(address(i), fnty.as_pointer())

        void = llvmir.VoidType()
        gil = builder.call(function(0, i32, []), [])
        result = builder.call(function(1, i8p, [i8p]), [builder.inttoptr(args[1], i8p)])
        ok = builder.icmp_unsigned("!=", result, i8p(None))
        with builder.if_else(ok) as (then, otherwise):
            with then:
                builder.call(function(2, void, [i8p]), [result])
            with otherwise:
                builder.call(function(3, void, []), [])
        builder.call(function(4, void, [i32]), [gil])
        return builder.zext(ok, i64)

    return types.int64(api, obj), codegen


# Entries of the kernel's int64 array ``mj``: the plant's and the nominal model's structs,
# the functions, the integrator, the clock, which nominal model.
(
    MJ_PLANT_M,
    MJ_PLANT_D,
    MJ_NOMINAL_M,
    MJ_NOMINAL_D,
    MJ_FORWARD,
    MJ_INTEGRATOR,
    MJ_RK4,
    MJ_INVERSE,
    MJ_CLOCK,
    MJ_CLOCK_ID,
    MJ_NOMINAL,
    MJ_CALLBACK,
    MJ_GUARD,
    MJ_GUARD_INT,
) = range(14)
MJ_WIDTH = 14
MJ_PYTHON = MJ_WIDTH  # from here: python_api()'s addresses, for py_call
PYTHON_API = (
    "PyGILState_Ensure",
    "PyObject_CallNoArgs",
    "Py_DecRef",
    "PyErr_Clear",
    "PyGILState_Release",
)
# Where the controller's nominal inverse dynamics runs: compiled in (the analytic arm),
# mj_inverse on the nominal copy, or in Python (Pinocchio's rnea, any Python robot).
NOMINAL_COMPILED, NOMINAL_MUJOCO, NOMINAL_OUTSIDE = range(3)
# Entries of the kernel's int64 array ``loop``: where the run stands between calls, and
# which of the hardware stages act (the sensor's, the actuator's, the friction).
(
    L_K,
    L_PHASE,
    L_PENDING,
    L_STATUS,
    L_K_NEXT,
    L_NS,
    L_HAS_S,
    L_HAS_D_HAT,
    L_FAILED,
    L_SENSE,
    L_ACTUATE,
    L_FRICTION,
) = range(12)
LOOP_WIDTH = 12
# What a call of the kernel returns: the run is over, or it waits for the inverse dynamics.
RUN_DONE, RUN_INVERSE = 0, 1


def mujoco_run(
    mj,
    plant_io,
    nominal_io,
    law,
    ref_kind,
    n_gains,
    n_terms,
    consts,
    state,
    rng,
    tau_nom,
    zero,
    vec,
    dist_terms,
    dt,
    grid,
    bound,
    acc,
    rec,
    every,
    loop,
    stages,
    reference,
):
    """The MuJoCo loop of :func:`run_loop_mujoco`, compiled: every sample from ``loop[L_K]``.

    The statements of the Python-driven loop, in its order, on the same buffers: at every
    ``control_every``-th sample the sensor's stages (:func:`plant_measure`, where on), the
    controller's sample (:func:`~robosmc.sim.control_step.controller_sample` and
    :func:`~robosmc.sim.control_step.controller_torque`, what
    :meth:`~robosmc.sim.control_step.ControlStep.step` calls);
    then :func:`plant_torque` (the actuator's stages, ``qfrc_applied = tau + tau_ext -
    tau_f``), ``mj_forward``, :func:`mujoco_sample`, the integrator; MuJoCo's functions
    called by address through the trampolines that catch its engine errors
    (:func:`mj_call`).

    Parameters
    ----------
    mj : int64 array (MJ_WIDTH + len(PYTHON_API),)
        The structs' and the functions' addresses, ``MJ_RK4`` (the integrator takes the
        stage count 4), the clock (address 0: none), ``MJ_NOMINAL``, the callback of
        ``NOMINAL_OUTSIDE`` (0: none), the trampolines ``MJ_GUARD``, ``MJ_GUARD_INT``
        (:mod:`robosmc.sim.mujoco_guard`) and from ``MJ_PYTHON`` on the CPython functions
        that :func:`py_call` calls the callback with.
    plant_io : tuple of 4 arrays (n,)
        The plant's ``qpos``, ``qvel``, ``qacc`` and ``qfrc_applied`` (views of its mjData).
    nominal_io : tuple of 4 arrays (n,)
        For ``NOMINAL_MUJOCO``: the nominal copy's ``qpos``, ``qvel``, ``qacc`` and
        ``qfrc_inverse``; scratch otherwise.
    law … rng : the controller's fixed arguments
        (:attr:`robosmc.sim.control_step.ControlStep.fixed`).
    tau_nom : array (n,)
        The nominal inverse dynamics of a control sample, as the controller's second kernel
        reads it.
    zero : array (n, 2)
        Zeros: s and d_hat of a law without them.
    vec, dist_terms, dt, grid, bound, acc, rec, every : as :func:`mujoco_sample`.
    loop : int64 array (LOOP_WIDTH,)
        The next sample ``L_K`` and the controller's phase; ``L_PENDING``: the inverse
        dynamics of sample ``L_K`` were computed outside, the torque is to be finished;
        on return ``L_STATUS`` and ``L_K_NEXT`` (as :class:`~robosmc.sim.drive.LoopOutput`),
        ``L_NS`` the nanoseconds inside MuJoCo's calls (with a clock); ``L_HAS_S``,
        ``L_HAS_D_HAT``: whether the law has s and d_hat; ``L_FAILED``: set by the
        callback where the inverse dynamics raised; ``L_SENSE``, ``L_ACTUATE``,
        ``L_FRICTION``: whether the sensor's stages, the actuator's and the friction act.
    stages : tuple
        ``(sensor, actuator, friction, plant_rng, hw)``: the sensor's and the actuator's
        records (:class:`~robosmc.sim.control_step.StageSplit`), the friction table (5, n), the
        noise generator (:mod:`robosmc.rng`) and the stages' buffer (HW_ROWS, n).
    reference : tuple
        ``(ref_offset, ref_terms)``: the reference of kind ``ref_kind``, which
        :func:`mujoco_sample` evaluates at every sample.

    Returns
    -------
    int
        ``RUN_DONE``; or ``RUN_INVERSE`` for ``NOMINAL_OUTSIDE`` after the law's part of a
        control sample whose callback ``MJ_CALLBACK`` (the address of a Python callable
        that computes the inverse dynamics of ``q_m``, ``dq_m``, ``ddq_cmd`` into
        ``tau_nom``) is 0 or failed (``L_FAILED``, or it raised): compute them (or raise
        what it raised) and call again.
    """
    qpos, qvel, qacc, qfrc = plant_io
    nom_q, nom_dq, nom_ddq, nom_tau = nominal_io
    sensor, actuator, friction, plant_rng, hw = stages
    # q and dq as the controller's kernels are compiled for them (any strides), so that
    # this kernel calls the very versions ControlStep.step calls, compiled once.
    q_a = qpos[::1]
    dq_a = qvel[::1]
    q_s = hw[H_QM][::1]
    dq_s = hw[H_DQM][::1]
    n = qpos.shape[0]
    _, aux, rows, _, _, _ = state_views(state, n)
    tau = rows[C_TAU]
    qm = rows[C_QM]
    dqm = rows[C_DQM]
    ddq_cmd = rows[C_DDQ_CMD]
    s = aux[:, 0] if loop[L_HAS_S] != 0 else zero[:, 0]
    d_hat = aux[:, 1] if loop[L_HAS_D_HAT] != 0 else zero[:, 1]
    ctrl = (hw[H_TAU], rows[C_Q_REF], rows[C_DQ_REF], rows[C_DDQ_REF], rows[C_W], s, d_hat)
    ref = (ref_kind, reference[0], reference[1])
    tau_ext = vec[V_TAU_EXT]
    m = mj[MJ_PLANT_M]
    d = mj[MJ_PLANT_D]
    forward = mj[MJ_FORWARD]
    integrate = mj[MJ_INTEGRATOR]
    rk4 = mj[MJ_RK4] != 0
    clock = mj[MJ_CLOCK]
    clock_id = mj[MJ_CLOCK_ID]
    nominal = mj[MJ_NOMINAL]
    callback = mj[MJ_CALLBACK]
    guard = mj[MJ_GUARD]
    guard_int = mj[MJ_GUARD_INT]
    python = mj[MJ_PYTHON:]
    sense = loop[L_SENSE] != 0
    act_on = loop[L_ACTUATE] != 0
    fric = loop[L_FRICTION] != 0
    # The whole control sample with the inverse dynamics compiled in, or up to ddq_cmd
    # (a variable, not a literal: one compiled version of the controller's kernel).
    mode = MODE_STEP if nominal == NOMINAL_COMPILED else MODE_LAW
    n_steps = grid.n_steps
    control_every = grid.control_every
    t_control = dt * control_every
    k = loop[L_K]
    phase = loop[L_PHASE]
    spent = 0
    t0 = 0
    status = STATUS_OK
    while True:
        control = False
        if loop[L_PENDING] != 0:
            loop[L_PENDING] = 0
            controller_torque_jit(law, tau_nom, consts, state, n_gains, n_terms)
            control = True
        elif phase == 0:
            if k > 0:
                status = check_state(qpos, qvel, bound)
                if status != STATUS_OK:
                    break
            if sense:
                plant_measure(sensor, k == 0, t_control, qpos, qvel, plant_rng, hw)
                q_in, dq_in = q_s, dq_s
            else:
                q_in, dq_in = q_a, dq_a
            controller_sample_jit(
                mode, k * dt, q_in, dq_in, law, ref_kind, n_gains, n_terms, consts, state, rng
            )
            if nominal == NOMINAL_OUTSIDE:
                # The callback computes the inverse dynamics into tau_nom; without one, or
                # where it raised, the caller computes them (and raises) from Python.
                if callback == 0 or py_call(python, callback) == 0 or loop[L_FAILED] != 0:
                    loop[L_K] = k
                    loop[L_PHASE] = phase
                    loop[L_PENDING] = 1
                    loop[L_NS] += spent
                    return RUN_INVERSE
                controller_torque_jit(law, tau_nom, consts, state, n_gains, n_terms)
            elif nominal == NOMINAL_MUJOCO:
                for i in range(n):
                    nom_q[i] = qm[i]
                    nom_dq[i] = dqm[i]
                    nom_ddq[i] = ddq_cmd[i]
                if mj_call(guard, mj[MJ_INVERSE], mj[MJ_NOMINAL_M], mj[MJ_NOMINAL_D]) != 0:
                    status = STATUS_ENGINE
                    break
                for i in range(n):
                    tau_nom[i] = nom_tau[i]
                controller_torque_jit(law, tau_nom, consts, state, n_gains, n_terms)
            control = True
        phase += 1
        if phase == control_every:
            phase = 0
        plant_torque(
            actuator, control, k == 0, act_on, tau, hw, tau_ext, friction, fric, qvel, qfrc
        )
        if clock != 0:
            t0 = clock_ns(clock, clock_id)
        failed = mj_call(guard, forward, m, d)
        if clock != 0:
            spent += clock_ns(clock, clock_id) - t0
        if failed != 0:
            status = STATUS_ENGINE
            break
        scored = k >= grid.first_scored
        status = mujoco_sample(
            k,
            qpos,
            qvel,
            qacc,
            ctrl,
            ref,
            vec,
            dist_terms,
            dt,
            scored,
            grid,
            bound,
            acc,
            rec,
            every,
        )
        if status != STATUS_OK or k == n_steps:
            break
        if clock != 0:
            t0 = clock_ns(clock, clock_id)
        if rk4:
            failed = mj_call_int(guard_int, integrate, m, d, 4)
        else:
            failed = mj_call(guard, integrate, m, d)
        if clock != 0:
            spent += clock_ns(clock, clock_id) - t0
        k += 1
        if failed != 0:  # the state of sample k was not reached
            status = STATUS_ENGINE
            break
    loop[L_K] = k
    loop[L_PHASE] = phase
    loop[L_STATUS] = status
    loop[L_K_NEXT] = k if status != STATUS_OK else n_steps + 1
    loop[L_NS] += spent
    return RUN_DONE


# A law's id is argument 3: a plugin law runs its own compiled loop (LawKernel).
mujoco_run_jit = law_kernel(compile_kernel(mujoco_run), 3)


@functools.cache
def mujoco_library() -> str | None:
    """The path of the ``libmujoco`` shipped in the ``mujoco`` package's folder (the
    library its bindings load), or ``None``."""
    folder = Path(mujoco_module().__file__).resolve().parent
    found = [
        path
        for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
        for path in sorted(folder.glob(pattern))
    ]
    return str(found[0]) if found else None


@functools.cache
def mujoco_functions() -> dict[str, int] | None:
    """Addresses of the MuJoCo functions the compiled loop calls, of the trampolines that
    catch MuJoCo's engine errors, and of the clock.

    From :func:`mujoco_library`, if its version is the bindings' and the trampolines can be
    built (:func:`robosmc.sim.mujoco_guard.engine_guard`); ``None`` otherwise, and the loop
    is driven from Python. ``"clock_gettime"`` is 0 where the C library has none.
    """
    mujoco = mujoco_module()
    library = mujoco_library()
    if library is None:
        return None
    guard = mujoco_guard.engine_guard(library)
    if guard is None:
        return None
    try:
        lib = ctypes.CDLL(library)
        lib.mj_versionString.restype = ctypes.c_char_p
        if lib.mj_versionString().decode() != mujoco.mj_versionString():
            return None
        names = ("mj_forward", "mj_RungeKutta", "mj_Euler", "mj_implicit", "mj_step")
        out = {name: ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in names}
        out["mj_inverse"] = ctypes.cast(lib.mj_inverse, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None
    out["guard"], out["guard_int"] = guard.call, guard.call_int
    out["clock_gettime"] = 0
    if hasattr(time, "CLOCK_MONOTONIC"):
        try:
            libc = ctypes.CDLL(None)
            out["clock_gettime"] = ctypes.cast(libc.clock_gettime, ctypes.c_void_p).value
        except (OSError, AttributeError, TypeError):
            pass
    return out


@functools.cache
def python_api() -> tuple[int, ...] | None:
    """Addresses of the CPython functions of :data:`PYTHON_API` (for :func:`py_call`), or
    ``None`` where the interpreter does not export them."""
    try:
        return tuple(
            ctypes.cast(getattr(ctypes.pythonapi, name), ctypes.c_void_p).value
            for name in PYTHON_API
        )
    except AttributeError:
        return None


def _integrator_address(mujoco: Any, model: Any, functions: dict[str, int]) -> tuple[int, int]:
    """``(address, rk4)``: the integrator half of ``mj_step`` (:func:`_integrator`) by
    address; ``rk4`` = 1 where it takes the stage count (``mj_RungeKutta(m, d, 4)``)."""
    kind = int(model.opt.integrator)
    if kind == int(mujoco.mjtIntegrator.mjINT_RK4):
        return functions["mj_RungeKutta"], 1
    if kind == int(mujoco.mjtIntegrator.mjINT_EULER):
        return functions["mj_Euler"], 0
    implicit = (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    if kind in (int(i) for i in implicit):
        return functions["mj_implicit"], 0
    return functions["mj_step"], 0


class ReorderedNominal:
    """A nominal model whose joints are the plant's in another order, seen in the plant's.

    ``inverse_dynamics_into`` takes q, dq, ddq in the plant's order, hands them to
    ``nominal`` in its own and returns its torque in the plant's (a Python robot: the
    loops call it between the controller's kernels).

    Parameters
    ----------
    nominal : robot
        A robot with ``n``, ``joint_names`` and ``inverse_dynamics_into``.
    joint_names : sequence of str
        The plant's joints, the same names in the plant's order.
    """

    def __init__(self, nominal: Any, joint_names: tuple[str, ...]) -> None:
        own = tuple(nominal.joint_names)
        self.nominal = nominal
        self.n = int(nominal.n)
        self.joint_names = tuple(joint_names)
        # Joint i of the nominal model is joint order[i] of the plant.
        self._order = np.array([self.joint_names.index(name) for name in own], dtype=np.int64)
        self._buffers = np.zeros((4, self.n))

    def inverse_dynamics_into(self, q: Any, dq: Any, ddq: Any, out: Any) -> None:
        """``out`` (plant order) = the nominal model's inverse dynamics of q, dq, ddq."""
        order = self._order
        q_n, dq_n, ddq_n, tau_n = self._buffers
        np.take(q, order, out=q_n)
        np.take(dq, order, out=dq_n)
        np.take(ddq, order, out=ddq_n)
        self.nominal.inverse_dynamics_into(q_n, dq_n, ddq_n, tau_n)
        out[order] = tau_n

    def __repr__(self) -> str:
        return f"ReorderedNominal({self.nominal!r})"


def match_nominal(plant: MujocoModel, nominal: Any) -> Any:
    """``nominal`` with its joints in the plant's order (:class:`ReorderedNominal` where its
    order differs); a nominal model without ``joint_names`` is taken as it is.

    Raises
    ------
    ConfigError
        Naming ``robot``: the two models name different joints (both lists given).
    """
    names = getattr(nominal, "joint_names", None)
    if names is None:
        return nominal
    own, theirs = tuple(plant.joint_names), tuple(names)
    if own == theirs:
        return nominal
    if sorted(own) == sorted(theirs) and len(set(own)) == len(own):
        return ReorderedNominal(nominal, own)
    missing = [j for j in own if j not in theirs]
    extra = [j for j in theirs if j not in own]
    raise ConfigError(
        "robot",
        f"the nominal model's joints {list(theirs)} are not the MuJoCo plant's {list(own)} "
        f"(not in the nominal model: {missing}; not in the plant: {extra})",
    )


def mujoco_warnings(data: Any) -> str:
    """The warnings MuJoCo counted in ``data`` (``mjData.warning``), in its words, or ""."""
    mujoco = mujoco_module()
    texts = []
    for i in range(int(mujoco.mjtWarning.mjNWARNING)):
        stat = data.warning[i]
        if stat.number > 0:
            text = " ".join(mujoco.mju_warningText(i, int(stat.lastinfo)).split())
            texts.append(f"{text} ({int(stat.number)} times)" if stat.number > 1 else text)
    return "; ".join(texts)


def _stop_reason(status: int, bound: float, engine_error: str, data: Any) -> str:
    """Why a MuJoCo run stopped: MuJoCo's error, or the loop's reason, with MuJoCo's
    warnings of the run."""
    if status == STATUS_OK:
        return ""
    reason = f"MuJoCo: {engine_error}" if status == STATUS_ENGINE else stop_reason(status, bound)
    warned = mujoco_warnings(data)
    return f"{reason}; MuJoCo warned: {warned}" if warned else reason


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
    control: ControlStep,
    *,
    record_every: int = 1,
    timings: MujocoTimings | None = None,
    compiled: bool | None = None,
) -> LoopOutput:
    """Run ``scenario`` over its whole horizon with a MuJoCo plant and ``control``.

    Parameters
    ----------
    scenario : Scenario
        The run: initial state, disturbance, hardware stages, time grid, divergence bound.
    plant : MujocoModel
        The plant; a copy with the run's step and integrator is advanced
        (:func:`plant_for_run`).
    control : ControlStep
        The control side, of the same scenario (:class:`~robosmc.sim.control_step.ControlStep`,
        what :class:`robosmc.Controller` steps); it is reset at ``t = 0``. Its nominal
        model's joints, where it names them, are the plant's in the plant's order.
    record_every : int
        Keep every ``record_every``-th sample (0: keep none, metrics only).
    timings : MujocoTimings, optional
        If given, filled with the loop's wall time and the time inside MuJoCo.
    compiled : bool, optional
        ``True``: the compiled loop (:func:`mujoco_run`), MuJoCo called from compiled code;
        ``False``: the loop driven from Python, one call per MuJoCo function and one
        guarded control sample per control sample (:meth:`ControlStep.step
        <robosmc.sim.control_step.ControlStep.step>`, what :meth:`robosmc.Controller.step`
        runs: a user's own MuJoCo loop). The two give
        the same numbers bit for bit. Default: the compiled loop where MuJoCo's library is
        found (:func:`mujoco_functions`), else the Python-driven one.

    Returns
    -------
    LoopOutput
        What the run left; a run stopped by MuJoCo's engine error has ``STATUS_ENGINE``
        and MuJoCo's message in its ``reason``.

    Raises
    ------
    RuntimeError
        ``compiled=True`` where MuJoCo's library is not found.
    ValueError
        A control side of another size, or whose nominal model names other joints, or the
        plant's in another order (:func:`simulate_mujoco` maps those).
    """
    mujoco = mujoco_module()
    inp = pack(scenario, robots=(plant, control.nominal))
    run = plant_for_run(plant, scenario)
    m, d = run.model, run.data
    n, n_steps = inp.n, inp.grid.n_steps
    if control.n != n:
        raise ValueError(f"controller has n = {control.n} joints, the plant has {n}")
    names = getattr(control.nominal, "joint_names", None)
    if names is not None and tuple(names) != plant.joint_names:
        raise ValueError(
            f"the controller's nominal model has the joints {list(names)}, the plant "
            f"{list(plant.joint_names)}: build it on simulate_mujoco's match_nominal"
        )
    functions = mujoco_functions() if compiled is not False else None
    if compiled and functions is None:
        raise RuntimeError("the compiled MuJoCo loop needs MuJoCo's library, not found")
    timed = timings is not None and timings.clock
    if compiled is None and timed and functions and not functions["clock_gettime"]:
        functions = None  # no clock to time MuJoCo's calls from compiled code
    mujoco.mj_resetData(m, d)
    qpos, qvel = d.qpos, d.qvel
    qpos[:] = inp.plant.q0
    qvel[:] = inp.plant.dq0
    d.time = 0.0

    vec = np.zeros((N_VECTORS, n))
    acc = np.zeros((n, ACC_WIDTH))
    n_rec = n_steps // record_every + 1 if record_every else 0
    rec = np.zeros((n_rec, N_RECORDED, n))
    every = max(record_every, 1)
    sinusoid_sum_into(inp.signals.dist_terms, 0.0, vec[V_TAU_EXT])
    control.reset(0.0, inp.plant.q0, inp.plant.dq0)
    books = (vec, acc, rec, every)
    stages = _stages(inp, control)
    if functions is None:
        status, k_next, loop_s, mujoco_s, error = _python_loop(
            mujoco, inp, run, control, books, stages, timed
        )
    else:
        status, k_next, loop_s, mujoco_s, error = _compiled_loop(
            mujoco, functions, inp, run, control, books, stages, timed
        )
    if timings is not None:
        timings.loop_s += loop_s
        timings.mujoco_s += mujoco_s
        timings.n_steps += min(k_next, n_steps)
    work = np.zeros((WORK_ROWS, n))
    work[W_Q] = qpos
    work[W_DQ] = qvel
    reason = _stop_reason(status, inp.plant.bound, error, d)
    return LoopOutput(
        status=int(status),
        k_next=int(k_next),
        rec=rec,
        acc=acc,
        work=work,
        every=every,
        reason=reason,
    )


def _stages(inp: Any, control: ControlStep) -> tuple:
    """The hardware stages around the controller: ``(sensor, actuator, friction, rng, hw,
    sense, act_on, fric)`` (:func:`plant_measure`, :func:`plant_torque`).

    ``sense``: the sensor changes the measurement (noise, encoder or delay); ``act_on``: the
    actuator changes the torque (delay, lag or rate limit: its saturation is the
    controller's own torque limit again); ``fric``: the plant has joint friction.
    """
    split = control.split
    sensor, actuator = split.sensor, split.actuator
    sense = bool(sensor.on or np.any(sensor.noise_std != 0.0))
    act_on = bool(actuator.on or actuator.filter_alpha > 0.0)
    hw = np.zeros((HW_ROWS, inp.n))
    rng = rng_state(inp.seed)
    friction = np.ascontiguousarray(inp.plant.friction, dtype=float)
    fric = bool(inp.plant.has_friction)
    return (sensor, actuator, friction, rng, hw, sense, act_on, fric)


def _python_loop(
    mujoco: Any,
    inp: Any,
    run: MujocoModel,
    control: ControlStep,
    books: tuple,
    stages: tuple,
    timed: bool,
) -> tuple[int, int, float, float, str]:
    """The loop driven from Python: ``(status, k_next, loop_s, mujoco_s, engine_error)``."""
    vec, acc, rec, every = books
    sensor, actuator, friction, plant_rng, hw, sense, act_on, fric = stages
    hardware = sense or act_on or fric
    m, d = run.model, run.data
    n, dt, n_steps = inp.n, inp.grid.dt, inp.grid.n_steps
    control_every, first_scored = inp.grid.control_every, inp.grid.first_scored
    t_control = dt * control_every
    qpos, qvel, qacc, qfrc = d.qpos, d.qvel, d.qacc, d.qfrc_applied
    dist = inp.signals.dist_terms
    tau_ext = vec[V_TAU_EXT]

    # In place of a missing s or d_hat: zeros typed as the controller's read-only, strided
    # views of them, so that every law shares one compiled sample kernel.
    zero = np.zeros((n, 2))[:, 0]
    zero.flags.writeable = False
    s_view = control.s if control.s is not None else zero
    d_hat = control.d_hat if control.d_hat is not None else zero
    grid = inp.grid
    bound = inp.plant.bound
    step_ctrl = control.step
    forward = mujoco.mj_forward
    integrate = _integrator(mujoco, m)
    add = np.add
    perf = time.perf_counter
    t_mj = 0.0

    tau = control.tau
    applied = hw[H_TAU].view()  # the torque applied, typed as the controller's (read-only)
    applied.flags.writeable = False
    ctrl = (applied if hardware else tau, control.q_ref, control.dq_ref)
    ctrl += (control.ddq_ref, control.w, s_view, d_hat)
    signals = inp.signals
    ref = (int(signals.ref_kind), signals.ref_offset, signals.ref_terms)
    args = (0, qpos, qvel, qacc, ctrl, ref, vec, dist, dt, False, grid, bound, acc, rec, every)
    mujoco_sample_jit(*args)  # compile (or load) once, then skip numba's type dispatch
    acc[:] = 0.0  # what that call booked is undone: the sums, and tau_ext back at t = 0
    sinusoid_sum_into(dist, 0.0, tau_ext)
    sample = entry_point(mujoco_sample_jit, args)
    q_in, dq_in = (hw[H_QM], hw[H_DQM]) if sense else (qpos, qvel)
    measure_args = (sensor, True, t_control, qpos, qvel, plant_rng, hw)
    torque_args = (actuator, True, True, act_on, tau, hw, tau_ext, friction, fric, qvel, qfrc)
    sense_call = torque_call = None
    with kernel_codegen():  # compile (or load) the stages' kernels, not run them
        if sense:
            plant_measure_jit.compile(tuple(typeof(a) for a in measure_args))
            sense_call = entry_point(plant_measure_jit, measure_args)
        if hardware:
            plant_torque_jit.compile(tuple(typeof(a) for a in torque_args))
            torque_call = entry_point(plant_torque_jit, torque_args)
    tic = perf()

    status, k_next, error = STATUS_OK, n_steps + 1, ""
    phase = 0
    reached = 0  # the first sample not reached, should MuJoCo fail now
    try:
        for k in range(n_steps + 1):
            reached = k
            control = phase == 0
            if control:
                if sense:
                    sense_call(sensor, k == 0, t_control, qpos, qvel, plant_rng, hw)
                try:
                    step_ctrl(k * dt, q_in, dq_in)
                except ValueError:  # a non-finite state: the divergence the check reports
                    if k == 0 or check_state(qpos, qvel, bound) == STATUS_OK:
                        raise
                    status, k_next = check_state(qpos, qvel, bound), k
                    break
            phase += 1
            if phase == control_every:
                phase = 0
            if hardware:
                torque_call(
                    actuator, control, k == 0, act_on, tau, hw, tau_ext, friction, fric, qvel, qfrc
                )
            else:
                add(tau, tau_ext, out=qfrc)
            if not timed:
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
                ref,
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
            reached = k + 1
            if not timed:
                integrate(m, d)
            else:
                t0 = perf()
                integrate(m, d)
                t_mj += perf() - t0
    except mujoco.FatalError as exc:  # MuJoCo's engine error, raised by the bindings
        status, k_next, error = STATUS_ENGINE, reached, " ".join(str(exc).split())
    return status, k_next, perf() - tic, t_mj, error


def _compiled_loop(
    mujoco: Any,
    functions: dict[str, int],
    inp: Any,
    run: MujocoModel,
    control: ControlStep,
    books: tuple,
    stages: tuple,
    timed: bool,
) -> tuple[int, int, float, float, str]:
    """The compiled loop (:func:`mujoco_run`): ``(status, k_next, loop_s, mujoco_s,
    engine_error)``.

    For a nominal model whose inverse dynamics are not compiled (Pinocchio's ``rnea``, a
    Python robot), the kernel calls them back (:func:`py_call`) at each control sample, as
    :meth:`ControlStep.step <robosmc.sim.control_step.ControlStep.step>` calls them between
    the two kernels. What they raise is kept
    by the callback and raised from here once the kernel has returned; where the CPython
    API is not found, the kernel returns at each control sample and they are called from
    here. MuJoCo's engine errors are caught by the trampolines of
    :mod:`robosmc.sim.mujoco_guard`, whose handler is installed for the run.
    """
    vec, acc, rec, every = books
    sensor, actuator, friction, plant_rng, hw, sense, act_on, fric = stages
    m, d = run.model, run.data
    n = inp.n
    nominal = control.nominal
    # The arguments ControlStep.step hands the kernels (one source for the glue).
    fixed, tau_nom = control.fixed, control.tau_nom
    outside: Callable[[], Any] | None = None
    nominal_io: tuple = tuple(np.zeros(n) for _ in range(4))
    nominal_m = nominal_d = 0
    if control.compiled_in:
        kind = NOMINAL_COMPILED
    elif (
        type(nominal) is MujocoModel
        and control.rnea is None
        and control.inverse is not None
        and control.law.level != "torque"  # a torque-level law's terms: from outside
    ):
        kind = NOMINAL_MUJOCO
        nd = nominal.data
        nominal_io = (nd.qpos, nd.qvel, nd.qacc, nd.qfrc_inverse)
        nominal_m, nominal_d = nominal.model._address, nd._address
    else:
        kind = NOMINAL_OUTSIDE
        outside = control.outside  # what ControlStep.step calls between its kernels
    integrator, rk4 = _integrator_address(mujoco, m, functions)
    clock = functions["clock_gettime"] if timed else 0
    mj = np.zeros(MJ_WIDTH + len(PYTHON_API), dtype=np.int64)
    loop = np.zeros(LOOP_WIDTH, dtype=np.int64)
    failure: list[BaseException] = []
    api = python_api()
    if outside is not None and api is not None:

        def callback(call: Callable[[], Any] = outside) -> None:
            # What it raises (KeyboardInterrupt too) is kept, to be raised from here.
            try:
                call()
            except BaseException as exc:
                failure.append(exc)
                loop[L_FAILED] = 1

        mj[MJ_CALLBACK] = id(callback)  # alive until the run is over
        mj[MJ_PYTHON:] = api
    mj[MJ_PLANT_M], mj[MJ_PLANT_D] = m._address, d._address
    mj[MJ_NOMINAL_M], mj[MJ_NOMINAL_D] = nominal_m, nominal_d
    mj[MJ_FORWARD], mj[MJ_INTEGRATOR], mj[MJ_RK4] = functions["mj_forward"], integrator, rk4
    mj[MJ_INVERSE] = functions["mj_inverse"]
    mj[MJ_GUARD], mj[MJ_GUARD_INT] = functions["guard"], functions["guard_int"]
    mj[MJ_CLOCK], mj[MJ_CLOCK_ID], mj[MJ_NOMINAL] = (
        clock,
        getattr(time, "CLOCK_MONOTONIC", 0),
        kind,
    )
    loop[L_HAS_S] = control.s is not None
    loop[L_HAS_D_HAT] = control.d_hat is not None
    loop[L_SENSE], loop[L_ACTUATE], loop[L_FRICTION] = sense, act_on, fric
    plant_io = (d.qpos, d.qvel, d.qacc, d.qfrc_applied)
    grid = inp.grid
    args = (mj, plant_io, nominal_io, *fixed, tau_nom, np.zeros((n, 2)), vec)
    args += (inp.signals.dist_terms, grid.dt, grid, inp.plant.bound, acc, rec, every, loop)
    args += ((sensor, actuator, friction, plant_rng, hw),)
    args += ((inp.signals.ref_offset, inp.signals.ref_terms),)
    guard = mujoco_guard.engine_guard(mujoco_library())
    perf = time.perf_counter
    error = ""
    with mujoco_guard.installed(guard):
        tic = perf()
        # The first call compiles the kernel (or loads it) under the loop kernels' LLVM
        # options; later ones skip setting them (about a millisecond).
        with kernel_codegen() if not mujoco_run_jit.overloads else contextlib.nullcontext():
            code = mujoco_run_jit(*args)
        if code == RUN_INVERSE:
            entry = entry_point(mujoco_run_jit, args)
            while code == RUN_INVERSE:
                try:
                    if failure:
                        raise failure[0]
                    outside()
                except mujoco.FatalError as exc:  # a MuJoCo nominal's engine error
                    loop[L_STATUS], loop[L_K_NEXT] = STATUS_ENGINE, loop[L_K]
                    error = " ".join(str(exc).split())
                    break
                code = entry(*args)
        loop_s = perf() - tic
        if loop[L_STATUS] == STATUS_ENGINE and not error:
            error = mujoco_guard.last_message(guard)
    return int(loop[L_STATUS]), int(loop[L_K_NEXT]), loop_s, float(loop[L_NS]) * 1e-9, error


def simulate_mujoco(
    scenario: Scenario,
    plant: MujocoModel | None = None,
    nominal: Any = None,
    *,
    record_every: int = 1,
    on_divergence: OnDivergence = "return",
    timings: MujocoTimings | None = None,
    compiled: bool | None = None,
) -> SimResult:
    """Run ``scenario`` with a MuJoCo plant and return its record.

    :func:`robosmc.simulate` calls this for ``robot.kind = "mujoco"``; call it directly to
    pass models built elsewhere.

    Parameters
    ----------
    scenario : Scenario
        Law, reference, disturbance, hardware stages, initial state and timing, all of
        size n.
    plant : MujocoModel, optional
        The plant. Default: built from ``scenario.robot``.
    nominal : robot, optional
        The controller's model. Default: the scenario's
        (:func:`~robosmc.robots.mujoco_robot.build_mujoco_robots`). Where it names its
        joints, they are mapped to the plant's by name (:func:`match_nominal`).
    record_every : int
        Keep every ``record_every``-th sample (0: metrics only).
    on_divergence : {"return", "raise"}
        A run that stops early (its state not finite, beyond the bound, or MuJoCo's engine
        error): a value on the result, or raised.
    timings : MujocoTimings, optional
        Filled with the loop's and MuJoCo's time.
    compiled : bool, optional
        The compiled loop or the Python-driven one (:func:`run_loop_mujoco`); the same
        numbers either way.

    Raises
    ------
    ConfigError
        Naming ``robot``: a nominal model whose joints are not the plant's.
    """
    from robosmc.robots.build import build_robots

    check_choice("on_divergence", on_divergence, ON_DIVERGENCE)
    if plant is None or nominal is None:
        built_plant, built_nominal = build_robots(scenario.robot)
        plant = built_plant if plant is None else plant
        nominal = built_nominal if nominal is None else nominal
    nominal = match_nominal(plant, nominal)
    control = ControlStep(scenario, nominal)
    inp = pack(scenario, robots=(plant, nominal))
    out = run_loop_mujoco(
        scenario, plant, control, record_every=record_every, timings=timings, compiled=compiled
    )
    return result_from_loop(scenario, inp, out, on_divergence=on_divergence)

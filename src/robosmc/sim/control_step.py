"""The controller's control sample, compiled: the kernels :class:`robosmc.Controller` steps.

One small kernel, :func:`controller_sample`, calls the very functions
:func:`robosmc.sim.loop.advance` calls at a control sample — the dq estimator
(:func:`robosmc.sim.stages.measure`), the reference (:func:`~robosmc.references.reference_into`),
the law's part of the sample (:func:`~robosmc.control.laws.law_sample`: the errors,
``law_init`` / ``law_step``, the acceleration command), the nominal inverse dynamics of the
analytic arm (:func:`~robosmc.robots.dispatch.robot_inverse_dynamics`), the torque limit
(:func:`robosmc.sim.stages.actuate`) — and the loop's state check
(:func:`~robosmc.sim.loop.check_state`). Any other nominal robot's inverse dynamics runs
between that kernel and a second one that applies the torque limit
(:func:`controller_torque`): ``pinocchio.rnea`` into the nominal model's own data, as in
the door loop of :mod:`robosmc.sim.doors`, or the robot's ``inverse_dynamics_into``.

The kernels work on two flat buffers: the run's constants (:func:`pack_constants`, read
through :func:`constant_views`) and the controller's state (:func:`state_views`, of
:func:`state_size` entries: a snapshot is one copy). :func:`split_stages` splits a run's
hardware stages at the controller (:class:`StageSplit`, docs/controller.md).

This is the engine's side of the controller: :class:`robosmc.Controller` (the public
object, a layer above) and the MuJoCo loop (:mod:`robosmc.sim.mujoco_loop`) call these
kernels, the one on its buffers from Python, the other from its own compiled loop.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import typeof

from robosmc._jit import compile_kernel, jitable
from robosmc.config import DQ_ESTIMATORS
from robosmc.control.laws import STATE_WIDTH, LawKernel, law_kernel, law_sample
from robosmc.references import reference_into
from robosmc.robots.base import Array
from robosmc.robots.dispatch import robot_inverse_dynamics
from robosmc.sim.kernel_io import (
    DQ_EXACT_WEIGHTS,
    NO_JOINTS,
    Actuation,
    RunInputs,
    Sensing,
)
from robosmc.sim.loop import STATUS_OK, check_state
from robosmc.sim.stages import ACTUATOR_ROWS, SENSOR_ROWS, SLOTS, actuate, measure

# What one call of the kernel does; MODE_GUARD (a bit added to either): check the
# sample's output and undo the sample where it is not finite (Controller.step).
MODE_STEP, MODE_LAW, MODE_GUARD = 0, 1, 2
# Why a call was refused (nothing of the state is changed then).
(
    CALL_OK,
    CALL_NONFINITE,
    CALL_NOT_RESET,
    CALL_T_NONFINITE,
    CALL_T_NOT_AFTER,
    CALL_OUTPUT_NONFINITE,
) = range(6)
# Rows of the controller's vectors (size n each).
(
    C_QM,
    C_DQM,
    C_Q_REF,
    C_DQ_REF,
    C_DDQ_REF,
    C_E,
    C_DE,
    C_W,
    C_DDQ_CMD,
    C_TAU_CMD,
    C_TAU,
) = range(11)
N_ROWS = 11
# Scalars of the state: reset done, control samples since, the time of the last call, the
# law's tag (1 + its id: whose snapshot it is), whether the sample under way is guarded.
S_READY, S_COUNT, S_T, S_LAW, S_GUARD = range(5)
N_SCALARS = 5
# The head of the constants: the control period [s]; the dq estimator: on, the "filtered"
# low-pass gain, Levant's gains (3), its one-hot weights over DQ_ESTIMATORS.
K_T_CONTROL, K_ESTIMATOR_ON, K_LOWPASS, K_LEVANT = range(4)
K_DQ_WEIGHTS = K_LEVANT + 3
N_HEAD = K_DQ_WEIGHTS + len(DQ_ESTIMATORS)


class StageSplit(NamedTuple):
    """The hardware stages of a scenario (docs/model.md §7), split at the controller.

    ``controller_sensing`` / ``controller_actuation``: what :class:`Controller` runs (the
    dq estimator; the torque limit); ``sensor`` / ``actuator``: what the sensor and the
    plant do around it (noise, encoder, measurement delay; transport delay, motor lag,
    rate limit, and the motor's own saturation at the same limit). Records of
    :mod:`robosmc.sim.kernel_io` for :func:`robosmc.sim.stages.measure` and
    :func:`robosmc.sim.stages.actuate`: a loop that applies ``sensor`` to the plant's
    state before :meth:`Controller.step` and ``actuator`` to its torque after it closes
    the loop of :func:`robosmc.simulate`.
    """

    controller_sensing: Sensing
    controller_actuation: Actuation
    sensor: Sensing
    actuator: Actuation


def split_stages(inp: RunInputs) -> StageSplit:
    """Split the sensing and actuation records of a packed run (:func:`pack`) at the
    controller (:class:`StageSplit`)."""
    sensing = inp.sensing
    controller_sensing, controller_actuation = constant_views(*pack_constants(inp))[:2]
    return StageSplit(
        controller_sensing=controller_sensing,
        controller_actuation=controller_actuation,
        sensor=sensing._replace(
            on=bool(np.any(sensing.resolution > 0.0) or sensing.delay > 0),
            dq_weights=DQ_EXACT_WEIGHTS,
        ),
        actuator=inp.actuation,
    )


@jitable
def constant_views(consts, n, n_gains, n_terms):
    """The run-constant inputs in ``consts``, as records and views: ``(sensing, actuation,
    ref_offset, ref_terms, P, robot_nom)``.

    ``sensing`` and ``actuation`` are the controller's stages (records of
    :mod:`robosmc.sim.kernel_io`): the dq estimator alone, no noise, no encoder, no delay;
    the torque limit alone. The one layout of the buffer (:func:`pack_constants`): the
    head (``K_T_CONTROL`` …), the torque limit (n), zeros (n + 2), the reference's offset
    (n) and terms (n, n_terms, 3), the packed gains (n, n_gains), the analytic arm's packed
    nominal parameters (the rest; none for another robot).
    """
    o = N_HEAD
    tau_max = consts[o : o + n]
    o += n
    zeros = consts[o : o + n + 2]
    o += n + 2
    ref_offset = consts[o : o + n]
    o += n
    ref_terms = consts[o : o + n * n_terms * 3].reshape((n, n_terms, 3))
    o += n * n_terms * 3
    P = consts[o : o + n * n_gains].reshape((n, n_gains))
    o += n * n_gains
    sensing = Sensing(
        zeros[0:2],
        consts[K_ESTIMATOR_ON] != 0.0,
        zeros[2:],
        0,
        consts[K_DQ_WEIGHTS:N_HEAD],
        consts[K_LOWPASS],
        consts[K_LEVANT : K_LEVANT + 3],
        SLOTS,
        False,
    )
    actuation = Actuation(tau_max, 0.0, False, 0, zeros[0:0], SLOTS)
    return sensing, actuation, ref_offset, ref_terms, P, consts[o:]


def pack_constants(inp: RunInputs) -> tuple[Array, int, int, int]:
    """``(consts, n, n_gains, n_terms)``: the buffer of :func:`constant_views` for a run."""
    n, sensing = inp.n, inp.sensing
    robot_nom = inp.plant.robot_nom
    robot_nom = robot_nom if isinstance(robot_nom, np.ndarray) else NO_JOINTS
    ref_terms = inp.signals.ref_terms
    n_gains, n_terms = inp.P.shape[1], ref_terms.shape[1]
    size = N_HEAD + 3 * n + 2 + 3 * n * n_terms + n * n_gains + robot_nom.shape[0]
    consts = np.zeros(size)
    consts[K_T_CONTROL] = inp.grid.dt * inp.grid.control_every
    consts[K_ESTIMATOR_ON] = not np.array_equal(sensing.dq_weights, DQ_EXACT_WEIGHTS)
    consts[K_DQ_WEIGHTS:N_HEAD] = sensing.dq_weights
    consts[K_LOWPASS] = sensing.lowpass
    consts[K_LEVANT : K_LEVANT + 3] = sensing.levant
    _, actuation, ref_offset, terms, P, robot = constant_views(consts, n, n_gains, n_terms)
    actuation.tau_max[:] = inp.actuation.tau_max
    ref_offset[:] = inp.signals.ref_offset
    terms[...] = ref_terms
    P[...] = inp.P
    robot[:] = robot_nom
    return consts, n, n_gains, n_terms


@jitable
def state_views(state, n):
    """The controller's state in ``state``, as views: ``(z, aux, rows, sens, act, scalars)``.

    ``z`` (2, n, STATE_WIDTH) the law's state and its next value, ``aux`` (n, 2) the
    law's [s, d_hat], ``rows`` (N_ROWS, n) the vectors of a control sample, ``sens``
    (SENSOR_ROWS, n) and ``act`` (ACTUATOR_ROWS, n) the state of the dq estimator and of
    the torque limit (:mod:`robosmc.sim.stages`), ``scalars`` (N_SCALARS,) the flag, the
    count of control samples and the time of the last call.
    """
    o = 0
    z = state[o : o + 2 * n * STATE_WIDTH].reshape((2, n, STATE_WIDTH))
    o += 2 * n * STATE_WIDTH
    aux = state[o : o + 2 * n].reshape((n, 2))
    o += 2 * n
    rows = state[o : o + N_ROWS * n].reshape((N_ROWS, n))
    o += N_ROWS * n
    sens = state[o : o + SENSOR_ROWS * n].reshape((SENSOR_ROWS, n))
    o += SENSOR_ROWS * n
    act = state[o : o + ACTUATOR_ROWS * n].reshape((ACTUATOR_ROWS, n))
    o += ACTUATOR_ROWS * n
    return z, aux, rows, sens, act, state[o : o + N_SCALARS]


@jitable
def state_size(n: int) -> int:
    """Entries of the buffer of :func:`state_views` (a snapshot's size).

    The buffer a kernel is handed may be longer: a guarded call (``MODE_GUARD``) keeps the
    state it started from in the next ``state_size(n)`` entries.
    """
    return 2 * n * STATE_WIDTH + 2 * n + (N_ROWS + SENSOR_ROWS + ACTUATOR_ROWS) * n + N_SCALARS


@jitable
def all_finite(x, size):
    """Whether ``x[:size]`` is finite: ``x[i] * 0`` is NaN for an infinite or NaN entry,
    and an or over the entries vectorizes (a sum would be one long chain of additions)."""
    bad = False
    for i in range(size):
        y = x[i] * 0.0
        bad = bad | (y != y)
    return not bad


@jitable
def swap_back(state, size):
    """Undo a guarded sample: the state it started from (``state[size:2 size]``) back in
    place, and what the sample made of it kept there (for the error message)."""
    for i in range(size):
        x = state[i]
        state[i] = state[size + i]
        state[size + i] = x


def controller_sample(
    mode,
    t,
    q,
    dq,
    law,
    ref_kind,
    n_gains,
    n_terms,
    consts,
    state,
    rng,
):
    """One control sample, or a part of it, on the controller's buffers (docs/model.md §4).

    The statements of the control sample of :func:`robosmc.sim.loop.advance`, in its
    order: the dq estimator (:func:`~robosmc.sim.stages.measure`), the reference, the
    law's part (:func:`~robosmc.control.laws.law_sample`: the errors
    ``e = q_m - q_ref``, ``de = dq_m - dq_ref``, the law started at the first sample after
    a reset, one step over the control period, ``ddq_cmd = ddq_ref + w``), the nominal
    inverse dynamics ``tau = M0 ddq_cmd + C0 dq_m + G0`` (docs/model.md §3.1), the torque
    limit (:func:`~robosmc.sim.stages.actuate`).

    Parameters
    ----------
    mode : int
        ``MODE_STEP``: the whole sample, the analytic arm ``robot_nom`` compiled in;
        ``MODE_LAW``: up to ``ddq_cmd``; the caller then computes the inverse dynamics and
        ends the sample with :func:`controller_torque`. Plus ``MODE_GUARD``: the state is
        kept in ``state[size:2 size]`` first (``size = state_size(n)``), and a sample that
        leaves any entry of it non-finite (the torque, ``w``, the law's states) is undone:
        ``CALL_OUTPUT_NONFINITE``, the state as before the call, what the sample made of
        it in ``state[size:2 size]`` (with ``MODE_LAW``, :func:`controller_torque`
        checks and undoes the whole sample).
    t : float
        Time of the measurement [s].
    q, dq : array (n,)
        The measurement, as the sensor gives it (any strides).
    law : int
        The law's id (:mod:`robosmc.control.laws`).
    ref_kind : int
        The reference's kind (:mod:`robosmc.references`).
    n_gains, n_terms : int
        Columns of the packed gains; terms per joint of the reference.
    consts : array
        The run-constant inputs (:func:`constant_views`).
    state : array
        The controller's state (:func:`state_views`).
    rng : array
        A generator state (:mod:`robosmc.rng`), unused: the controller draws no noise.

    Returns
    -------
    int
        ``CALL_OK``, or why the call was refused, before anything was written (or, for
        ``CALL_OUTPUT_NONFINITE``, with everything undone).
    """
    n = q.shape[0]
    views = constant_views(consts, n, n_gains, n_terms)
    sensing, actuation, ref_offset, ref_terms, P, robot_nom = views
    z, aux, rows, sens, act, scalars = state_views(state, n)
    qm = rows[C_QM]
    dqm = rows[C_DQM]
    q_ref = rows[C_Q_REF]
    dq_ref = rows[C_DQ_REF]
    ddq_ref = rows[C_DDQ_REF]
    e = rows[C_E]
    de = rows[C_DE]
    w = rows[C_W]
    ddq_cmd = rows[C_DDQ_CMD]
    tau_cmd = rows[C_TAU_CMD]
    tau = rows[C_TAU]
    z_now = z[0]
    z_next = z[1]
    t_control = consts[K_T_CONTROL]

    if not np.isfinite(t):
        return CALL_T_NONFINITE
    if check_state(q, dq, np.inf) != STATUS_OK:
        return CALL_NONFINITE
    if scalars[S_READY] == 0.0:
        return CALL_NOT_RESET
    c = int(scalars[S_COUNT])
    if t < scalars[S_T] or (t == scalars[S_T] and c > 0):
        return CALL_T_NOT_AFTER
    size = state_size(n)
    guard = mode >= MODE_GUARD
    if guard:
        for i in range(size):
            state[size + i] = state[i]
    scalars[S_GUARD] = 1.0 if guard else 0.0
    scalars[S_T] = t
    scalars[S_COUNT] = c + 1
    measure(sensing, c == 0, t_control, q, dq, rng, sens, qm, dqm)
    reference_into(ref_kind, ref_offset, ref_terms, t, q_ref, dq_ref, ddq_ref)
    law_sample(
        law, P, c == 0, t_control, qm, dqm, q_ref, dq_ref, ddq_ref, e, de, w, z_now, z_next, aux,
        ddq_cmd,
    )  # fmt: skip
    if (mode & MODE_LAW) != 0:
        return CALL_OK  # guarded, controller_torque checks the whole sample
    robot_inverse_dynamics(robot_nom, qm, dqm, ddq_cmd, tau_cmd)
    actuate(actuation, c == 0, tau_cmd, act, tau)
    if guard and not all_finite(state, size):
        swap_back(state, size)
        return CALL_OUTPUT_NONFINITE
    return CALL_OK


def controller_torque(tau_nom, consts, state, n_gains, n_terms):
    """End a control sample begun by ``controller_sample(MODE_LAW, …)``: the torque limit
    (:func:`~robosmc.sim.stages.actuate`) of the inverse dynamics ``tau_nom`` (n,) that
    the caller computed from the sample's ``q_m``, ``dq_m`` and ``ddq_cmd``.

    Returns ``CALL_OK``; for a sample begun with ``MODE_GUARD`` whose torque (or state) is
    not finite, ``CALL_OUTPUT_NONFINITE`` with the whole sample undone, as
    :func:`controller_sample` does.
    """
    n = tau_nom.shape[0]
    actuation = constant_views(consts, n, n_gains, n_terms)[1]
    _, _, rows, _, act, scalars = state_views(state, n)
    tau_cmd = rows[C_TAU_CMD]
    for i in range(n):
        tau_cmd[i] = tau_nom[i]
    actuate(actuation, scalars[S_COUNT] == 1.0, tau_cmd, act, rows[C_TAU])
    size = state_size(n)
    if scalars[S_GUARD] != 0.0 and not all_finite(state, size):
        swap_back(state, size)
        return CALL_OUTPUT_NONFINITE
    return CALL_OK


controller_sample_jit = compile_kernel(controller_sample)
controller_torque_jit = compile_kernel(controller_torque)
# For Python callers: a plugin law's id (argument 4) gets its own compiled sample (LawKernel).
controller_sample_law = law_kernel(controller_sample_jit, 4)


def entry_point(dispatcher: Any, args: tuple) -> Any:
    """The compiled entry of ``dispatcher`` for the types of ``args`` (called once before).

    Calling it skips numba's type dispatch (about a microsecond per call); it checks no
    types, so every call must pass arguments of exactly these types.
    """
    if isinstance(dispatcher, LawKernel):
        entry = dispatcher.entry(args)
        if entry is not dispatcher.dispatcher:
            return entry  # a plugin law's compiled entry
        dispatcher = entry
    key = tuple(typeof(a) for a in args)
    for signature, compiled in dispatcher.overloads.items():
        if tuple(signature) == key:
            return compiled.entry_point
    return dispatcher  # pragma: no cover - numba compiled it under other types

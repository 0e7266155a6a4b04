"""The controller's control sample, compiled: the kernels :class:`robosmc.Controller` steps.

One small kernel, :func:`controller_sample`, calls the very functions
:func:`robosmc.sim.loop.advance` calls at a control sample — the dq estimator
(:func:`robosmc.sim.stages.measure`), the reference (:func:`~robosmc.references.reference_into`),
the law's part of the sample (:func:`~robosmc.control.laws.law_sample`: the errors,
``law_init`` / ``law_step``, the acceleration command), the nominal inverse dynamics of the
analytic arm (:func:`~robosmc.robots.dispatch.robot_inverse_dynamics`), the torque limit
(:func:`robosmc.sim.stages.actuate`) — and the loop's state check
(:func:`~robosmc.sim.loop.check_state`); for a torque-level law, the nominal terms
(:func:`~robosmc.robots.dispatch.nominal_terms`) and the law's torque
(:func:`~robosmc.control.laws.law_torque_sample`) in place of the acceleration command and
the inverse dynamics. Any other nominal robot's inverse dynamics (or nominal terms) run
between that kernel and a second one that ends the sample (:func:`controller_torque`):
``pinocchio.rnea`` into the nominal model's own data, as in the door loop of
:mod:`robosmc.sim.doors`, or the robot's ``inverse_dynamics_into``.

The kernels work on two flat buffers: the run's constants (:func:`pack_constants`, read
through :func:`constant_views`) and the controller's state (:func:`state_views`, of
:func:`state_size` entries: a snapshot is one copy). :func:`split_stages` splits a run's
hardware stages at the controller (:class:`StageSplit`, docs/controller.md).

:class:`ControlStep` holds one controller's buffers and the kernels' arguments, built from
a scenario and a nominal model, and runs the sample from Python (the guarded kernel, the
inverse dynamics outside it, the refusals). This is the engine's side of the controller:
:class:`robosmc.Controller` (the public object, a layer above, which checks its arguments
and steps a :class:`ControlStep`) and the MuJoCo loop (:mod:`robosmc.sim.mujoco_loop`,
which steps one from Python or calls the kernels on its buffers from its compiled loop)
share it; nothing here imports :mod:`robosmc.controller`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numba import typeof

from robosmc._jit import compile_kernel, jitable, kernel_codegen
from robosmc.config import DQ_ESTIMATORS, Scenario
from robosmc.control.laws import (
    STATE_WIDTH,
    LawKernel,
    law_is_torque,
    law_kernel,
    law_record,
    law_sample,
    law_torque_sample,
)
from robosmc.errors import NonFiniteTorque
from robosmc.references import reference_into
from robosmc.rng import RNG_STATE_SIZE
from robosmc.robots.base import Array
from robosmc.robots.dispatch import nominal_terms, robot_inverse_dynamics
from robosmc.robots.two_link import TwoLinkArm
from robosmc.sim.kernel_io import (
    DQ_EXACT_WEIGHTS,
    NO_JOINTS,
    Actuation,
    RunInputs,
    Sensing,
    pack,
)
from robosmc.sim.loop import STATUS_OK, check_state
from robosmc.sim.stages import ACTUATOR_ROWS, SENSOR_ROWS, SLOTS, actuate, measure

# What one call of the kernel does; MODE_GUARD (a bit added to either): check the
# sample's output and undo the sample where it is not finite (ControlStep.step).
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
    C_C0,
    C_G0,
) = range(13)
C_TERMS = 13  # 3 rows: the scratch of robosmc.robots.dispatch.nominal_terms
N_ROWS = C_TERMS + 3
C_M0 = N_ROWS  # then n rows: a torque-level law's nominal mass matrix M0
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

    ``controller_sensing`` / ``controller_actuation``: what :class:`robosmc.Controller`
    runs (the dq estimator; the torque limit); ``sensor`` / ``actuator``: what the sensor
    and the plant do around it (noise, encoder, measurement delay; transport delay, motor
    lag, rate limit, and the motor's own saturation at the same limit). Records of
    :mod:`robosmc.sim.kernel_io` for :func:`robosmc.sim.stages.measure` and
    :func:`robosmc.sim.stages.actuate`: a loop that applies ``sensor`` to the plant's
    state before :meth:`robosmc.Controller.step` and ``actuator`` to its torque after it
    closes the loop of :func:`robosmc.simulate`.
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
        noise_std=zeros[0:2],
        on=consts[K_ESTIMATOR_ON] != 0.0,
        resolution=zeros[2:],
        delay=0,
        dq_weights=consts[K_DQ_WEIGHTS:N_HEAD],
        lowpass=consts[K_LOWPASS],
        levant=consts[K_LEVANT : K_LEVANT + 3],
        rows=SLOTS,
        draw_always=False,
    )
    actuation = Actuation(
        tau_max=tau_max, filter_alpha=0.0, on=False, delay=0, rate_step=zeros[0:0], rows=SLOTS
    )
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
    law's [s, d_hat], ``rows`` (N_ROWS + n, n) the vectors of a control sample (from row
    ``C_M0`` on, a torque-level law's M0), ``sens``
    (SENSOR_ROWS, n) and ``act`` (ACTUATOR_ROWS, n) the state of the dq estimator and of
    the torque limit (:mod:`robosmc.sim.stages`), ``scalars`` (N_SCALARS,) the flag, the
    count of control samples and the time of the last call.
    """
    o = 0
    z = state[o : o + 2 * n * STATE_WIDTH].reshape((2, n, STATE_WIDTH))
    o += 2 * n * STATE_WIDTH
    aux = state[o : o + 2 * n].reshape((n, 2))
    o += 2 * n
    rows = state[o : o + (N_ROWS + n) * n].reshape((N_ROWS + n, n))
    o += (N_ROWS + n) * n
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
    rows = N_ROWS + n + SENSOR_ROWS + ACTUATOR_ROWS
    return 2 * n * STATE_WIDTH + 2 * n + rows * n + N_SCALARS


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
    limit (:func:`~robosmc.sim.stages.actuate`). For a torque-level law, the nominal terms
    at the measurement and the law's torque in place of ``ddq_cmd`` and the inverse
    dynamics.

    Parameters
    ----------
    mode : int
        ``MODE_STEP``: the whole sample, the analytic arm ``robot_nom`` compiled in;
        ``MODE_LAW``: up to ``ddq_cmd`` (a torque-level law: up to the reference); the
        caller then computes the inverse dynamics (the nominal terms) and ends the sample
        with :func:`controller_torque`. Plus ``MODE_GUARD``: the state is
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
    ref = rows[C_Q_REF : C_Q_REF + 3]  # q_ref, dq_ref, ddq_ref: consecutive rows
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
    if law_is_torque(law):
        if (mode & MODE_LAW) != 0:
            return CALL_OK  # the caller's nominal terms, then controller_torque
        M0 = rows[C_M0 : C_M0 + n]
        nominal_terms(robot_nom, qm, dqm, rows[C_TERMS : C_TERMS + 3], M0, rows[C_C0], rows[C_G0])
        law_torque_sample(
            law, P, c == 0, t, t_control, qm, dqm, ref, e, de, w, M0, rows[C_C0], rows[C_G0],
            z_now, z_next, aux, tau_cmd,
        )  # fmt: skip
    else:
        law_sample(
            law, P, c == 0, t_control, qm, dqm, q_ref, dq_ref, ddq_ref, e, de, w, z_now, z_next,
            aux, ddq_cmd,
        )  # fmt: skip
        if (mode & MODE_LAW) != 0:
            return CALL_OK  # guarded, controller_torque checks the whole sample
        robot_inverse_dynamics(robot_nom, qm, dqm, ddq_cmd, tau_cmd)
    actuate(actuation, c == 0, tau_cmd, act, tau)
    if guard and not all_finite(state, size):
        swap_back(state, size)
        return CALL_OUTPUT_NONFINITE
    return CALL_OK


def controller_torque(law, tau_nom, consts, state, n_gains, n_terms):
    """End a control sample begun by ``controller_sample(MODE_LAW, …)``: the torque limit
    (:func:`~robosmc.sim.stages.actuate`) of the inverse dynamics ``tau_nom`` (n,) that
    the caller computed from the sample's ``q_m``, ``dq_m`` and ``ddq_cmd``; for a
    torque-level law ``law``, of the law's torque from the nominal terms the caller wrote
    into the state's rows ``C_M0 …``, ``C_C0``, ``C_G0`` (``tau_nom`` unused).

    Returns ``CALL_OK``; for a sample begun with ``MODE_GUARD`` whose torque (or state) is
    not finite, ``CALL_OUTPUT_NONFINITE`` with the whole sample undone, as
    :func:`controller_sample` does.
    """
    n = tau_nom.shape[0]
    views = constant_views(consts, n, n_gains, n_terms)
    actuation, P = views[1], views[4]
    z, aux, rows, _, act, scalars = state_views(state, n)
    tau_cmd = rows[C_TAU_CMD]
    first = scalars[S_COUNT] == 1.0
    if law_is_torque(law):
        law_torque_sample(
            law, P, first, scalars[S_T], consts[K_T_CONTROL], rows[C_QM], rows[C_DQM],
            rows[C_Q_REF : C_Q_REF + 3], rows[C_E], rows[C_DE], rows[C_W],
            rows[C_M0 : C_M0 + n], rows[C_C0], rows[C_G0], z[0], z[1], aux, tau_cmd,
        )  # fmt: skip
    else:
        for i in range(n):
            tau_cmd[i] = tau_nom[i]
    actuate(actuation, first, tau_cmd, act, rows[C_TAU])
    size = state_size(n)
    if scalars[S_GUARD] != 0.0 and not all_finite(state, size):
        swap_back(state, size)
        return CALL_OUTPUT_NONFINITE
    return CALL_OK


controller_sample_jit = compile_kernel(controller_sample)
controller_torque_jit = compile_kernel(controller_torque)
# For Python callers: a plugin law's id (argument 4, 0) gets its own compiled kernel
# (LawKernel).
controller_sample_law = law_kernel(controller_sample_jit, 4)
controller_torque_law = law_kernel(controller_torque_jit, 0)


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


_GUARDED_STEP = MODE_STEP | MODE_GUARD
_GUARDED_LAW = MODE_LAW | MODE_GUARD


def _read_only(view: Array) -> Array:
    out = view.view()
    out.flags.writeable = False
    return out


def _values(x: Any) -> list[float]:
    return [float(v) for v in np.ravel(x)]


class ControlStep:
    """One controller's buffers and kernel arguments, and its control sample run from Python.

    Built from a scenario and the controller's model of the robot: the run's constants
    (:func:`pack_constants`), one state buffer (:func:`state_views`, ``2 state_size(n)``
    entries: the live state, then the copy a guarded sample keeps), the fixed arguments of
    :func:`controller_sample` and :func:`controller_torque`, and where the nominal inverse
    dynamics run: compiled in (the analytic arm), Pinocchio's ``rnea`` into the model's own
    data, or the robot's ``inverse_dynamics_into``, between the two kernels.
    :class:`robosmc.Controller` steps one (:meth:`step`) once it has checked its arguments;
    the MuJoCo loop (:mod:`robosmc.sim.mujoco_loop`) steps one from Python, or hands its
    buffers and :attr:`fixed` to its compiled loop, which calls the same kernels.

    Parameters
    ----------
    scenario : Scenario
        The run whose controller this is (packed by :func:`robosmc.sim.kernel_io.pack`).
    nominal : robot
        The controller's model, of the scenario's size: a
        :class:`~robosmc.robots.two_link.TwoLinkArm` (compiled in), a robot with
        ``dynamics_views`` (Pinocchio: ``rnea``), or any object with ``n`` and
        ``inverse_dynamics_into(q, dq, ddq, out)``.

    Attributes
    ----------
    n : int
        Degrees of freedom.
    nominal : robot
        The controller's model.
    law : Law
        The law's record (:mod:`robosmc.control.laws`).
    tag : float
        ``1 + the law's id``: the tag of its snapshots (``S_LAW``).
    split : StageSplit
        The scenario's hardware stages split at the controller (:func:`split_stages`).
    t_control : float
        The control period ``control_every · dt`` [s].
    size : int
        ``state_size(n)``: entries of a snapshot.
    buffer : array (2 size,)
        The state (:func:`state_views`), then the copy a guarded sample keeps.
    live : array (size,)
        The state, a view of ``buffer``.
    scalars : array (N_SCALARS,)
        The state's scalars (``S_READY`` …), a view of ``buffer``.
    tau, w, q_ref, dq_ref, ddq_ref, q_measured, dq_measured : array (n,)
        Read-only views of the latest sample's torque, outer command, reference and
        measurement (dq after the estimator).
    s, d_hat : array (n,) or None
        Read-only views of the sliding variable and the disturbance estimate; None for a
        law without them.
    ddq_cmd : array (n,)
        The acceleration command, the input of the nominal inverse dynamics.
    tau_nom : array (n,)
        Where the inverse dynamics computed outside the kernel go: the rnea data's torque,
        or the state's row ``C_TAU_CMD``.
    rnea : tuple or None
        ``(pinocchio.rnea, model, data)`` for a Pinocchio model.
    inverse : callable or None
        ``nominal.inverse_dynamics_into`` for any other robot but the analytic arm.
    compiled_in : bool
        The inverse dynamics are compiled into the kernel (neither ``rnea`` nor
        ``inverse``).
    outside : callable or None
        What runs between the two kernels where the inverse dynamics are not compiled in:
        ``rnea`` or ``inverse`` into ``tau_nom`` (an acceleration-level law), or, for a
        torque-level law, :func:`~robosmc.robots.dispatch.nominal_terms` of the nominal
        model into the state's rows ``C_M0 …``, ``C_C0``, ``C_G0``; None where compiled in.
    fixed : tuple
        The arguments of :func:`controller_sample` after ``mode, t, q, dq``: ``(law,
        ref_kind, n_gains, n_terms, consts, buffer, rng)``.
    torque_args : tuple
        The arguments of :func:`controller_torque`: ``(law, tau_nom, consts, buffer,
        n_gains, n_terms)``.
    kernel, torque : callable
        The two kernels as :meth:`step` calls them: their dispatchers, then, from
        :meth:`warm_up` on, their compiled entry points (:func:`entry_point`).
    fast : bool
        Whether :meth:`warm_up` has run.

    Examples
    --------
    >>> import numpy as np, robosmc
    >>> from robosmc.robots.build import build_robots
    >>> scenario = robosmc.paper_scenario("stismc")
    >>> control = ControlStep(scenario, build_robots(scenario.robot)[1])
    >>> q0, dq0 = np.array([1.0, 1.5]), np.zeros(2)
    >>> control.reset(0.0, q0, dq0)
    >>> control.step(0.0, q0, dq0)
    >>> control.compiled_in, control.tau.shape
    (True, (2,))
    """

    __slots__ = (
        "buffer",
        "compiled_in",
        "d_hat",
        "ddq_cmd",
        "ddq_ref",
        "dq_measured",
        "dq_ref",
        "fast",
        "fixed",
        "inverse",
        "kernel",
        "law",
        "live",
        "n",
        "nominal",
        "outside",
        "q_measured",
        "q_ref",
        "rnea",
        "s",
        "scalars",
        "size",
        "split",
        "t_control",
        "tag",
        "tau",
        "tau_nom",
        "torque",
        "torque_args",
        "w",
    )

    def __init__(self, scenario: Scenario, nominal: Any) -> None:
        inp = pack(scenario, robots=(nominal, nominal))
        self.split = split_stages(inp)
        self.law = law_record(scenario.controller.name)
        n = self.n = inp.n
        self.nominal = nominal
        # One buffer holds every piece of state, so that a snapshot is one copy; the
        # kernel keeps the state a step starts from after it (MODE_GUARD).
        self.size = state_size(n)
        self.buffer = np.zeros(2 * self.size)
        self.live = self.buffer[: self.size]
        self.tag = 1.0 + self.law.id
        _, aux, rows, _, _, self.scalars = state_views(self.buffer, n)
        self.scalars[S_LAW] = self.tag
        self.tau = _read_only(rows[C_TAU])
        self.w = _read_only(rows[C_W])
        self.q_ref, self.dq_ref = _read_only(rows[C_Q_REF]), _read_only(rows[C_DQ_REF])
        self.ddq_ref = _read_only(rows[C_DDQ_REF])
        self.q_measured, self.dq_measured = _read_only(rows[C_QM]), _read_only(rows[C_DQM])
        self.s = _read_only(aux[:, 0]) if self.law.has_sliding_variable else None
        self.d_hat = _read_only(aux[:, 1]) if self.law.has_estimate else None
        # The inverse dynamics: compiled in (the analytic arm), or between the two kernels.
        self.inverse: Any = None
        self.rnea: Any = None
        tau_nom = rows[C_TAU_CMD]
        if hasattr(nominal, "dynamics_views"):
            import pinocchio as pin

            model, data, tau_nom, _ = nominal.dynamics_views()
            self.rnea = (pin.rnea, model, data)
        elif not isinstance(nominal, TwoLinkArm):
            self.inverse = nominal.inverse_dynamics_into
        self.compiled_in = self.rnea is None and self.inverse is None
        consts, _, n_gains, n_terms = pack_constants(inp)
        self.ddq_cmd = rows[C_DDQ_CMD]
        self.tau_nom = tau_nom
        qm, dqm = self.q_measured, self.dq_measured
        self.outside: Callable[[], Any] | None = None
        if self.compiled_in:
            pass
        elif self.law.level == "torque":
            terms = (rows[C_TERMS : C_TERMS + 3], rows[C_M0 : C_M0 + n], rows[C_C0], rows[C_G0])
            self.outside = functools.partial(nominal_terms, nominal, qm, dqm, *terms)
        elif self.rnea is not None:
            rnea, model, data = self.rnea
            self.outside = functools.partial(rnea, model, data, qm, dqm, self.ddq_cmd)
        else:
            self.outside = functools.partial(self.inverse, qm, dqm, self.ddq_cmd, tau_nom)
        self.fixed = (
            inp.law,
            int(inp.signals.ref_kind),
            n_gains,
            n_terms,
            consts,
            self.buffer,
            np.zeros(RNG_STATE_SIZE, dtype=np.int64),
        )
        self.torque_args = (inp.law, tau_nom, consts, self.buffer, n_gains, n_terms)
        self.t_control = float(consts[K_T_CONTROL])
        self.kernel: Any = controller_sample_law
        self.torque: Any = controller_torque_law
        self.fast = False

    def clear(self, t: float) -> None:
        """Every state zero, ready to start at ``t`` [s]."""
        self.live[:] = 0.0
        self.scalars[S_LAW] = self.tag
        self.scalars[S_READY] = 1.0
        self.scalars[S_T] = t

    def reset(self, t: float, q: Array, dq: Array) -> None:
        """Start over at time ``t`` [s] (:meth:`clear`), after :meth:`warm_up` the first
        time; ``q``, ``dq`` (n,), finite, are the measurement it warms the kernels up on."""
        if not self.fast:
            self.warm_up(t, q, dq)
        self.clear(t)

    def warm_up(self, t: float, q: Array, dq: Array) -> None:
        """Compile (or load) the kernels and run a step and a refusal on a scratch state.

        The kernel is compiled for vectors of any strides, so that :meth:`step` can hand it
        any float64 vector of size n as it is. The state is left as it was.
        """
        saved = self.buffer.copy()
        strided = np.zeros((2, self.n, 2))[:, :, 0]  # the kernel's most general layout
        strided[0], strided[1] = q, dq
        args = (MODE_LAW, t, strided[0], strided[1], *self.fixed)
        try:
            with kernel_codegen():
                controller_sample_law(*args)
                if not self.compiled_in:
                    controller_torque_law(*self.torque_args)
            self.kernel = entry_point(controller_sample_law, args)
            if not self.compiled_in:
                self.torque = entry_point(controller_torque_law, self.torque_args)
            self.fast = True
            self.clear(t)
            try:
                self.step(t, strided[0], strided[1])
            except NonFiniteTorque:  # a measurement that overflows: refused at the real step
                pass
        finally:
            self.buffer[:] = saved

    def step(self, t: float, q: Array, dq: Array) -> None:
        """One guarded control sample at time ``t`` [s] for the measurement ``q``, ``dq``.

        The kernel with ``MODE_GUARD`` (the whole sample, or up to ``ddq_cmd``, then
        :attr:`outside` and :func:`controller_torque`); the torque is then in
        :attr:`tau`. Called as it is from :meth:`robosmc.Controller.step`, which checks
        the arguments first: ``t`` a float, ``q``, ``dq`` float64 vectors of size n (any
        strides), after :meth:`warm_up`.

        Raises
        ------
        ValueError, RuntimeError, NonFiniteTorque
            A refused call (:meth:`refusal`), the state unchanged; what the nominal model
            raises passes through, the sample undone.
        """
        if self.compiled_in:
            code = self.kernel(_GUARDED_STEP, t, q, dq, *self.fixed)
        else:
            code = self.kernel(_GUARDED_LAW, t, q, dq, *self.fixed)
            if code == CALL_OK:
                try:
                    self.outside()  # type: ignore[misc]
                except BaseException:  # the nominal model raised: undo the sample
                    swap_back(self.buffer, self.size)
                    raise
                code = self.torque(*self.torque_args)
        if code != CALL_OK:
            raise self.refusal(code, t, q, dq)

    def refusal(self, code: int, t: float, q: Array, dq: Array) -> Exception:
        """The error of a call refused with ``code`` (``CALL_…``), naming what was wrong.

        ``ValueError`` for a measurement or a time not finite, or a time not after the
        previous sample's; :class:`~robosmc.errors.NonFiniteTorque` for a sample whose
        output was not finite (read from what it made of the state, kept after the state
        it restored); ``RuntimeError`` for a sample before any reset.
        """
        if code == CALL_NONFINITE:
            name, x = ("q", q) if not np.all(np.isfinite(q)) else ("dq", dq)
            return ValueError(f"{name} must be finite, got {_values(x)}")
        if code == CALL_T_NOT_AFTER:
            last = self.scalars[S_T]
            return ValueError(f"t must increase from one step to the next: got {t} after {last}")
        if code == CALL_T_NONFINITE:
            return ValueError(f"t must be finite, got {t}")
        if code == CALL_OUTPUT_NONFINITE:
            return self._overflow(t, q, dq)
        return RuntimeError("step before reset: call reset(t, q, dq) first")

    def _overflow(self, t: float, q: Array, dq: Array) -> NonFiniteTorque:
        """The error of a refused sample, from what it made of the state."""
        kept = self.buffer[self.size :]
        z, aux, rows, _, _, _ = state_views(kept, self.n)
        candidates = [("tau", rows[C_TAU]), ("tau_cmd", rows[C_TAU_CMD])]
        candidates += [("ddq_cmd", rows[C_DDQ_CMD]), ("w", rows[C_W])]
        candidates += [("s", aux[:, 0]), ("d_hat", aux[:, 1]), ("the law's state", z)]
        candidates += [("dq_measured", rows[C_DQM]), ("the state", kept)]
        name, value = next(c for c in candidates if not np.all(np.isfinite(c[1])))
        return NonFiniteTorque(t, q.copy(), dq.copy(), name, value.copy())

"""The sampled-data loop of docs/model.md §4, written once.

:func:`advance` is plain Python in the numba subset. ``simulate(..., backend="python")``
calls it as it is (the readable path, which also accepts any robot object with ``*_into``
methods); ``backend="jit"`` calls :data:`advance_jit`, the same source compiled by numba
(the fast path); the batched engine (:mod:`robosmc.sim.batch`) calls it for each scenario
inside a kernel run on threads. ``tests/test_paths.py`` holds the paths together to 1e-12.

Timing (tested in ``tests/test_sim.py``):

* grid ``t_k = k dt``, ``k = 0 … N``; the controller runs at every ``control_every``-th
  sample, the first at ``t = 0``;
* at a control sample: measure (q, dq) (:func:`robosmc.sim.stages.measure`: noise, and
  where on encoder, delay, dq estimator), evaluate the reference, run the law
  (:func:`robosmc.control.laws.law_sample`), form ``tau = M0 (ddq_ref + w) + C0 dq + G0``
  — or, for a torque-level law, evaluate the nominal terms at the measurement
  (:func:`robosmc.robots.dispatch.nominal_terms`) and take the law's torque
  (:func:`robosmc.control.laws.law_torque_sample`) — and pass it through the actuator
  (:func:`robosmc.sim.stages.actuate`: delay, motor lag, rate limit, saturation); the
  law's states advance by forward Euler over the control period ``control_every · dt``;
* the torque is held (zero-order hold) while the plant advances by one classic RK4 step
  per sample, ``tau_ext`` evaluated at the stage times ``t_k``, ``t_k + dt/2``, ``t_{k+1}``,
  the joint friction (where on, :func:`robosmc.sim.stages.friction_sub`) at each stage's
  velocity (docs/model.md §7);
* per sample: the metrics' running sums (always) and, every ``record_every`` samples when
  traces are kept, the true q, dq, the reference, the applied tau, w, s, d_hat and the true
  lumped disturbance ``d = ddq - ddq_ref - w`` (acceleration units), ``ddq`` being the true
  plant acceleration at ``t_k`` — RK4's first stage.

Its inputs are the records of :mod:`robosmc.sim.kernel_io`, where every driver builds them.
The loop is resumable: every piece of per-run state lives in the ``State`` record, so a run
can be advanced block by block (``k_start``/``k_stop``); the batched engine does so to share
the reference and the disturbance, which depend on t only (``signals.ref_tab`` and
``signals.dist_tab``; empty tables mean "evaluate inline").
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from collections.abc import Callable

import numpy as np
from numba.extending import overload

from robosmc._jit import compile_kernel, jitable
from robosmc._vmath import count_mod
from robosmc.control.laws import (
    law_is_torque,
    law_kernel,
    law_sample,
    law_torque_sample,
    literal_is_torque,
)
from robosmc.disturbances import sinusoid_sum_into
from robosmc.metrics import metrics_update
from robosmc.references import reference_into
from robosmc.robots.dispatch import (
    nominal_terms,
    robot_forward_dynamics,
    robot_inverse_dynamics,
)
from robosmc.sim.stages import ACTUATOR_ROWS, SENSOR_ROWS, actuate, friction_sub, measure

STATUS_OK, STATUS_NONFINITE, STATUS_BOUND = 0, 1, 2
STATUS_ENGINE = 3  # a MuJoCo plant's engine error (robosmc.sim.mujoco_loop)
STATUS_REASONS = {
    STATUS_NONFINITE: "state became non-finite",
    STATUS_BOUND: "|q| or |dq| exceeded state_bound",
    STATUS_ENGINE: "the physics engine failed",
}
# Rows of the work buffer. Rows up to W_TAU_EXT carry state from one sample to the next,
# and so do the hardware stages' rows from W_SENSOR on (robosmc.sim.stages).
(
    W_Q,
    W_DQ,
    W_W,
    W_TAU,
    W_TAU_EXT,
    W_QM,
    W_DQM,
    W_Q_REF,
    W_DQ_REF,
    W_DDQ_REF,
    W_E,
    W_DE,
    W_DDQ_CMD,
    W_TAU_CMD,
    W_TAU_STAGE,
    W_TAU_EXT_HALF,
    W_TAU_EXT_NEXT,
    W_A1,
    W_A2,
    W_A3,
    W_A4,
    W_Q_S,
    W_DQ_S2,
    W_DQ_S3,
    W_DQ_S4,
    W_E_TRUE,
    W_EST_ERR,
    W_C0,
    W_G0,
) = range(29)
W_TERMS = 29  # 3 rows: the scratch of robosmc.robots.dispatch.nominal_terms
W_SENSOR = W_TERMS + 3  # SENSOR_ROWS rows: the state of robosmc.sim.stages.measure
W_ACTUATOR = W_SENSOR + SENSOR_ROWS  # ACTUATOR_ROWS rows: the state of stages.actuate
WORK_ROWS = W_ACTUATOR + ACTUATOR_ROWS
# Then n rows: the nominal mass matrix M0 of a torque-level law (rows W_M0 … W_M0 + n - 1).
W_M0 = WORK_ROWS


def work_rows(n: int) -> int:
    """Rows of the work buffer (WORK_ROWS, then M0's n rows) of an n-joint run."""
    return WORK_ROWS + n


# Signals of the record, second axis of ``rec`` (R, N_RECORDED, n).
RECORDED = ("q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d")
R_Q, R_DQ, R_Q_REF, R_DQ_REF, R_DDQ_REF, R_TAU, R_W, R_S, R_D_HAT, R_D = range(10)
N_RECORDED = 10


# What a caller knows of every sample of one call of advance (``hint``, a sum of these), as a
# constant: the batched engine's lanes (robosmc.sim.lanes) advance one sample per call, and
# know for all lanes at once whether it is a control sample, or the first or the last of the
# run. Branches on it fold away, so that the lanes' loop stores nothing under a mask (a
# masked store costs some ten times a plain one on x86). The numbers do not depend on it.
HINT_NONE = 0  # decide at each sample
HINT_CONTROL = 1  # every sample of the call is a control sample
HINT_HELD = 2  # none is: the torque is held
HINT_INNER = 4  # none is the first (k = 0) or the last (k = n_steps)


def stop_reason(status: int, bound: float) -> str:
    """Why the loop stopped, in words (status from :mod:`robosmc.sim.loop`)."""
    reason = STATUS_REASONS[int(status)]
    if status == STATUS_BOUND:
        reason += f" = {bound:g}"
    return reason


@jitable
def check_state(q, dq, bound):
    """0 if every entry of q and dq is finite and within ``bound``, else a status code.

    A non-finite entry (``STATUS_NONFINITE``) outranks one beyond the bound
    (``STATUS_BOUND``). Written without an early exit, so that the loop over the joints
    unrolls into straight-line code: the batched engine's lane loop
    (:func:`robosmc.sim.lanes.advance_lanes`) only vectorizes without inner loops.
    """
    bad = False
    far = False
    for i in range(q.shape[0]):
        bad = bad | (not np.isfinite(q[i])) | (not np.isfinite(dq[i]))
        far = far | (abs(q[i]) > bound) | (abs(dq[i]) > bound)
    if bad:
        return STATUS_NONFINITE
    if far:
        return STATUS_BOUND
    return STATUS_OK


def advance(
    law, P, plant, signals, grid, sensing, actuation, state, record, k_start, k_stop, hint
):  # fmt: skip
    """Process samples ``k_start <= k < k_stop`` of one closed-loop run (docs/model.md §4).

    Parameters (records of :mod:`robosmc.sim.kernel_io`; n joints, N = ``grid.n_steps``)
    ----------
    law, P : the law's id and its packed gains (n, P) (:mod:`robosmc.control.laws`).
    plant : Plant — the true robot (plant) and the nominal one (controller), packed two-link
        parameters or, in Python, any object with ``*_into`` dynamics methods; the initial
        state (used when ``k_start == 0``); the divergence bound on |q| and |dq|; the joint
        friction.
    signals : Signals — the reference (:mod:`robosmc.references`), the external torque table
        (n, K, 3) (:mod:`robosmc.disturbances`); ``ref_tab`` (3, n, k_stop - k_start) and
        ``dist_tab`` (2, n, k_stop - k_start: tau_ext at t_k + dt/2 and t_k+1) precomputed
        for the block, or empty to evaluate inline.
    grid : Grid — dt, N, the control period in samples, the first scored sample.
    sensing : Sensing — [q_std, dq_std] of the measurement noise; encoder, delay and dq
        estimator (:func:`robosmc.sim.stages.measure`).
    actuation : Actuation — delay, motor lag, rate limit and per-joint torque limit
        (:func:`robosmc.sim.stages.actuate`).
    state : State — the generator, the metric sums (n, ACC_WIDTH), the work rows
        (:func:`work_rows`, n), the law's [s, d_hat] and its state; carried from one call to
        the next.
    record : Record — every ``record.every``-th sample into ``record.rec`` (R, N_RECORDED, n);
        R = 0 keeps none.
    hint : int
        What the caller knows of every sample ``k_start <= k < k_stop`` (:data:`HINT_NONE`,
        or a sum of :data:`HINT_CONTROL` or :data:`HINT_HELD` and :data:`HINT_INNER`); the
        numbers do not depend on it, where it is true.

    Returns
    -------
    status : int
        ``STATUS_OK``, or why the run stopped (the offending state stays in ``state.work``).
    k_next : int
        The next sample to process (``k_stop`` unless the run stopped).
    """
    robot_true = plant.robot_true
    robot_nom = plant.robot_nom
    q0 = plant.q0
    dq0 = plant.dq0
    bound = plant.bound
    friction = plant.friction
    has_friction = plant.has_friction
    ref_kind = signals.ref_kind
    ref_offset = signals.ref_offset
    ref_terms = signals.ref_terms
    dist_terms = signals.dist_terms
    ref_tab = signals.ref_tab
    dist_tab = signals.dist_tab
    dt = grid.dt
    n_steps = grid.n_steps
    # >= 1 (the schema refuses less); said to LLVM too, so that it may hoist the divisions
    # by it out of the SIMD lanes' loop (a division it cannot prove safe stays behind a
    # zero check, and that branch stops the loop from vectorizing).
    control_every = max(grid.control_every, 1)
    first_scored = grid.first_scored
    rng = state.rng
    acc = state.acc
    work = state.work
    aux = state.aux
    z = state.z
    record_every = record.every
    rec = record.rec
    n = work.shape[1]  # a constant where work is a stack array (the batched engine)
    q = work[W_Q]
    dq = work[W_DQ]
    w = work[W_W]
    tau = work[W_TAU]
    tau_ext = work[W_TAU_EXT]
    qm = work[W_QM]
    dqm = work[W_DQM]
    q_ref = work[W_Q_REF]
    dq_ref = work[W_DQ_REF]
    ddq_ref = work[W_DDQ_REF]
    e = work[W_E]
    de = work[W_DE]
    ddq_cmd = work[W_DDQ_CMD]
    tau_cmd = work[W_TAU_CMD]
    tau_stage = work[W_TAU_STAGE]
    tau_ext_half = work[W_TAU_EXT_HALF]
    tau_ext_next = work[W_TAU_EXT_NEXT]
    a1 = work[W_A1]
    a2 = work[W_A2]
    a3 = work[W_A3]
    a4 = work[W_A4]
    q_s = work[W_Q_S]
    dq_s2 = work[W_DQ_S2]
    dq_s3 = work[W_DQ_S3]
    dq_s4 = work[W_DQ_S4]
    e_true = work[W_E_TRUE]
    est_err = work[W_EST_ERR]
    c0 = work[W_C0]
    g0 = work[W_G0]
    terms = work[W_TERMS : W_TERMS + 3]
    M0 = work[W_M0 : W_M0 + n]
    ref = work[W_Q_REF : W_Q_REF + 3]  # q_ref, dq_ref, ddq_ref: consecutive rows
    sens = work[W_SENSOR : W_SENSOR + SENSOR_ROWS]
    act = work[W_ACTUATOR : W_ACTUATOR + ACTUATOR_ROWS]
    z_now = z[0]
    z_next = z[1]
    hoisted_ref = ref_tab.shape[2] > 0
    hoisted_dist = dist_tab.shape[2] > 0
    keep = rec.shape[0] > 0
    torque_law = law_is_torque(law)  # a constant in a compiled loop
    t_control = dt * control_every
    h = 0.5 * dt

    if k_start == 0:
        for i in range(n):
            q[i] = q0[i]
            dq[i] = dq0[i]
            w[i] = 0.0
            tau[i] = 0.0
        sinusoid_sum_into(dist_terms, 0.0, tau_ext)

    status = STATUS_OK
    k_next = k_stop
    known = (hint & (HINT_CONTROL | HINT_HELD)) != 0
    inner = (hint & HINT_INNER) != 0
    # The samples since the last control sample, counted rather than divided at each one,
    # and not at all where the caller knows (a division in the SIMD lanes' loop is made
    # one lane at a time, and what follows from it is taken for a per-lane value).
    phase = 0 if known else count_mod(k_start, control_every)
    for k in range(k_start, k_stop):
        t = k * dt
        j = k - k_start
        if hoisted_ref:
            for i in range(n):
                q_ref[i] = ref_tab[0, i, j]
                dq_ref[i] = ref_tab[1, i, j]
                ddq_ref[i] = ref_tab[2, i, j]
        else:
            reference_into(ref_kind, ref_offset, ref_terms, t, q_ref, dq_ref, ddq_ref)

        at_control = (hint & HINT_CONTROL) != 0 or (not known and phase == 0)
        first = not inner and k == 0
        if at_control:
            measure(sensing, first, t_control, q, dq, rng, sens, qm, dqm)
            if torque_law:
                nominal_terms(robot_nom, qm, dqm, terms, M0, c0, g0)
                law_torque_sample(
                    law, P, first, t, t_control, qm, dqm, ref, e, de, w, M0, c0, g0, z_now,
                    z_next, aux, tau_cmd,
                )  # fmt: skip
            else:
                law_sample(
                    law, P, first, t_control, qm, dqm, q_ref, dq_ref, ddq_ref, e, de, w,
                    z_now, z_next, aux, ddq_cmd,
                )  # fmt: skip
                robot_inverse_dynamics(robot_nom, qm, dqm, ddq_cmd, tau_cmd)
            actuate(actuation, first, tau_cmd, act, tau)
        phase += 1
        phase = 0 if phase == control_every else phase

        # RK4 stage 1 at t_k: also the true acceleration that defines d.
        for i in range(n):
            tau_stage[i] = tau[i] + tau_ext[i]
        if has_friction:
            friction_sub(friction, dq, tau_stage)
        robot_forward_dynamics(robot_true, q, dq, tau_stage, a1)
        for i in range(n):
            e_true[i] = q[i] - q_ref[i]
            est_err[i] = aux[i, 1] - (a1[i] - ddq_ref[i] - w[i])
        metrics_update(acc, k, e_true, tau, est_err, k >= first_scored, first, at_control, grid)
        if keep and k % record_every == 0:
            r = k // record_every
            for i in range(n):
                rec[r, R_Q, i] = q[i]
                rec[r, R_DQ, i] = dq[i]
                rec[r, R_Q_REF, i] = q_ref[i]
                rec[r, R_DQ_REF, i] = dq_ref[i]
                rec[r, R_DDQ_REF, i] = ddq_ref[i]
                rec[r, R_TAU, i] = tau[i]
                rec[r, R_W, i] = w[i]
                rec[r, R_S, i] = aux[i, 0]
                rec[r, R_D_HAT, i] = aux[i, 1]
                rec[r, R_D, i] = a1[i] - ddq_ref[i] - w[i]
        if not inner and k == n_steps:
            break

        # RK4 stages 2-4 under the held torque.
        if hoisted_dist:
            for i in range(n):
                tau_ext_half[i] = dist_tab[0, i, j]
                tau_ext_next[i] = dist_tab[1, i, j]
        else:
            sinusoid_sum_into(dist_terms, (k + 0.5) * dt, tau_ext_half)
            sinusoid_sum_into(dist_terms, (k + 1) * dt, tau_ext_next)
        for i in range(n):
            q_s[i] = q[i] + h * dq[i]
            dq_s2[i] = dq[i] + h * a1[i]
            tau_stage[i] = tau[i] + tau_ext_half[i]
        if has_friction:
            friction_sub(friction, dq_s2, tau_stage)
        robot_forward_dynamics(robot_true, q_s, dq_s2, tau_stage, a2)
        for i in range(n):
            q_s[i] = q[i] + h * dq_s2[i]
            dq_s3[i] = dq[i] + h * a2[i]
        if has_friction:
            for i in range(n):
                tau_stage[i] = tau[i] + tau_ext_half[i]
            friction_sub(friction, dq_s3, tau_stage)
        robot_forward_dynamics(robot_true, q_s, dq_s3, tau_stage, a3)
        for i in range(n):
            q_s[i] = q[i] + dt * dq_s3[i]
            dq_s4[i] = dq[i] + dt * a3[i]
            tau_stage[i] = tau[i] + tau_ext_next[i]
        if has_friction:
            friction_sub(friction, dq_s4, tau_stage)
        robot_forward_dynamics(robot_true, q_s, dq_s4, tau_stage, a4)
        for i in range(n):
            q[i] += dt / 6.0 * (dq[i] + 2.0 * dq_s2[i] + 2.0 * dq_s3[i] + dq_s4[i])
            dq[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
            tau_ext[i] = tau_ext_next[i]
        status = check_state(q, dq, bound)
        if status != STATUS_OK:  # one exit from the loop: see check_state
            k_next = k + 1
            break
    return status, k_next


def _acceleration_only(func: Callable) -> Callable:
    """``func`` (:func:`advance`) with its torque-level branch folded away, as the kernels of
    an acceleration-level law compile it: numba types both branches of an ``if`` on a
    value, a constant one too, and the torque-level branch (the nominal terms, the law's
    torque) would cost every such kernel its compilation. The same source otherwise."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    fn = tree.body[0]
    assert isinstance(fn, ast.FunctionDef)
    folded = []

    class Fold(ast.NodeTransformer):
        def visit_If(self, node: ast.If) -> ast.AST | list[ast.stmt]:
            self.generic_visit(node)
            if isinstance(node.test, ast.Name) and node.test.id == "torque_law":
                folded.append(node)
                return node.orelse
            return node

    fn = Fold().visit(fn)
    if len(folded) != 1:  # pragma: no cover - the loop's shape changed
        raise RuntimeError("advance must branch once on torque_law")
    fn.name = f"{func.__name__}_acceleration"
    fn.decorator_list = []
    ast.increment_lineno(tree, func.__code__.co_firstlineno - 1)  # numba's messages: loop.py
    ast.fix_missing_locations(tree)
    namespace: dict[str, Callable] = {}
    exec(
        compile(tree, inspect.getsourcefile(func) or "<loop>", "exec"), func.__globals__, namespace
    )
    return namespace[fn.name]


advance_acceleration = _acceleration_only(advance)


@overload(advance, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _advance_typed(*args):
    """In a kernel: :func:`advance`, typed with literal arguments where the caller has them
    (:func:`robosmc._jit.jitable_literal`), without its torque-level branch unless the law
    (argument 0) is a torque-level plugin's literal id."""
    return advance if literal_is_torque(args[0]) else advance_acceleration


def _advance_kernel(
    law, P, plant, signals, grid, sensing, actuation, state, record, k_start, k_stop, hint
):  # fmt: skip
    return advance(
        law, P, plant, signals, grid, sensing, actuation, state, record, k_start, k_stop, hint
    )  # fmt: skip


# A law's id is argument 0: a plugin law runs its own compiled loop (LawKernel).
advance_jit = law_kernel(compile_kernel(_advance_kernel), 0)

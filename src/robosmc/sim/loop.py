"""The sampled-data loop of SPEC §4, written once.

:func:`sampled_data_loop` is plain Python in the numba subset. ``simulate(...,
backend="python")`` calls it as it is (the readable path, which also accepts any robot
object with ``*_into`` methods); ``backend="jit"`` calls :data:`sampled_data_loop_jit`,
the same source compiled by numba (the fast path). ``tests/test_paths.py`` holds the two
together to 1e-12.

Timing (tested in ``tests/test_sim.py``):

* grid ``t_k = k dt``, ``k = 0 … N``; the controller runs at every ``control_every``-th
  sample, the first at ``t = 0``;
* at a control sample: measure (q, dq) (+ noise), evaluate the reference, run the law, form
  ``tau = M0 (ddq_ref + w) + C0 dq + G0``, low-pass filter and clip it; the law's states
  advance by forward Euler over the control period ``control_every · dt``;
* the torque is held (zero-order hold) while the plant advances by one classic RK4 step
  per sample, ``tau_ext`` evaluated at the stage times ``t_k``, ``t_k + dt/2``, ``t_{k+1}``;
* recorded per sample: the true q, dq, the reference, the applied tau, w, s, d_hat and the
  true lumped disturbance ``d = ddq - ddq_ref - w`` (acceleration units), where ``ddq`` is
  the true plant acceleration at ``t_k`` — RK4's first stage.
"""

from __future__ import annotations

import numpy as np

from robosmc._jit import compile_kernel, jitable
from robosmc.control.laws import law_init, law_step
from robosmc.disturbances import sinusoid_sum_into
from robosmc.references import reference_into
from robosmc.robots.dispatch import robot_forward_dynamics, robot_inverse_dynamics

STATUS_OK, STATUS_NONFINITE, STATUS_BOUND = 0, 1, 2
WORK_ROWS = 25


def new_workspace(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scratch buffers ``(work, aux_buf, z_buf)`` for :func:`sampled_data_loop`."""
    return np.zeros((WORK_ROWS, n)), np.zeros((n, 2)), np.zeros((2, n, 3))


@jitable
def check_state(q, dq, bound):
    """0 if every entry of q and dq is finite and within ``bound``, else a status code."""
    status = 0
    for i in range(q.shape[0]):
        for x in (q[i], dq[i]):
            if not np.isfinite(x):
                return 1
            if abs(x) > bound:
                status = 2
    return status


def sampled_data_loop(
    robot_true,
    robot_nom,
    law,
    P,
    ref_kind,
    ref_offset,
    ref_terms,
    dist_terms,
    q0,
    dq0,
    dt,
    n_steps,
    control_every,
    noise,
    tau_max,
    filter_alpha,
    bound,
    rec_q,
    rec_dq,
    rec_q_ref,
    rec_dq_ref,
    rec_ddq_ref,
    rec_tau,
    rec_w,
    rec_s,
    rec_d_hat,
    rec_d,
    work,
    aux_buf,
    z_buf,
):
    """Run one closed loop and fill the ``rec_*`` arrays (each (n_steps + 1, n)).

    ``work`` (WORK_ROWS, n), ``aux_buf`` (n, 2) and ``z_buf`` (2, n, 3) are scratch buffers
    from :func:`new_workspace`: the loop allocates nothing, so the compiled kernel runs
    without numba's reference counting (``_nrt=False``).

    Returns
    -------
    status : int
        ``STATUS_OK``, or why the run stopped (non-finite state, state beyond ``bound``).
    k_last : int
        Index of the last recorded sample (``n_steps`` when the run completed).
    """
    n = q0.shape[0]
    q = work[0]
    dq = work[1]
    qm = work[2]
    dqm = work[3]
    q_ref = work[4]
    dq_ref = work[5]
    ddq_ref = work[6]
    e = work[7]
    de = work[8]
    w = work[9]
    ddq_cmd = work[10]
    tau_cmd = work[11]
    tau = work[12]
    tau_stage = work[13]
    tau_ext = work[14]
    tau_ext_half = work[15]
    tau_ext_next = work[16]
    a1 = work[17]
    a2 = work[18]
    a3 = work[19]
    a4 = work[20]
    q_s = work[21]
    dq_s2 = work[22]
    dq_s3 = work[23]
    dq_s4 = work[24]
    aux = aux_buf
    z = z_buf[0]
    z_next = z_buf[1]
    for i in range(n):
        q[i] = q0[i]
        dq[i] = dq0[i]
        w[i] = 0.0
        tau[i] = 0.0
    has_noise = noise.shape[0] > 0
    t_control = dt * control_every
    k_control = 0
    sinusoid_sum_into(dist_terms, 0.0, tau_ext)
    for k in range(n_steps + 1):
        t = k * dt
        reference_into(ref_kind, ref_offset, ref_terms, t, q_ref, dq_ref, ddq_ref)
        if k % control_every == 0:
            for i in range(n):
                qm[i] = q[i]
                dqm[i] = dq[i]
                if has_noise:
                    qm[i] += noise[k_control, i]
                    dqm[i] += noise[k_control, n + i]
                e[i] = qm[i] - q_ref[i]
                de[i] = dqm[i] - dq_ref[i]
            if k == 0:
                law_init(law, P, e, de, z)
            law_step(law, P, z, e, de, t_control, w, z_next, aux)
            z, z_next = z_next, z
            for i in range(n):
                ddq_cmd[i] = ddq_ref[i] + w[i]
            robot_inverse_dynamics(robot_nom, qm, dqm, ddq_cmd, tau_cmd)
            for i in range(n):
                if filter_alpha > 0.0:
                    tau[i] = filter_alpha * tau[i] + (1.0 - filter_alpha) * tau_cmd[i]
                else:
                    tau[i] = tau_cmd[i]
                if tau[i] > tau_max[i]:
                    tau[i] = tau_max[i]
                elif tau[i] < -tau_max[i]:
                    tau[i] = -tau_max[i]
            k_control += 1

        # RK4 stage 1 at t_k: also the true acceleration that defines d.
        for i in range(n):
            tau_stage[i] = tau[i] + tau_ext[i]
        robot_forward_dynamics(robot_true, q, dq, tau_stage, a1)
        for i in range(n):
            rec_q[k, i] = q[i]
            rec_dq[k, i] = dq[i]
            rec_q_ref[k, i] = q_ref[i]
            rec_dq_ref[k, i] = dq_ref[i]
            rec_ddq_ref[k, i] = ddq_ref[i]
            rec_tau[k, i] = tau[i]
            rec_w[k, i] = w[i]
            rec_s[k, i] = aux[i, 0]
            rec_d_hat[k, i] = aux[i, 1]
            rec_d[k, i] = a1[i] - ddq_ref[i] - w[i]
        if k == n_steps:
            break

        # RK4 stages 2-4 under the held torque.
        h = 0.5 * dt
        sinusoid_sum_into(dist_terms, (k + 0.5) * dt, tau_ext_half)
        sinusoid_sum_into(dist_terms, (k + 1) * dt, tau_ext_next)
        for i in range(n):
            q_s[i] = q[i] + h * dq[i]
            dq_s2[i] = dq[i] + h * a1[i]
            tau_stage[i] = tau[i] + tau_ext_half[i]
        robot_forward_dynamics(robot_true, q_s, dq_s2, tau_stage, a2)
        for i in range(n):
            q_s[i] = q[i] + h * dq_s2[i]
            dq_s3[i] = dq[i] + h * a2[i]
        robot_forward_dynamics(robot_true, q_s, dq_s3, tau_stage, a3)
        for i in range(n):
            q_s[i] = q[i] + dt * dq_s3[i]
            dq_s4[i] = dq[i] + dt * a3[i]
            tau_stage[i] = tau[i] + tau_ext_next[i]
        robot_forward_dynamics(robot_true, q_s, dq_s4, tau_stage, a4)
        for i in range(n):
            q[i] += dt / 6.0 * (dq[i] + 2.0 * dq_s2[i] + 2.0 * dq_s3[i] + dq_s4[i])
            dq[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
            tau_ext[i] = tau_ext_next[i]
        status = check_state(q, dq, bound)
        if status != STATUS_OK:
            # Record the offending state so the error message can show it.
            for i in range(n):
                rec_q[k + 1, i] = q[i]
                rec_dq[k + 1, i] = dq[i]
            return status, k + 1
    return STATUS_OK, n_steps


sampled_data_loop_jit = compile_kernel(sampled_data_loop)

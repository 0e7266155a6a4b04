"""Lanes: the batched engine's vectorized kernel, LANES scenarios per SIMD loop.

The scenarios of a batch are taken in groups of :data:`LANES`. For each sample of a block,
one loop over the lanes of a group calls the very loop of a single run
(:func:`robosmc.sim.loop.advance`) for that one sample; LLVM's loop vectorizer turns this
loop into SIMD code, several scenarios per instruction, the same arithmetic in every lane.
Nothing of the maths is written here: the law, the model, RK4 and the metrics are those of
``advance``, called on views of the lanes' state.

What makes the loop over lanes vectorizable:

* the lanes' state (work rows, law state, metric sums, noise generator) lives in stack
  arrays with the lane as the last, contiguous axis (:func:`robosmc._jit.stack_array`), so
  each row of every lane is one vector load or store, and LLVM knows the state aliases
  nothing else; the per-scenario constants (robot parameters, gains, initial state, limits)
  come in the same lane-last layout (:func:`to_lanes`);
* the loop body has no inner loop left: the first sample (k = 0), whose set-up evaluates the
  external torque by a loop over its terms, runs on its own before the lane loop; the
  shared reference and the external torque of each sample are read from one-row stack
  tables filled per sample (per lane when the scenarios' disturbances differ), so their
  sizes are constants; ``advance`` leaves its sample loop by a single exit and
  :func:`~robosmc.sim.loop.check_state` has no early return;
* the loop runs over all :data:`LANES` lanes, through a trip count LLVM knows to be a
  multiple of the vector width, so that no load of the loop is masked (the last group's
  padding lanes repeat the batch's last scenario, :func:`to_lanes`; their results are
  dropped);
* the features a batch does not use (noise, torque limits, filter, the sensing and
  actuation stages, friction) enter as constants, as in the scalar kernel; the hardware
  stages (:mod:`robosmc.sim.stages`) are branch-free in a scenario's parameters, so one
  compiled loop serves every combination of them;
* nothing is stored under a mask (a masked store costs some ten times a plain one): what
  the sample is in every lane (a control sample or a held one, neither the first nor the
  last) reaches ``advance`` as a constant (:data:`robosmc.sim.loop.HINT_CONTROL` …), by one
  vectorized loop per kind (:func:`_sample_lanes`); the first and last samples run apart,
  and a lane that stops is booked after the loop, only when one has.

Each lane computes exactly what a single run computes, in the same order (no fast-math, no
fused multiply-add), so a batch gives the same numbers bit for bit with or without lanes.
A lane whose run stops (non-finite state, or beyond ``state_bound``) keeps its status, time
and offending state; it is then held at rest (q = dq = 0) so that its arithmetic stays cheap
while the other lanes of its group go on.
"""

from __future__ import annotations

import numpy as np

from robosmc._jit import copy1, copy2, copy3, jitable_literal, stack_array
from robosmc.control.laws import STATE_WIDTH
from robosmc.disturbances import sinusoid_sum_into
from robosmc.metrics import ACC_WIDTH
from robosmc.rng import RNG_STATE_SIZE
from robosmc.robots.base import Array
from robosmc.robots.two_link import N_PARAMS
from robosmc.sim.kernel_io import Actuation, Plant, Record, Sensing, Signals, State
from robosmc.sim.loop import (
    HINT_CONTROL,
    HINT_HELD,
    HINT_INNER,
    HINT_NONE,
    N_RECORDED,
    W_DQ,
    W_Q,
    WORK_ROWS,
    advance,
)
from robosmc.sim.stages import FRICTION_ROWS, N_ESTIMATORS, SHORT_ROWS, SLOTS

LANES = 8  # scenarios per group: two AVX2 vectors of doubles, one AVX-512 vector
_LANE_BITS = LANES.bit_length() - 1  # LANES = 2 ** _LANE_BITS: a power of two
assert LANES == 1 << _LANE_BITS
MAX_GAINS = 8  # columns of a law's packed gains (n, P) that a lane holds
N_TWO_LINK = 2  # joints: the batched engine runs the analytic two-link arm
TWO_LINK_WORK_ROWS = WORK_ROWS + N_TWO_LINK  # robosmc.sim.loop.work_rows(N_TWO_LINK)
# Features of the loop that a batch compiles in only when one of its scenarios uses them;
# without them the loop's branches on the noise, the torque limits and the filter fold away.
# F_HARDWARE: the sensing and actuation stages (encoder, delays, dq estimator, rate limit;
# docs/model.md §7), each selected at run time by its parameters (one compiled loop for all);
# F_FRICTION: the plant's joint friction, at every RK4 stage. F_LONG_DELAY: with F_HARDWARE,
# some delay exceeds stages.SHORT_DELAY, and the delay lines shift and read all their rows
# (otherwise stages.SHORT_ROWS of them: delay_rows).
F_NOISE, F_LIMITS, F_FILTER, F_HARDWARE, F_FRICTION, F_LONG_DELAY = 1, 2, 4, 8, 16, 32


@jitable_literal
def delay_rows(features):
    """The rows of a delay line that a batch compiled for ``features`` shifts and reads."""
    return SLOTS if features & F_LONG_DELAY else SHORT_ROWS


def to_lanes(a: Array, lanes: int = LANES) -> Array:
    """``(B, ...)`` to the lane layout ``(G, ..., lanes)``, G = ceil(B / lanes).

    The last group's padding lanes repeat the batch's last scenario: they run a real
    scenario's arithmetic (finite, as cheap as any lane's), and their results are dropped.
    """
    a = np.asarray(a)
    groups = -(-a.shape[0] // lanes)
    padded = np.empty((groups * lanes, *a.shape[1:]), dtype=a.dtype)
    padded[: a.shape[0]] = a
    padded[a.shape[0] :] = a[-1]
    grouped = padded.reshape(groups, lanes, *a.shape[1:])
    return np.ascontiguousarray(np.moveaxis(grouped, 1, -1))


def from_lanes(a: Array, size: int) -> Array:
    """The inverse of :func:`to_lanes`: ``(G, ..., lanes)`` to ``(size, ...)``."""
    a = np.moveaxis(np.asarray(a), -1, 1)
    return np.ascontiguousarray(a.reshape(-1, *a.shape[2:])[:size])


@jitable_literal
def advance_lanes(
    law, features, g, P, plant, dist_terms, sensing, actuation, state, status, k_next, q_stop,
    signals, grid, k0, k1,
):  # fmt: skip
    """Advance the lanes of group ``g`` over the samples ``k0 <= k < k1`` of ``shared``.

    ``law`` and ``features`` are compile-time constants. ``P``, ``plant``, ``sensing``,
    ``actuation`` and ``state`` are the batch's records (:mod:`robosmc.sim.kernel_io`) with
    their arrays in the lane layout of :func:`to_lanes` (first axis the group, last the
    lane); ``dist_terms`` is (B, n, K, 3), ``status``, ``k_next`` (B,) and ``q_stop``
    (B, 2, n); ``signals`` the block's reference table and (when shared by every scenario)
    external-torque table, ``grid`` the time grid, ``k0 <= k < k1`` the block's samples.
    """
    robot_true, robot_nom = plant.robot_true, plant.robot_nom
    q0, dq0, bound = plant.q0, plant.dq0, plant.bound
    noise_std = sensing.noise_std
    tau_max, filter_alpha = actuation.tau_max, actuation.filter_alpha
    rng, acc, work, aux, z = state
    ref_tab, dist_tab = signals.ref_tab, signals.dist_tab
    dt = grid.dt
    n_lanes = min(LANES, status.shape[0] - g * LANES)  # the group's scenarios
    b0 = g * LANES
    live = 0
    for lane in range(n_lanes):
        if status[b0 + lane] == 0:
            live += 1
    if live == 0:
        return
    rt_s = stack_array(robot_true, (N_PARAMS, LANES))
    rn_s = stack_array(robot_nom, (N_PARAMS, LANES))
    P_s = stack_array(P, (N_TWO_LINK, MAX_GAINS, LANES))
    q0_s = stack_array(q0, (N_TWO_LINK, LANES))
    dq0_s = stack_array(dq0, (N_TWO_LINK, LANES))
    bound_s = stack_array(bound, (LANES,))
    w_s = stack_array(work, (TWO_LINK_WORK_ROWS, N_TWO_LINK, LANES))
    aux_s = stack_array(aux, (N_TWO_LINK, 2, LANES))
    z_s = stack_array(z, (2, N_TWO_LINK, STATE_WIDTH, LANES))
    acc_s = stack_array(acc, (N_TWO_LINK, ACC_WIDTH, LANES))
    # The generator's words as floats (the same integers, below 2^32): its step computes in
    # floats (robosmc.rng.uniform_next), so the lanes convert them once per block, not at
    # every draw.
    rng_s = stack_array(noise_std, (RNG_STATE_SIZE, LANES))
    noise_s = stack_array(noise_std, (2, LANES))
    limits_s = stack_array(tau_max, (N_TWO_LINK, LANES))
    alpha_s = stack_array(filter_alpha, (LANES,))
    friction_s = stack_array(plant.friction, (FRICTION_ROWS, N_TWO_LINK, LANES))
    resolution_s = stack_array(sensing.resolution, (N_TWO_LINK, LANES))
    s_delay_s = stack_array(sensing.delay, (LANES,))
    weights_s = stack_array(sensing.dq_weights, (N_ESTIMATORS, LANES))
    lowpass_s = stack_array(sensing.lowpass, (LANES,))
    levant_s = stack_array(sensing.levant, (3, LANES))
    a_delay_s = stack_array(actuation.delay, (LANES,))
    rate_s = stack_array(actuation.rate_step, (N_TWO_LINK, LANES))
    hardware = (features & F_HARDWARE) != 0
    friction = (features & F_FRICTION) != 0
    noisy = (features & F_NOISE) != 0  # every lane draws its noise (Sensing.draw_always)
    rows = delay_rows(features)
    status_s = stack_array(status, (LANES,))
    k_next_s = stack_array(k_next, (LANES,))
    st_s = stack_array(status, (LANES,))  # each lane's status and next sample, per sample
    kn_s = stack_array(k_next, (LANES,))
    q_stop_s = stack_array(q_stop, (2, N_TWO_LINK, LANES))
    ref_row = stack_array(ref_tab, (3, N_TWO_LINK, 1))
    dist_rows = stack_array(ref_tab, (2, N_TWO_LINK, LANES, 1))
    # Stand-ins for the features the batch does not use: constant indices, so that LLVM
    # folds their branches away (zero noise, infinite limits; alpha = 0 is a literal).
    no_noise = stack_array(noise_std, (2, 1))
    no_limits = stack_array(tau_max, (N_TWO_LINK, 1))
    for i in range(N_TWO_LINK):
        no_limits[i, 0] = np.inf
    no_terms = stack_array(dist_terms, (N_TWO_LINK, 0, 3))  # k >= 1: set-up code folds
    no_record = stack_array(ref_tab, (0, N_RECORDED, N_TWO_LINK))
    copy2(rt_s, robot_true[g], rt_s)
    copy2(rn_s, robot_nom[g], rn_s)
    for i in range(N_TWO_LINK):  # a law's gains fill the first P.shape[2] columns
        for c in range(min(P.shape[2], MAX_GAINS)):
            for lane in range(LANES):
                P_s[i, c, lane] = P[g, i, c, lane]
    copy2(q0_s, q0[g], q0_s)
    copy2(dq0_s, dq0[g], dq0_s)
    copy1(bound_s, bound[g], bound_s)
    copy3(w_s, work[g], w_s)
    copy3(aux_s, aux[g], aux_s)
    copy3(z_s[0], z[g, 0], z_s[0])
    copy3(z_s[1], z[g, 1], z_s[1])
    copy3(acc_s, acc[g], acc_s)
    if features & F_LIMITS:
        copy2(limits_s, tau_max[g], limits_s)
    if features & F_NOISE:
        copy2(rng_s, rng[g], rng_s)
        copy2(noise_s, noise_std[g], noise_s)
    if features & F_FILTER:
        copy1(alpha_s, filter_alpha[g], alpha_s)
    if features & F_FRICTION:
        copy3(friction_s, plant.friction[g], friction_s)
    if features & F_HARDWARE:
        copy2(resolution_s, sensing.resolution[g], resolution_s)
        copy1(s_delay_s, sensing.delay[g], s_delay_s)
        copy2(weights_s, sensing.dq_weights[g], weights_s)
        copy1(lowpass_s, sensing.lowpass[g], lowpass_s)
        copy2(levant_s, sensing.levant[g], levant_s)
        copy1(a_delay_s, actuation.delay[g], a_delay_s)
        copy2(rate_s, actuation.rate_step[g], rate_s)
    for lane in range(LANES):  # a padding lane repeats the group's last scenario
        status_s[lane] = status[b0 + min(lane, n_lanes - 1)]
        k_next_s[lane] = k_next[b0 + min(lane, n_lanes - 1)]

    shared_dist = dist_tab.shape[2] > 0
    # The vectorized loop runs over every lane, padding lanes too: its trip count, LANES,
    # is a run-time value to LLVM (a constant 8 would be unrolled before the vectorizer
    # sees the loop) whose three low bits it knows to be zero, so the vector loop needs
    # no remainder and loads its rows unmasked (over n_lanes, every load was masked).
    n_vec = ((n_lanes + LANES - 1) >> _LANE_BITS) << _LANE_BITS
    control_every = max(grid.control_every, 1)
    n_steps = grid.n_steps
    # The first and last samples' hint typed as a plain integer, as _sample_lanes' is: the
    # two call sites then share one compiled advance (a literal here compiled it twice,
    # about a second of the kernel's compile); LLVM still folds the constant after inlining.
    hint_none = np.int64(HINT_NONE)
    lanes_in = (
        P_s, rt_s, rn_s, q0_s, dq0_s, bound_s, friction_s, noise_s, no_noise, limits_s,
        no_limits, alpha_s, resolution_s, s_delay_s, weights_s, lowpass_s, levant_s,
        a_delay_s, rate_s,
    )  # fmt: skip
    lanes_state = (rng_s, acc_s, w_s, aux_s, z_s, status_s, k_next_s, q_stop_s, st_s, kn_s)
    for k in range(k0, k1):
        j = k - k0
        for a in range(3):
            for i in range(N_TWO_LINK):
                ref_row[a, i, 0] = ref_tab[a, i, j]
        for lane in range(LANES):
            if shared_dist:
                for i in range(N_TWO_LINK):
                    dist_rows[0, i, lane, 0] = dist_tab[0, i, j]
                    dist_rows[1, i, lane, 0] = dist_tab[1, i, j]
            else:
                terms = dist_terms[b0 + min(lane, n_lanes - 1)]
                sinusoid_sum_into(terms, (k + 0.5) * dt, dist_rows[0, :, lane, 0])
                sinusoid_sum_into(terms, (k + 1) * dt, dist_rows[1, :, lane, 0])
        # The first sample (the set-up) and the last (where the plant stops) on their own,
        # by a call site of advance apart, on purpose: the set-up's loop over the torque's
        # terms must not appear in the vectorized loop, and a shared helper taking the terms
        # as an argument keeps it there (measured: the loop is then not vectorized).
        if k == 0 or k == n_steps:
            for lane in range(LANES):
                noise_l = noise_s[:, lane] if features & F_NOISE else no_noise[:, 0]
                limits_l = limits_s[:, lane] if features & F_LIMITS else no_limits[:, 0]
                alpha_l = alpha_s[lane] if features & F_FILTER else 0.0
                st, kn = advance(
                    law,
                    P_s[:, :, lane],
                    Plant(
                        robot_true=rt_s[:, lane],
                        robot_nom=rn_s[:, lane],
                        q0=q0_s[:, lane],
                        dq0=dq0_s[:, lane],
                        bound=bound_s[lane],
                        friction=friction_s[:, :, lane],
                        has_friction=friction,
                    ),
                    Signals(
                        ref_kind=signals.ref_kind,
                        ref_offset=signals.ref_offset,
                        ref_terms=signals.ref_terms,
                        dist_terms=dist_terms[b0 + min(lane, n_lanes - 1)],
                        ref_tab=ref_row,
                        dist_tab=dist_rows[:, :, lane],
                    ),
                    grid,
                    Sensing(
                        noise_std=noise_l,
                        on=hardware,
                        resolution=resolution_s[:, lane],
                        delay=s_delay_s[lane],
                        dq_weights=weights_s[:, lane],
                        lowpass=lowpass_s[lane],
                        levant=levant_s[:, lane],
                        rows=rows,
                        draw_always=noisy,
                    ),
                    Actuation(
                        tau_max=limits_l,
                        filter_alpha=alpha_l,
                        on=hardware,
                        delay=a_delay_s[lane],
                        rate_step=rate_s[:, lane],
                        rows=rows,
                    ),
                    State(
                        rng=rng_s[:, lane],
                        acc=acc_s[:, :, lane],
                        work=w_s[:, :, lane],
                        aux=aux_s[:, :, lane],
                        z=z_s[:, :, :, lane],
                    ),
                    Record(every=1, rec=no_record),
                    k,
                    k + 1,
                    hint_none,
                )
                _stop_lane(st, kn, lane, status_s, k_next_s, q_stop_s, w_s)
            continue
        # The sample's kind is the same in every lane: told to advance as a constant, so
        # that its branches on it fold away (loop.HINT_*; masked stores otherwise).
        if k % control_every == 0:
            _sample_lanes(
                law, features, HINT_CONTROL | HINT_INNER, n_vec, k, grid, signals, ref_row,
                dist_rows, no_terms, no_record, lanes_in, lanes_state,
            )  # fmt: skip
        else:
            _sample_lanes(
                law, features, HINT_HELD | HINT_INNER, n_vec, k, grid, signals, ref_row,
                dist_rows, no_terms, no_record, lanes_in, lanes_state,
            )  # fmt: skip

    copy3(work[g], w_s, w_s)
    copy3(aux[g], aux_s, aux_s)
    copy3(z[g, 0], z_s[0], z_s[0])
    copy3(z[g, 1], z_s[1], z_s[1])
    copy3(acc[g], acc_s, acc_s)
    if features & F_NOISE:
        copy2(rng[g], rng_s, rng_s)
    for lane in range(n_lanes):
        if status_s[lane] != 0 and status[b0 + lane] == 0:
            status[b0 + lane] = status_s[lane]
            k_next[b0 + lane] = k_next_s[lane]
            for i in range(N_TWO_LINK):
                q_stop[b0 + lane, 0, i] = q_stop_s[0, i, lane]
                q_stop[b0 + lane, 1, i] = q_stop_s[1, i, lane]


@jitable_literal
def _sample_lanes(
    law, features, hint, n_vec, k, grid, signals, ref_row, dist_rows, no_terms, no_record,
    lanes_in, lanes_state,
):  # fmt: skip
    """Advance lanes ``0 <= lane < n_vec`` of a group by sample ``k``: the vectorized loop.

    ``hint`` (a constant: :data:`robosmc.sim.loop.HINT_CONTROL` or ``HINT_HELD``, with
    ``HINT_INNER``) says what sample ``k`` is in every lane. ``lanes_in`` and
    ``lanes_state`` are the group's stack arrays (:func:`advance_lanes`).
    """
    (
        P_s, rt_s, rn_s, q0_s, dq0_s, bound_s, friction_s, noise_s, no_noise, limits_s,
        no_limits, alpha_s, resolution_s, s_delay_s, weights_s, lowpass_s, levant_s,
        a_delay_s, rate_s,
    ) = lanes_in  # fmt: skip
    rng_s, acc_s, w_s, aux_s, z_s, status_s, k_next_s, q_stop_s, st_s, kn_s = lanes_state
    hardware = (features & F_HARDWARE) != 0
    friction = (features & F_FRICTION) != 0
    noisy = (features & F_NOISE) != 0  # every lane draws its noise (Sensing.draw_always)
    rows = delay_rows(features)
    for lane in range(n_vec):
        noise_l = noise_s[:, lane] if features & F_NOISE else no_noise[:, 0]
        limits_l = limits_s[:, lane] if features & F_LIMITS else no_limits[:, 0]
        alpha_l = alpha_s[lane] if features & F_FILTER else 0.0
        st, kn = advance(
            law,
            P_s[:, :, lane],
            Plant(
                robot_true=rt_s[:, lane],
                robot_nom=rn_s[:, lane],
                q0=q0_s[:, lane],
                dq0=dq0_s[:, lane],
                bound=bound_s[lane],
                friction=friction_s[:, :, lane],
                has_friction=friction,
            ),
            Signals(
                ref_kind=signals.ref_kind,
                ref_offset=signals.ref_offset,
                ref_terms=signals.ref_terms,
                dist_terms=no_terms,
                ref_tab=ref_row,
                dist_tab=dist_rows[:, :, lane],
            ),
            grid,
            Sensing(
                noise_std=noise_l,
                on=hardware,
                resolution=resolution_s[:, lane],
                delay=s_delay_s[lane],
                dq_weights=weights_s[:, lane],
                lowpass=lowpass_s[lane],
                levant=levant_s[:, lane],
                rows=rows,
                draw_always=noisy,
            ),
            Actuation(
                tau_max=limits_l,
                filter_alpha=alpha_l,
                on=hardware,
                delay=a_delay_s[lane],
                rate_step=rate_s[:, lane],
                rows=rows,
            ),
            State(
                rng=rng_s[:, lane],
                acc=acc_s[:, :, lane],
                work=w_s[:, :, lane],
                aux=aux_s[:, :, lane],
                z=z_s[:, :, :, lane],
            ),
            Record(every=1, rec=no_record),
            k,
            k + 1,
            hint,
        )
        st_s[lane] = st
        kn_s[lane] = kn
    # A lane that stops is booked after the loop, and only when one has: under a per-lane
    # condition in the loop, these stores would be masked stores at every sample.
    stops = 0
    for lane in range(n_vec):
        stops |= st_s[lane]
    if stops != 0:
        for lane in range(n_vec):
            _stop_lane(st_s[lane], kn_s[lane], lane, status_s, k_next_s, q_stop_s, w_s)


@jitable_literal
def _stop_lane(st, kn, lane, status_s, k_next_s, q_stop_s, w_s):
    """Record a lane's first stop (status, next sample, offending state); hold it at rest."""
    if st != 0:
        if status_s[lane] == 0:
            status_s[lane] = st
            k_next_s[lane] = kn
            for i in range(N_TWO_LINK):
                q_stop_s[0, i, lane] = w_s[W_Q, i, lane]
                q_stop_s[1, i, lane] = w_s[W_DQ, i, lane]
        for i in range(N_TWO_LINK):
            w_s[W_Q, i, lane] = 0.0
            w_s[W_DQ, i, lane] = 0.0

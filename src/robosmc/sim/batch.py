"""The batched engine: B scenarios of one controller in one compiled kernel, on threads.

Each scenario runs the very loop of a single run (:func:`robosmc.sim.loop.advance`), with the
same law, model and metric kernels; nothing is written a second time. By default (metrics
only) the scenarios run in groups of eight SIMD lanes (:mod:`robosmc.sim.lanes`); with
traces, or ``lanes=False``, one scenario at a time per thread (:func:`_batch_block`).
Both give the same numbers, bit for bit. What all scenarios
share — the reference and, when identical, the external torque, both functions of t only —
is evaluated once per block of samples and read from a table. Metrics accumulate in the
loop, so memory does not grow with the horizon; traces are optional and decimated
(``record_every``).

Scenarios of a batch may differ in the robot's parameters (true and nominal), the gains, the
disturbance (amplitude, frequency, any term), the initial state, the noise level and seed,
the torque limits and filter, and every hardware stage (friction, encoder, delays, dq
estimator, motor lag, rate limit; docs/model.md §7). They must share the controller, the
reference and the time grid (``dt``, ``t_final``, ``control_every``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numba
import numpy as np
from numba import literally

from robosmc._jit import (
    call_with_literals,
    compile_kernel,
    copy1,
    copy2,
    copy3,
    kernel_codegen,
    stack_array,
)
from robosmc.config import Scenario
from robosmc.control.laws import HAS_ESTIMATE, STATE_WIDTH, law_kernel
from robosmc.disturbances import sinusoid_sum_table_into
from robosmc.errors import ConfigError, SimulationDiverged
from robosmc.metrics import ACC_WIDTH, ALL_METRICS, N_METRICS, TABLE_METRICS, metrics_finalize
from robosmc.progress import Progress
from robosmc.references import reference_table_into
from robosmc.rng import RNG_STATE_SIZE
from robosmc.robots.base import Array
from robosmc.robots.two_link import TwoLinkArm
from robosmc.sim.kernel_io import (
    Actuation,
    Plant,
    Record,
    RunInputs,
    Sensing,
    Signals,
    State,
    new_record,
    new_state,
    pack,
    stack_inputs,
)
from robosmc.sim.lanes import (
    F_FILTER,
    F_FRICTION,
    F_HARDWARE,
    F_LIMITS,
    F_LONG_DELAY,
    F_NOISE,
    LANES,
    MAX_GAINS,
    N_TWO_LINK,
    TWO_LINK_WORK_ROWS,
    advance_lanes,
    delay_rows,
    from_lanes,
    to_lanes,
)
from robosmc.sim.loop import (
    HINT_NONE,
    RECORDED,
    STATUS_OK,
    W_DQ,
    W_Q,
    advance,
    stop_reason,
)
from robosmc.sim.stages import FRICTION_ROWS, N_ESTIMATORS, SHORT_DELAY, SLOTS

DEFAULT_BLOCK = 4096  # samples per block: the shared tables stay small, whatever T is
SINGLE_BLOCK = 512  # samples per block of a single run: its tables live on the stack
N_PACKED = len(TwoLinkArm().packed)  # the analytic arm's packed parameters


def _fill_tables(ref_kind, ref_offset, ref_terms, dist_terms, dt, k0, k1, ref_tab, dist_tab):
    """Reference at t_k and tau_ext at t_k + dt/2, t_k+1 for k0 <= k < k1, as the loop would.

    Columns ``0 … k1 - k0 - 1`` of the whole (C-contiguous) tables. Bit for bit the values
    the loop evaluates inline, with the loop over the samples innermost so that it
    vectorizes (:func:`~robosmc.references.reference_table_into`,
    :func:`~robosmc.disturbances.sinusoid_sum_table_into`). ``dist_tab`` empty: none.
    """
    rows = k1 - k0
    reference_table_into(ref_kind, ref_offset, ref_terms, dt, k0, rows, ref_tab)
    if dist_tab.shape[2] > 0:
        sinusoid_sum_table_into(dist_terms, dt, k0, 0.5, rows, dist_tab[0])
        sinusoid_sum_table_into(dist_terms, dt, k0, 1.0, rows, dist_tab[1])


_fill_tables_jit = compile_kernel(_fill_tables)


def _batch_block(
    law, features, b0, b1, P, plant, dist_terms, sensing, actuation, state, record, signals,
    grid, k0, k1, status, k_next,
):  # fmt: skip
    """``advance`` for the live scenarios ``b0 <= b < b1`` of a batch over ``k0 <= k < k1``.

    The per-scenario kernel, without the GIL (:func:`run_two_link_batch` runs the spans of
    its threads side by side, :func:`thread_spans`). ``law`` and ``features`` are
    compile-time constants (``numba.literally``): the kernel is compiled, and cached, once
    per law and set of features on first use, and the loop inside is specialised to them
    (:func:`robosmc._jit.jitable_literal`), with no law dispatch in the per-step work.
    ``P``, ``plant``, ``sensing``, ``actuation``, ``state`` and ``record`` are the batch's
    records with a leading axis B (:class:`~robosmc.sim.kernel_io.StackedInputs`);
    ``signals`` the block's tables, ``grid`` the time grid, ``status`` and ``k_next`` (B,)
    each scenario's. The scenario's per-run state (work
    rows, law state, metric sums, noise generator) is copied into fixed-size stack arrays
    for the block and back after it: the loop then has constant sizes and private memory,
    which LLVM keeps in registers. Features the batch does not use enter as constants (zero
    noise, infinite torque limits, no filter, no hardware stages), so their branches compile
    away. With ``F_HARDWARE`` every sensing and actuation stage runs (docs/model.md §7), on
    neutral parameters (no rounding, no delay, the exact dq) where a scenario does not use
    it, and with ``F_FRICTION`` the joint friction (a zero table where a scenario has none):
    those give the stage-free numbers.

    The stack arrays are allocated once, in the kernel's own frame, and each scenario
    fills every one it reads; the loop is the kernel's own code, not a call, so that LLVM
    optimizes the inlined call tree once (each compiled function is optimized whole).
    """
    literally(law)
    literally(features)
    w_s = stack_array(state.work, (TWO_LINK_WORK_ROWS, N_TWO_LINK))
    aux_s = stack_array(state.aux, (N_TWO_LINK, 2))
    z_s = stack_array(state.z, (2, N_TWO_LINK, STATE_WIDTH))
    acc_s = stack_array(state.acc, (N_TWO_LINK, ACC_WIDTH))
    rng_s = stack_array(state.rng, (RNG_STATE_SIZE,))
    noise_s = stack_array(sensing.noise_std, (2,))
    limits_s = stack_array(actuation.tau_max, (N_TWO_LINK,))
    friction_s = stack_array(plant.friction, (FRICTION_ROWS, N_TWO_LINK))
    resolution_s = stack_array(sensing.resolution, (N_TWO_LINK,))
    levant_s = stack_array(sensing.levant, (3,))
    weights_s = stack_array(sensing.dq_weights, (N_ESTIMATORS,))
    weights_s[0] = 1.0  # the exact dq, unless F_HARDWARE copies the scenario's weights
    rate_s = stack_array(actuation.rate_step, (N_TWO_LINK,))
    hardware = (features & F_HARDWARE) != 0
    friction = (features & F_FRICTION) != 0
    rows = delay_rows(features)
    for b in range(b0, b1):
        if status[b] != 0:
            continue
        copy2(w_s, state.work[b], w_s)
        copy2(aux_s, state.aux[b], aux_s)
        copy3(z_s, state.z[b], z_s)
        copy2(acc_s, state.acc[b], acc_s)
        if features & F_NOISE:
            copy1(rng_s, state.rng[b], rng_s)
            copy1(noise_s, sensing.noise_std[b], noise_s)
        if features & F_LIMITS:
            copy1(limits_s, actuation.tau_max[b], limits_s)
        else:
            for i in range(N_TWO_LINK):
                limits_s[i] = np.inf
        alpha = actuation.filter_alpha[b] if features & F_FILTER else 0.0
        if features & F_FRICTION:
            copy2(friction_s, plant.friction[b], friction_s)
        if features & F_HARDWARE:
            copy1(resolution_s, sensing.resolution[b], resolution_s)
            copy1(levant_s, sensing.levant[b], levant_s)
            copy1(weights_s, sensing.dq_weights[b], weights_s)
            copy1(rate_s, actuation.rate_step[b], rate_s)
        s_delay = sensing.delay[b] if features & F_HARDWARE else 0
        lowpass = sensing.lowpass[b] if features & F_HARDWARE else 0.0
        a_delay = actuation.delay[b] if features & F_HARDWARE else 0
        st, kn = advance(
            law,
            P[b],
            Plant(
                robot_true=plant.robot_true[b],
                robot_nom=plant.robot_nom[b],
                q0=plant.q0[b],
                dq0=plant.dq0[b],
                bound=plant.bound[b],
                friction=friction_s,
                has_friction=friction,
            ),
            Signals(
                ref_kind=signals.ref_kind,
                ref_offset=signals.ref_offset,
                ref_terms=signals.ref_terms,
                dist_terms=dist_terms[b],
                ref_tab=signals.ref_tab,
                dist_tab=signals.dist_tab,
            ),
            grid,
            Sensing(
                noise_std=noise_s,
                on=hardware,
                resolution=resolution_s,
                delay=s_delay,
                dq_weights=weights_s,
                lowpass=lowpass,
                levant=levant_s,
                rows=rows,
                draw_always=False,
            ),
            Actuation(
                tau_max=limits_s,
                filter_alpha=alpha,
                on=hardware,
                delay=a_delay,
                rate_step=rate_s,
                rows=rows,
            ),
            State(rng=rng_s, acc=acc_s, work=w_s, aux=aux_s, z=z_s),
            Record(every=record.every, rec=record.rec[b]),
            k0,
            k1,
            HINT_NONE,
        )
        copy2(state.work[b], w_s, w_s)
        copy2(state.aux[b], aux_s, aux_s)
        copy3(state.z[b], z_s, z_s)
        copy2(state.acc[b], acc_s, acc_s)
        if features & F_NOISE:
            copy1(state.rng[b], rng_s, rng_s)
        status[b] = st
        k_next[b] = kn


_batch_block_jit = compile_kernel(_batch_block)


def _batch_lanes(
    law, features, g0, g1, P, plant, dist_terms, sensing, actuation, state, status, k_next,
    q_stop, signals, grid, k0, k1,
):  # fmt: skip
    """Advance the groups ``g0 <= g < g1`` of :data:`~robosmc.sim.lanes.LANES` scenarios.

    The vectorized counterpart of :func:`_batch_block` (:mod:`robosmc.sim.lanes`), compiled
    and cached once per law and set of features likewise; the records' arrays are in the
    lane layout. Each group is a call (LLVM-inlined) to a function of its own, unlike the
    per-scenario loop: its stack arrays then live for one group only, and with the group's
    loop written into the kernel the lanes ran a fifth slower (measured).
    """
    literally(law)
    literally(features)
    for g in range(g0, g1):  # P: (groups, n, P, LANES)
        advance_lanes(
            law, features, g, P, plant, dist_terms, sensing, actuation, state, status, k_next,
            q_stop, signals, grid, k0, k1,
        )  # fmt: skip


_batch_lanes_jit = compile_kernel(_batch_lanes)


def _single_block(
    features, law, P, plant, dist_terms, sensing, actuation, state, record, signals, grid
):  # fmt: skip
    """One analytic-arm run, its whole horizon in one call: :func:`run_single`'s kernel.

    The loop (:func:`robosmc.sim.loop.advance`) runs block by block of
    :data:`SINGLE_BLOCK` samples, the block's reference and external torque first filled
    into tables (:func:`_fill_tables`), as in a batch. Everything the loop carries lives on
    the stack for the whole run and is born there (zeros, the generator copied in): the
    work rows, the law's state and the metric sums are then promoted to registers, which
    needs every access to them at a constant index. Hence the tables on the stack too (their
    constant length makes the loop's inline-evaluation branch dead), and ``features``, the
    noise and hardware bits of :func:`features_of`, a compile-time constant: the noise draw
    and the hardware stages loop over the joints around inner loops, which index the work
    rows by a variable, and compile away when off. The torque limits and the motor lag are
    plain arithmetic and stay run-time values; so does the law. One kernel per ``features``
    (at most four), compiled and cached on first use. Rows ``W_Q`` and ``W_DQ`` of the work
    rows, the metric sums, the law's state and the generator are copied back into ``state``
    (scenario 0 of a batch of one) at the end, the generator where it drew.
    """
    literally(features)
    ref_tab = stack_array(state.acc, (3, N_TWO_LINK, SINGLE_BLOCK))
    dist_tab = stack_array(state.acc, (2, N_TWO_LINK, SINGLE_BLOCK))
    w_s = stack_array(state.work, (TWO_LINK_WORK_ROWS, N_TWO_LINK))
    aux_s = stack_array(state.aux, (N_TWO_LINK, 2))
    z_s = stack_array(state.z, (2, N_TWO_LINK, STATE_WIDTH))
    acc_s = stack_array(state.acc, (N_TWO_LINK, ACC_WIDTH))
    rng_s = stack_array(state.rng, (RNG_STATE_SIZE,))
    noise_s = stack_array(sensing.noise_std, (2,))
    limits_s = stack_array(actuation.tau_max, (N_TWO_LINK,))
    friction_s = stack_array(plant.friction, (FRICTION_ROWS, N_TWO_LINK))
    resolution_s = stack_array(sensing.resolution, (N_TWO_LINK,))
    levant_s = stack_array(sensing.levant, (3,))
    weights_s = stack_array(sensing.dq_weights, (N_ESTIMATORS,))
    weights_s[0] = 1.0  # the exact dq, unless F_HARDWARE copies the scenario's weights
    rate_s = stack_array(actuation.rate_step, (N_TWO_LINK,))
    copy1(limits_s, actuation.tau_max[0], limits_s)
    # The robots and the gains on the stack too: the record's stores into the heap could
    # otherwise alias them, and the loop would load them, and recompute what it derives
    # from them, at every sample.
    true_s = stack_array(plant.robot_true, (N_PACKED,))
    nom_s = stack_array(plant.robot_nom, (N_PACKED,))
    copy1(true_s, plant.robot_true[0], true_s)
    copy1(nom_s, plant.robot_nom[0], nom_s)
    gains_s = stack_array(P, (N_TWO_LINK, MAX_GAINS))
    for i in range(N_TWO_LINK):
        for c in range(P.shape[2]):
            gains_s[i, c] = P[0, i, c]
    if features & F_NOISE:
        copy1(rng_s, state.rng[0], rng_s)
        copy1(noise_s, sensing.noise_std[0], noise_s)
    hardware = (features & F_HARDWARE) != 0
    friction = (features & F_FRICTION) != 0
    if features & F_FRICTION:
        copy2(friction_s, plant.friction[0], friction_s)
    if features & F_HARDWARE:
        copy1(resolution_s, sensing.resolution[0], resolution_s)
        copy1(levant_s, sensing.levant[0], levant_s)
        copy1(weights_s, sensing.dq_weights[0], weights_s)
        copy1(rate_s, actuation.rate_step[0], rate_s)
    s_delay = sensing.delay[0] if features & F_HARDWARE else 0
    lowpass = sensing.lowpass[0] if features & F_HARDWARE else 0.0
    a_delay = actuation.delay[0] if features & F_HARDWARE else 0
    n_samples = grid.n_steps + 1
    status, k_next = STATUS_OK, n_samples
    for k0 in range(0, n_samples, SINGLE_BLOCK):
        k1 = min(k0 + SINGLE_BLOCK, n_samples)
        _fill_tables_jit(
            signals.ref_kind, signals.ref_offset, signals.ref_terms, dist_terms[0], grid.dt,
            k0, k1, ref_tab, dist_tab,
        )  # fmt: skip
        status, k_next = advance(
            law,
            gains_s,
            Plant(
                robot_true=true_s,
                robot_nom=nom_s,
                q0=plant.q0[0],
                dq0=plant.dq0[0],
                bound=plant.bound[0],
                friction=friction_s,
                has_friction=friction,
            ),
            Signals(
                ref_kind=signals.ref_kind,
                ref_offset=signals.ref_offset,
                ref_terms=signals.ref_terms,
                dist_terms=dist_terms[0],
                ref_tab=ref_tab,
                dist_tab=dist_tab,
            ),
            grid,
            Sensing(
                noise_std=noise_s,
                on=hardware,
                resolution=resolution_s,
                delay=s_delay,
                dq_weights=weights_s,
                lowpass=lowpass,
                levant=levant_s,
                rows=SLOTS,
                draw_always=False,
            ),
            Actuation(
                tau_max=limits_s,
                filter_alpha=actuation.filter_alpha[0],
                on=hardware,
                delay=a_delay,
                rate_step=rate_s,
                rows=SLOTS,
            ),
            State(rng=rng_s, acc=acc_s, work=w_s, aux=aux_s, z=z_s),
            Record(every=record.every, rec=record.rec[0]),
            k0,
            k1,
            HINT_NONE,
        )
        if status != STATUS_OK:
            break
    # Copied back at constant indices only (a loop over the work rows would keep them all
    # in memory): the final (or offending) state, the sums, the law's state, the generator.
    for i in range(N_TWO_LINK):
        state.work[0, W_Q, i] = w_s[W_Q, i]
        state.work[0, W_DQ, i] = w_s[W_DQ, i]
        for c in range(ACC_WIDTH):
            state.acc[0, i, c] = acc_s[i, c]
    copy2(state.aux[0], aux_s, aux_s)
    copy3(state.z[0], z_s, z_s)
    if features & F_NOISE:
        copy1(state.rng[0], rng_s, rng_s)
    return status, k_next


_single_block_jit = compile_kernel(_single_block)
# The features (argument 0) compiled as a literal; a plugin law's id (argument 1) too.
_single_block_law = law_kernel(_single_block_jit, 1, literal_args=(0,))
# What a single run's kernel compiles in; its delay lines use all their rows (Sensing.rows).
SINGLE_FEATURES = F_NOISE | F_HARDWARE | F_FRICTION


def features_of(sensing: Sensing, actuation: Actuation, plant: Plant) -> int:
    """The loop features (``F_NOISE | F_LIMITS | F_FILTER | F_HARDWARE | F_FRICTION``, and
    ``F_LONG_DELAY`` where a hardware stage's delay exceeds
    :data:`~robosmc.sim.stages.SHORT_DELAY`) that some scenario of a stack
    (:class:`~robosmc.sim.kernel_io.StackedInputs`) uses."""
    hardware = np.any(sensing.on) or np.any(actuation.on)
    longest = max(int(np.max(sensing.delay)), int(np.max(actuation.delay)))
    return (
        (F_NOISE if np.any(sensing.noise_std != 0.0) else 0)
        | (F_LIMITS if np.any(np.isfinite(actuation.tau_max)) else 0)
        | (F_FILTER if np.any(actuation.filter_alpha > 0.0) else 0)
        | (F_HARDWARE if hardware else 0)
        | (F_FRICTION if np.any(plant.has_friction) else 0)
        | (F_LONG_DELAY if hardware and longest > SHORT_DELAY else 0)
    )


def fold_hardware(features: int) -> int:
    """``features`` with every hardware stage on where any is: one kernel for all of them.

    The stages are branch-free in their parameters, so the folded kernel gives the numbers
    of the specialised one, bit for bit; it is compiled once for any mix of stages, where
    the specialised kernels are three (sensing and actuation, friction, both).
    """
    return features | F_HARDWARE | F_FRICTION if features & (F_HARDWARE | F_FRICTION) else features


def run_single(inp: RunInputs, record_every: int = 1) -> tuple[int, int, State, Record]:
    """The whole horizon of one analytic-arm run as a batch of one (bit for bit the loop's).

    One call of a compiled kernel (:func:`_single_block`): block by block, the reference
    and the external torque of a block's samples are filled into tables by vectorized loops
    (:func:`_fill_tables`), then the loop runs the block. Returns
    ``(status, k_next, state, record)`` with the batch axis dropped; of ``state.work`` only
    rows ``W_Q`` and ``W_DQ`` are set (the final, or offending, state).
    """
    stacked = stack_inputs([inp])
    if stacked.P.shape[2] > MAX_GAINS:  # pragma: no cover - no law has more gains
        raise ValueError(f"a single run's kernel holds at most {MAX_GAINS} gains per joint")
    n, grid, signals = inp.n, stacked.grid, stacked.signals
    state = new_state(n, batch=(1,))
    state.rng[:] = stacked.rng()
    record = new_record(n, grid.n_steps, record_every, batch=(1,))
    features = fold_hardware(features_of(stacked.sensing, stacked.actuation, stacked.plant))
    features &= SINGLE_FEATURES
    args = (
        stacked.law, stacked.P, stacked.plant, signals.dist_terms, stacked.sensing,
        stacked.actuation, state, record, signals, grid,
    )  # fmt: skip
    with kernel_codegen():
        status, k_next = _single_block_law(features, *args)
    return (
        int(status),
        int(k_next),
        State(*(a[0] for a in state)),
        Record(every=record.every, rec=record.rec[0]),
    )


@dataclass(frozen=True)
class BatchResult:
    """Metrics (and optional decimated traces) of B scenarios.

    Attributes
    ----------
    scenarios : tuple of Scenario
        The B scenarios, in order.
    metrics : dict of str to array (B, n)
        Every metric of :data:`robosmc.metrics.TABLE_METRICS` (plus ``d_hat_error_rms`` for
        the proposed law) per scenario and joint; NaN for a scenario that diverged.
    status : array (B,) of int
        0 for a completed run, else the loop's status code.
    t_stop : array (B,)
        Time [s] at which a diverged scenario stopped (NaN when it completed).
    divergences : tuple of SimulationDiverged or None
        Why each scenario stopped (time, state, reason), None when it completed;
        ``reasons`` are their messages, the same every driver gives.
    t : array (R,) or None
        Times of the decimated traces.
    traces : dict of str to array (B, R, n) or None
        The recorded signals of :data:`robosmc.sim.loop.RECORDED`, every ``record_every``
        samples, when asked for.
    """

    scenarios: tuple[Scenario, ...]
    metrics: dict[str, Array]
    status: Array
    t_stop: Array
    divergences: tuple[SimulationDiverged | None, ...]
    t: Array | None = None
    traces: dict[str, Array] | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.scenarios)

    @property
    def diverged(self) -> Array:
        """Boolean mask of the scenarios that stopped early."""
        return self.status != STATUS_OK

    def raise_if_diverged(self) -> BatchResult:
        """``self``, or raise :class:`~robosmc.errors.SimulationDiverged` for the first
        scenario that stopped early."""
        for divergence in self.divergences:
            if divergence is not None:
                raise divergence
        return self

    @property
    def reasons(self) -> tuple[str | None, ...]:
        """Why each scenario stopped, in words (None when it completed)."""
        return tuple(None if d is None else str(d) for d in self.divergences)

    def metric(self, name: str, joint: int | None = None) -> Array:
        """One metric, (B, n), or (B,) for ``joint`` (1-based, as in the paper's tables)."""
        values = self.metrics[name]
        return values if joint is None else values[:, joint - 1]


def run_two_link_batch(
    scenarios: Sequence[Scenario],
    *,
    threads: int | None = None,
    record_every: int = 0,
    block: int = DEFAULT_BLOCK,
    progress: bool = False,
    lanes: bool | None = None,
    specialize: bool = True,
) -> BatchResult:
    """The batched engine for the analytic arm (see :func:`robosmc.simulate_batch`)."""
    if lanes is None:
        lanes = record_every == 0
    elif lanes and record_every:
        raise ValueError("lanes=True keeps metrics only: pass record_every=0, or lanes=False")
    inputs = [pack(s) for s in scenarios]
    if inputs[0].n != N_TWO_LINK:  # pragma: no cover - only the two-link arm is packed
        raise ConfigError("robot", f"the batched engine runs {N_TWO_LINK}-joint arms")
    stacked = stack_inputs(inputs)
    B, n, grid = stacked.size, stacked.n, stacked.grid
    n_steps, dt = grid.n_steps, grid.dt
    plant, sensing, actuation = stacked.plant, stacked.sensing, stacked.actuation
    dist_terms, shared_dist = stacked.signals.dist_terms, stacked.shared_dist
    features = features_of(sensing, actuation, plant)
    if not specialize:
        features = fold_hardware(features)
    state = new_state(n, batch=(B,))
    state.rng[:] = stacked.rng()
    record = new_record(n, n_steps, record_every, batch=(B,))
    status = np.zeros(B, dtype=np.int64)
    k_next = np.zeros(B, dtype=np.int64)
    block = min(block, n_steps + 1)
    ref_tab = np.zeros((3, n, block))
    dist_tab = np.zeros((2, n, block if shared_dist else 0))

    if stacked.P.shape[2] > MAX_GAINS:  # pragma: no cover - no law has more gains
        lanes = False
    if lanes:
        q_stop = np.zeros((B, 2, n))  # the state at which a lane's run stopped
        # Per-scenario arrays in the lane layout (group, ..., lane); metrics and state go
        # back to (B, ...) after the run.
        state_lanes = type(state)(*(to_lanes(a) for a in state))
        per_group = (
            to_lanes(stacked.P),
            type(plant)(*(to_lanes(a) for a in plant)),
            dist_terms,
            type(sensing)(*(to_lanes(a) for a in sensing)),
            type(actuation)(*(to_lanes(a) for a in actuation)),
            state_lanes,
            status,
            k_next,
            q_stop,
        )
    else:
        per_group = (stacked.P, plant, dist_terms, sensing, actuation, state, record)

    signals = stacked.signals
    kernel, tail = (_batch_lanes_jit, ()) if lanes else (_batch_block_jit, (status, k_next))
    units = per_group[0].shape[0]  # the kernel's spans: groups of lanes, or scenarios
    used_threads = batch_threads(threads)
    spans = thread_spans(units, used_threads)
    literals = (stacked.law, features)

    def run(span: tuple[int, int], shared: tuple) -> None:
        call_with_literals(kernel, literals, *span, *per_group, *shared, *tail)

    t_start = time.perf_counter()
    with (
        ThreadPoolExecutor(max_workers=max(len(spans) - 1, 1)) as pool,
        Progress(f"batch of {B}", n_steps + 1, enabled=progress) as bar,
    ):
        for k0 in range(0, n_steps + 1, block):
            k1 = min(k0 + block, n_steps + 1)
            _fill_tables_jit(
                signals.ref_kind, signals.ref_offset, signals.ref_terms, dist_terms[0], dt,
                k0, k1, ref_tab, dist_tab,
            )  # fmt: skip
            # A shorter last block's slice of the tables is not contiguous, and numba types
            # it apart (layout "A"): it would compile the whole kernel a second time. A copy
            # (of that block only; a full block's slice is passed as it is) keeps one kernel.
            rt = np.ascontiguousarray(ref_tab[:, :, : k1 - k0])
            dtab = np.ascontiguousarray(dist_tab[:, :, : k1 - k0]) if shared_dist else dist_tab
            shared = (signals._replace(ref_tab=rt, dist_tab=dtab), grid, k0, k1)
            if k0 == 0:  # compiled (or loaded) once, here, before the threads call it
                with kernel_codegen():
                    run((0, 0), shared)
            others = [pool.submit(run, span, shared) for span in spans[1:]]
            run(spans[0], shared)  # the first span on this thread, the others beside it
            for done in others:
                done.result()
            bar.advance(k1 - k0)
    wall = time.perf_counter() - t_start
    if lanes:
        acc = from_lanes(state_lanes.acc, B)
        q_end, dq_end = q_stop[:, 0], q_stop[:, 1]
    else:
        acc = state.acc
        q_end, dq_end = state.work[:, W_Q], state.work[:, W_DQ]

    name = scenarios[0].controller.name
    table = np.full((B, n, N_METRICS), np.nan)
    divergences: list[SimulationDiverged | None] = []
    t_stop = np.full(B, np.nan)
    for b in range(B):
        if status[b] == STATUS_OK:
            metrics_finalize(acc[b], dt, table[b])
            divergences.append(None)
        else:
            t_stop[b] = k_next[b] * dt
            reason = stop_reason(int(status[b]), float(plant.bound[b]))
            divergences.append(
                SimulationDiverged(
                    name, float(t_stop[b]), q_end[b].copy(), dq_end[b].copy(), reason
                )
            )
    names = ALL_METRICS if HAS_ESTIMATE[name] else TABLE_METRICS
    metrics = {m: table[:, :, ALL_METRICS.index(m)] for m in names}
    traces = None
    t = None
    if record_every:
        t = np.arange(0, n_steps + 1, record_every) * dt  # t_k = k dt, every k kept
        traces = {sig: record.rec[:, :, j] for j, sig in enumerate(RECORDED)}
    info = {
        "wall_s": wall,
        "threads": used_threads,
        "scenario_steps_per_s": B * n_steps / wall if wall > 0 else math.inf,
        "shared_disturbance": shared_dist,
        "lanes": LANES if lanes else 1,
    }
    return BatchResult(
        tuple(scenarios), metrics, status, t_stop, tuple(divergences), t, traces, info
    )


def batch_threads(threads: int | None) -> int:
    """The threads of a batch: ``threads``, or numba's thread count (every core by default)."""
    return numba.get_num_threads() if threads is None else threads


def thread_spans(units: int, threads: int) -> list[tuple[int, int]]:
    """``range(units)`` cut into at most ``threads`` contiguous spans of near-equal size.

    Each span is one thread's share of a block (numba's static schedule of a parallel
    loop): the batch's kernel runs without the GIL, one call per span, side by side.
    """
    parts = max(1, min(threads, units))
    edges = [units * i // parts for i in range(parts + 1)]
    return list(pairwise(edges))

"""The batched engine: B scenarios of one controller in one parallel compiled kernel.

Each scenario runs the very loop of a single run (:func:`robosmc.sim.loop.advance`), with the
same law, model and metric kernels; nothing is written a second time. By default (metrics
only) the scenarios run in groups of eight SIMD lanes (:mod:`robosmc.sim.lanes`); with
traces, or ``lanes=False``, one scenario at a time per thread (:func:`_advance_scenario`).
Both give the same numbers, bit for bit. What all scenarios
share — the reference and, when identical, the external torque, both functions of t only —
is evaluated once per block of samples and read from a table. Metrics accumulate in the
loop, so memory does not grow with the horizon; traces are optional and decimated
(``record_every``).

Scenarios of a batch may differ in the robot's parameters (true and nominal), the gains, the
disturbance (amplitude, frequency, any term), the initial state, the noise level and seed,
the torque limits and filter. They must share the controller, the reference and the time
grid (``dt``, ``t_final``, ``control_every``).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from numba import literally, njit, prange

from robosmc._jit import (
    call_with_literals,
    compile_kernel,
    copy1,
    copy2,
    copy3,
    jitable_literal,
    kernel_codegen,
    stack_array,
)
from robosmc.config import Scenario, with_overrides
from robosmc.control.laws import HAS_ESTIMATE, STATE_WIDTH
from robosmc.disturbances import sinusoid_sum_into
from robosmc.errors import ConfigError
from robosmc.metrics import ACC_WIDTH, ALL_METRICS, N_METRICS, TABLE_METRICS, metrics_finalize
from robosmc.references import reference_into
from robosmc.rng import RNG_STATE_SIZE, rng_state
from robosmc.robots.base import Array
from robosmc.sim.lanes import (
    F_FILTER,
    F_LIMITS,
    F_NOISE,
    LANES,
    MAX_GAINS,
    N_TWO_LINK,
    advance_lanes,
    from_lanes,
    to_lanes,
)
from robosmc.sim.loop import (
    N_RECORDED,
    RECORDED,
    STATUS_BOUND,
    STATUS_OK,
    STATUS_REASONS,
    W_DQ,
    W_Q,
    WORK_ROWS,
    advance,
)
from robosmc.sim.simulate import KernelInputs, kernel_inputs

DEFAULT_BLOCK = 4096  # samples per block: the shared tables stay small, whatever T is


def _fill_tables(ref_kind, ref_offset, ref_terms, dist_terms, dt, k0, k1, ref_tab, dist_tab):
    """Reference at t_k and tau_ext at t_k + dt/2, t_k+1 for k0 <= k < k1, as the loop would."""
    for k in range(k0, k1):
        j = k - k0
        reference_into(
            ref_kind, ref_offset, ref_terms, k * dt, ref_tab[j, 0], ref_tab[j, 1], ref_tab[j, 2]
        )
        if dist_tab.shape[0] > 0:
            sinusoid_sum_into(dist_terms, (k + 0.5) * dt, dist_tab[j, 0])
            sinusoid_sum_into(dist_terms, (k + 1) * dt, dist_tab[j, 1])


_fill_tables_jit = compile_kernel(_fill_tables)


@jitable_literal
def _advance_scenario(law, features, b, per_scenario, shared):
    """``advance`` for scenario ``b`` of a batch, on stack copies of its state.

    ``law`` and ``features`` are compile-time constants. The scenario's per-run state (work
    rows, law state, metric sums, noise generator) is copied into fixed-size stack arrays
    for the block and back after it: the loop then has constant sizes and private memory,
    which LLVM keeps in registers. Features the batch does not use enter as constants (zero
    noise, infinite torque limits, no filter), so their branches compile away.
    """
    (
        robot_true, robot_nom, P, dist_terms, q0, dq0, noise_std, rng, tau_max, filter_alpha,
        bound, rec, acc, work, aux, z,
    ) = per_scenario  # fmt: skip
    (
        ref_kind, ref_offset, ref_terms, dt, n_steps, control_every, first_scored, k0, k1,
        ref_tab, dist_tab, record_every,
    ) = shared  # fmt: skip
    w_s = stack_array(work, (WORK_ROWS, N_TWO_LINK))
    aux_s = stack_array(aux, (N_TWO_LINK, 2))
    z_s = stack_array(z, (2, N_TWO_LINK, STATE_WIDTH))
    acc_s = stack_array(acc, (N_TWO_LINK, ACC_WIDTH))
    rng_s = stack_array(rng, (RNG_STATE_SIZE,))
    noise_s = stack_array(noise_std, (2,))
    limits_s = stack_array(tau_max, (N_TWO_LINK,))
    copy2(w_s, work[b], w_s)
    copy2(aux_s, aux[b], aux_s)
    copy3(z_s, z[b], z_s)
    copy2(acc_s, acc[b], acc_s)
    if features & F_NOISE:
        copy1(rng_s, rng[b], rng_s)
        copy1(noise_s, noise_std[b], noise_s)
    if features & F_LIMITS:
        copy1(limits_s, tau_max[b], limits_s)
    else:
        for i in range(N_TWO_LINK):
            limits_s[i] = np.inf
    alpha = filter_alpha[b] if features & F_FILTER else 0.0
    status, k_next = advance(
        robot_true[b], robot_nom[b], law, P[b], ref_kind, ref_offset, ref_terms,
        dist_terms[b], q0[b], dq0[b], dt, n_steps, control_every, noise_s, rng_s,
        limits_s, alpha, bound[b], first_scored, k0, k1, ref_tab, dist_tab,
        record_every, rec[b], acc_s, w_s, aux_s, z_s,
    )  # fmt: skip
    copy2(work[b], w_s, w_s)
    copy2(aux[b], aux_s, aux_s)
    copy3(z[b], z_s, z_s)
    copy2(acc[b], acc_s, acc_s)
    if features & F_NOISE:
        copy1(rng[b], rng_s, rng_s)
    return status, k_next


def _batch_block(law, features, per_scenario, shared, status, k_next):
    """Advance every live scenario b of the batch over the samples of ``shared``'s block.

    ``law`` and ``features`` are compile-time constants (``numba.literally``): the kernel is
    compiled, and cached, once per law and set of features on first use, and the loop
    inside is specialised to them (:func:`robosmc._jit.jitable_literal`), with no law
    dispatch in the per-step work.
    """
    literally(law)
    literally(features)
    for b in prange(status.shape[0]):
        if status[b] != 0:
            continue
        st, kn = _advance_scenario(law, features, b, per_scenario, shared)
        status[b] = st
        k_next[b] = kn


_batch_block_jit = njit(cache=True, parallel=True, nogil=True, _nrt=False)(_batch_block)


def _batch_lanes(law, features, per_lane, shared):
    """Advance every group of :data:`~robosmc.sim.lanes.LANES` scenarios over the block.

    The vectorized counterpart of :func:`_batch_block` (:mod:`robosmc.sim.lanes`), compiled
    and cached once per law and set of features likewise.
    """
    literally(law)
    literally(features)
    robot_true = per_lane[0]  # (groups, N_PARAMS, LANES)
    for g in prange(robot_true.shape[0]):
        advance_lanes(law, features, g, per_lane, shared)


_batch_lanes_jit = njit(cache=True, parallel=True, nogil=True, _nrt=False)(_batch_lanes)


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
    reasons : tuple of str or None
        Why each scenario stopped (None when it completed).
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
    reasons: tuple[str | None, ...]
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

    def metric(self, name: str, joint: int | None = None) -> Array:
        """One metric, (B, n), or (B,) for ``joint`` (1-based, as in the paper's tables)."""
        values = self.metrics[name]
        return values if joint is None else values[:, joint - 1]


def expand(base: Scenario, overrides: Mapping[str, Any]) -> list[Scenario]:
    """The compact form: ``base`` with per-scenario overrides by dotted path.

    Each value is an array (or sequence) whose first axis has length B; a vector field such
    as ``initial.q0`` takes a (B, n) array.
    """
    if not overrides:
        return [base]
    lengths = {path: len(values) for path, values in overrides.items()}
    if len(set(lengths.values())) != 1:
        raise ConfigError("overrides", f"every override needs the same length, got {lengths}")
    size = next(iter(lengths.values()))
    out = []
    for b in range(size):
        out.append(with_overrides(base, {path: values[b] for path, values in overrides.items()}))
    return out


def _common(inputs: list[KernelInputs], scenarios: Sequence[Scenario]) -> None:
    first, s0 = inputs[0], scenarios[0]
    for b, (inp, s) in enumerate(zip(inputs, scenarios, strict=True)):
        checks = {
            "controller.name": s.controller.name == s0.controller.name,
            "sim.dt": inp.dt == first.dt,
            "sim.t_final": inp.n_steps == first.n_steps,
            "sim.control_every": inp.control_every == first.control_every,
            "reference": (
                inp.ref_kind == first.ref_kind
                and np.array_equal(inp.ref_offset, first.ref_offset)
                and np.array_equal(inp.ref_terms, first.ref_terms)
            ),
            "robot": inp.q0.shape == first.q0.shape and inp.P.shape == first.P.shape,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(
                    f"scenarios[{b}].{name}",
                    "must be the same for every scenario of a batch",
                )


def _stack_dist(inputs: list[KernelInputs]) -> Array:
    """(B, n, K, 3) external-torque tables, padded with zero-amplitude terms."""
    k_max = max(inp.dist_terms.shape[1] for inp in inputs)
    n = inputs[0].n
    out = np.zeros((len(inputs), n, k_max, 3))
    for b, inp in enumerate(inputs):
        out[b, :, : inp.dist_terms.shape[1]] = inp.dist_terms
    return out


def simulate_batch(
    scenarios: Sequence[Scenario] | Scenario,
    overrides: Mapping[str, Any] | None = None,
    *,
    threads: int | None = None,
    record_every: int = 0,
    block: int = DEFAULT_BLOCK,
    progress: bool = False,
    lanes: bool | None = None,
) -> BatchResult:
    """Run B closed-loop scenarios of one controller in parallel.

    Parameters
    ----------
    scenarios : sequence of Scenario, or Scenario
        The scenarios; or a base scenario, with ``overrides``.
    overrides : mapping of str to array, optional
        The compact form, ``{"robot.m2": array (B,), "initial.q0": array (B, n), ...}``.
    threads : int, optional
        Worker threads (default: numba's, i.e. every core). Results do not depend on it.
    record_every : int
        Keep every ``record_every``-th sample of every signal (0: metrics only).
    block : int
        Samples per block of the shared reference/disturbance tables.
    progress : bool
        Print the fraction done to stderr.
    lanes : bool, optional
        Run groups of :data:`~robosmc.sim.lanes.LANES` scenarios in SIMD lanes
        (:mod:`robosmc.sim.lanes`); default: whenever no traces are recorded (the lanes
        keep metrics only). Results are the same bit for bit either way.

    Returns
    -------
    BatchResult
        A diverged scenario is marked with its time and reason; the rest complete.

    Examples
    --------
    >>> import numpy as np, robosmc
    >>> base = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.1})
    >>> res = robosmc.simulate_batch(base, {"robot.m2": np.array([1.2, 1.5, 1.8])})
    >>> res.metrics["rms"].shape
    (3, 2)
    """
    if isinstance(scenarios, Scenario):
        scenarios = expand(scenarios, overrides or {})
    elif overrides:
        raise ValueError("overrides go with a single base scenario")
    scenarios = tuple(scenarios)
    if not scenarios:
        raise ValueError("simulate_batch needs at least one scenario")
    if record_every < 0 or block < 1:
        raise ValueError("record_every must be >= 0 and block >= 1")
    if lanes is None:
        lanes = record_every == 0
    elif lanes and record_every:
        raise ValueError("lanes=True keeps metrics only: pass record_every=0, or lanes=False")
    for b, s in enumerate(scenarios):
        if s.robot.kind != "two_link":
            raise ConfigError(
                f"scenarios[{b}].robot.kind",
                "the batched engine runs the analytic two-link arm; for URDF robots use "
                "robosmc.sim.pinocchio_batch.simulate_batch",
            )
    inputs = [kernel_inputs(s) for s in scenarios]
    _common(inputs, scenarios)
    first = inputs[0]
    B, n, n_steps, dt = len(inputs), first.n, first.n_steps, first.dt
    if n != N_TWO_LINK:  # pragma: no cover - only the two-link arm is packed
        raise ConfigError("robot", f"the batched engine runs {N_TWO_LINK}-joint arms, got n = {n}")
    name = scenarios[0].controller.name

    stack = lambda attr: np.ascontiguousarray(np.stack([getattr(i, attr) for i in inputs]))  # noqa: E731
    robot_true, robot_nom, P = stack("robot_true"), stack("robot_nom"), stack("P")
    q0, dq0, noise_std, tau_max = stack("q0"), stack("dq0"), stack("noise_std"), stack("tau_max")
    filter_alpha = np.array([i.filter_alpha for i in inputs])
    bound = np.array([i.bound for i in inputs])
    rng = np.stack([rng_state(i.seed) for i in inputs]).reshape(B, RNG_STATE_SIZE)
    dist_terms = _stack_dist(inputs)
    shared_dist = all(np.array_equal(d, dist_terms[0]) for d in dist_terms[1:])

    features = (
        (F_NOISE if np.any(noise_std != 0.0) else 0)
        | (F_LIMITS if np.any(np.isfinite(tau_max)) else 0)
        | (F_FILTER if np.any(filter_alpha > 0.0) else 0)
    )

    n_rec = n_steps // record_every + 1 if record_every else 0
    rec = np.zeros((B, N_RECORDED, n_rec, n))
    acc = np.zeros((B, n, ACC_WIDTH))
    work = np.zeros((B, WORK_ROWS, n))
    aux = np.zeros((B, n, 2))
    z = np.zeros((B, 2, n, 3))
    status = np.zeros(B, dtype=np.int64)
    k_next = np.zeros(B, dtype=np.int64)
    block = min(block, n_steps + 1)
    ref_tab = np.zeros((block, 3, n))
    dist_tab = np.zeros((block if shared_dist else 0, 2, n))

    if P.shape[2] > MAX_GAINS:  # pragma: no cover - no law has more gains; same numbers
        lanes = False
    if lanes:
        q_stop = np.zeros((B, 2, n))  # the state at which a lane's run stopped
        # Per-scenario arrays in the lane layout (group, ..., lane); metrics and state go
        # back to (B, ...) after the run.
        acc_lanes = to_lanes(acc)
        per_lane = (
            *(to_lanes(a) for a in (robot_true, robot_nom, P)),
            dist_terms,
            *(to_lanes(a) for a in (q0, dq0, noise_std, rng, tau_max, filter_alpha, bound)),
            acc_lanes,
            *(to_lanes(a) for a in (work, aux, z)),
            status,
            k_next,
            q_stop,
        )

    previous_threads = numba.get_num_threads()
    if threads is not None:
        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            raise ValueError(
                f"threads must be in [1, {numba.config.NUMBA_NUM_THREADS}], got {threads}"
            )
        numba.set_num_threads(threads)
    t_start = time.perf_counter()
    try:
        for k0 in range(0, n_steps + 1, block):
            k1 = min(k0 + block, n_steps + 1)
            rt, dtab = ref_tab[: k1 - k0], dist_tab[: k1 - k0] if shared_dist else dist_tab
            _fill_tables_jit(
                first.ref_kind,
                first.ref_offset,
                first.ref_terms,
                dist_terms[0],
                dt,
                k0,
                k1,
                rt,
                dtab,
            )
            common = (
                first.ref_kind, first.ref_offset, first.ref_terms, dt, n_steps,
                first.control_every, first.first_scored, k0, k1, rt, dtab,
            )  # fmt: skip
            if lanes:
                with kernel_codegen():
                    call_with_literals(_batch_lanes_jit, (first.law, features), per_lane, common)
            else:
                per_scenario = (
                    robot_true, robot_nom, P, dist_terms, q0, dq0, noise_std, rng, tau_max,
                    filter_alpha, bound, rec, acc, work, aux, z,
                )  # fmt: skip
                shared = (*common, max(record_every, 1))
                with kernel_codegen():
                    call_with_literals(
                        _batch_block_jit,
                        (first.law, features),
                        per_scenario,
                        shared,
                        status,
                        k_next,
                    )
            if progress:
                done = k1 / (n_steps + 1)
                print(f"\r  batch of {B}: {100 * done:5.1f} %", end="", file=sys.stderr)
        if progress:
            print(file=sys.stderr)
    finally:
        numba.set_num_threads(previous_threads)
    wall = time.perf_counter() - t_start
    if lanes:
        acc = from_lanes(acc_lanes, B)
        q_end, dq_end = q_stop[:, 0], q_stop[:, 1]
    else:
        q_end, dq_end = work[:, W_Q], work[:, W_DQ]

    table = np.full((B, n, N_METRICS), np.nan)
    reasons: list[str | None] = []
    t_stop = np.full(B, np.nan)
    for b in range(B):
        if status[b] == STATUS_OK:
            metrics_finalize(acc[b], dt, table[b])
            reasons.append(None)
        else:
            t_stop[b] = k_next[b] * dt
            reason = STATUS_REASONS[int(status[b])]
            if status[b] == STATUS_BOUND:
                reason += f" = {bound[b]:g}"
            q, dq = q_end[b], dq_end[b]
            reasons.append(
                f"{reason} at t = {t_stop[b]:.6g} s; q = {q.tolist()}, dq = {dq.tolist()}"
            )
    names = ALL_METRICS if HAS_ESTIMATE[name] else TABLE_METRICS
    metrics = {m: table[:, :, ALL_METRICS.index(m)] for m in names}
    traces = None
    t = None
    if record_every:
        t = np.arange(n_rec) * record_every * dt
        traces = {sig: rec[:, j] for j, sig in enumerate(RECORDED)}
    info = {
        "wall_s": wall,
        "threads": threads if threads is not None else previous_threads,
        "scenario_steps_per_s": B * n_steps / wall if wall > 0 else math.inf,
        "shared_disturbance": shared_dist,
        "lanes": LANES if lanes else 1,
    }
    return BatchResult(scenarios, metrics, status, t_stop, tuple(reasons), t, traces, info)

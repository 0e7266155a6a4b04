"""Performance measures of Table 2 (docs/model.md §5), per joint, over all N + 1 samples.

=============  =====================================================================
``rms``        ``sqrt(mean(e_i²))``
``l2``         ``sqrt(sum(e_i²))`` — so ``l2 = rms · sqrt(N + 1)`` exactly
``iae``        ``∫ |e_i| dt`` (trapezoid)
``itae``       ``∫ t |e_i| dt`` (trapezoid)
``iae_sum``    ``Σ_k |e_i,k|`` — the paper's apparent convention (no dt)
``itae_sum``   ``Σ_k k |e_i,k|`` — likewise, k the sample index
``tau_rms``    RMS of the applied torque [N m]
``tau_max``    peak ``|tau_i|`` [N m]
``chattering`` total variation ``Σ_k |tau_i,k+1 - tau_i,k|`` [N m] (depends on dt!)
``chatter_hf`` RMS of tau's content above ``sim.chatter_cutoff`` [N m] (converges in dt)
``chatter_tv`` ``Σ_j |tau_i(t_j) - tau_i(t_j-1)| / T`` over the control samples [N m/s]
=============  =====================================================================

For the proposed law also ``d_hat_error_rms``: the RMS of ``d_hat - d`` after 1 s.
Every function takes time-first arrays ``(N + 1, n)`` and returns one value per joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from robosmc._jit import compile_kernel, jitable
from robosmc._vmath import count_mod, max_num, select
from robosmc.robots.base import Array


@dataclass(frozen=True)
class Metric:
    """One performance measure of Table 2 (docs/model.md §5), the one home of its unit and labels.

    Attributes
    ----------
    name : str
        Its key in results, files and study specs, e.g. ``"iae_sum"``.
    unit : str
        Its unit, e.g. ``"rad s"``.
    description : str
        What it is, in words.
    label : str
        Its column label in tables, without the unit, e.g. ``"IAE (Σ)"``.
    depends_on_dt : bool
        Whether its value depends on the step (the chattering index): tables then name
        the step beside the label.
    in_table : bool
        Whether every law has it (:data:`TABLE_METRICS`); the estimate error exists only
        for a law that estimates d.
    """

    name: str
    unit: str
    description: str
    label: str
    depends_on_dt: bool = False
    in_table: bool = True

    def column_label(self, dt: float | None = None) -> str:
        """The column header with the unit, e.g. ``"IAE ∫ [rad s]"``.

        ``dt`` [s] is named for a metric that depends on it.

        Examples
        --------
        >>> METRICS["chattering"].column_label(1e-4)
        'TV(τ) at dt = 0.0001 s [N m]'
        """
        at = f" at dt = {dt:g} s" if self.depends_on_dt and dt is not None else ""
        return f"{self.label}{at} [{self.unit}]"


# In the column order of the kernels' output (M_RMS ... M_D_HAT_ERROR_RMS).
METRIC_RECORDS: tuple[Metric, ...] = (
    Metric("rms", "rad", "root mean square of the tracking error", "RMS"),
    Metric("l2", "rad", "Euclidean norm of the tracking error over the samples (no dt)", "L²"),
    Metric("iae", "rad s", "integral of |e| dt (trapezoid)", "IAE ∫"),
    Metric("itae", "rad s²", "integral of t |e| dt (trapezoid)", "ITAE ∫"),
    Metric("iae_sum", "rad", "sum of |e_k| over the samples, no dt (the paper's)", "IAE (Σ)"),
    Metric("itae_sum", "rad", "sum of k |e_k| over the samples, no dt (the paper's)", "ITAE (Σ)"),
    Metric("tau_rms", "N m", "root mean square of the applied torque", "τ RMS"),
    Metric("tau_max", "N m", "peak |τ|", "τ max"),
    Metric(
        "chattering",
        "N m",
        "total variation of the applied torque (the chattering index)",
        "TV(τ)",
        depends_on_dt=True,
    ),
    Metric(
        "chatter_hf",
        "N m",
        "root mean square of the applied torque's content above sim.chatter_cutoff",
        "τ RMS above f_h",
    ),
    Metric(
        "chatter_tv",
        "N m/s",
        "total variation of the torque over the control samples, per second",
        "TV(τ)/T at T_c",
    ),
    Metric(
        "d_hat_error_rms",
        "rad/s²",
        "root mean square of d_hat - d after ESTIMATE_SETTLE_TIME",
        "RMS(d̂ − d)",
        in_table=False,
    ),
)
METRICS: dict[str, Metric] = {m.name: m for m in METRIC_RECORDS}

# Views derived from the records (no second copy of any fact).
TABLE_METRICS: tuple[str, ...] = tuple(m.name for m in METRIC_RECORDS if m.in_table)
ALL_METRICS: tuple[str, ...] = tuple(METRICS)
UNITS: dict[str, str] = {m.name: m.unit for m in METRIC_RECORDS}
(
    M_RMS,
    M_L2,
    M_IAE,
    M_ITAE,
    M_IAE_SUM,
    M_ITAE_SUM,
    M_TAU_RMS,
    M_TAU_MAX,
    M_CHATTERING,
    M_CHATTER_HF,
    M_CHATTER_TV,
    M_D_HAT_ERROR_RMS,
) = range(12)
N_METRICS = len(ALL_METRICS)
ESTIMATE_SETTLE_TIME = 1.0  # [s] d_hat - d is scored from this time on

# Running sums per joint, updated sample by sample (so that batches need no traces).
(
    A_SUM_E2,
    A_SUM_ABS_E,
    A_SUM_K_ABS_E,
    A_ABS_E_FIRST,
    A_ABS_E_LAST,
    A_SUM_TAU2,
    A_MAX_ABS_TAU,
    A_TV_TAU,
    A_TAU_LAST,
    A_SUM_EST2,
    A_N_EST,
    A_N,
    A_HP_LAST,
    A_SUM_HP2,
    A_TV_CONTROL,
) = range(15)
ACC_WIDTH = 15
DEFAULT_CHATTER_CUTOFF = 200.0  # [Hz] f_h of chatter_hf: twice the paper's 100 Hz ripple


class MetricRate(NamedTuple):
    """What :func:`metrics_update` needs of the time grid (the loop passes its ``Grid``).

    ``control_every`` samples make one control period; ``chatter_pole`` is the pole of the
    discrete high-pass of ``chatter_hf`` (:func:`chatter_pole`).
    """

    control_every: int
    chatter_pole: float


@jitable
def is_control_sample(k, rate):
    """Whether sample ``k`` is a control sample, ``k % control_every == 0`` (for a caller
    that does not count them; the loop does, and passes it to :func:`metrics_update`)."""
    return count_mod(k, max(rate.control_every, 1)) == 0


def chatter_pole(cutoff: float, dt: float) -> float:
    """The pole ``a`` of the high-pass ``H(z) = (1 + a)/2 · (1 - z⁻¹)/(1 - a z⁻¹)``.

    The first-order high-pass ``s / (s + 2π f_h)`` discretised at step ``dt`` by the
    bilinear transform prewarped at ``f_h`` (docs/model.md §5): with ``t = tan(π f_h dt)``,
    ``a = (1 - t) / (1 + t)``. At a frequency f the gain is then
    ``|H| = t_f / sqrt(t_f² + t²)``, ``t_f = tan(π f dt)``: exactly ``1/√2`` at ``f_h``, at
    every step; 0 at DC and 1 at the Nyquist frequency. The pole equals the exact
    (zero-order-hold) pole ``exp(-2π f_h dt)`` to ``O((f_h dt)³)``.

    Parameters
    ----------
    cutoff : float
        ``f_h`` [Hz], below the Nyquist frequency ``1 / (2 dt)``.
    dt : float
        The plant step [s].

    Examples
    --------
    >>> a = chatter_pole(200.0, 1e-4)
    >>> abs(a - math.exp(-2 * math.pi * 200.0 * 1e-4)) < 1e-3
    True
    """
    t = math.tan(math.pi * cutoff * dt)
    return (1.0 - t) / (1.0 + t)


@jitable
def first_scored_index(dt: float, settle: float = ESTIMATE_SETTLE_TIME) -> int:
    """Index of the first sample ``t_k = k dt`` with ``t_k >= settle`` (to 1e-12 s)."""
    k = max(0, math.ceil((settle - 1e-12) / dt) - 1)
    while k * dt < settle - 1e-12:
        k += 1
    return k


@jitable
def metrics_update(acc, k, e, tau, est_err, scored, first, at_control, rate):
    """Add sample ``k`` (error e, torque tau, estimate error est_err) to the running sums.

    ``acc`` is (n, ACC_WIDTH), zero before the first sample; ``scored`` says whether the
    estimate error counts at this sample (t_k >= ESTIMATE_SETTLE_TIME), ``first`` whether
    it is the first, k = 0 (a constant False where the loop knows it is not), and
    ``at_control`` whether it is a control sample (``k % control_every == 0``: the loop
    knows, without a division); ``rate`` has the field ``chatter_pole`` of
    :class:`MetricRate` (the loop passes its time grid).

    The high-pass of ``chatter_hf`` runs here, one step per sample:
    ``y_k = a y_k-1 + (1 + a)/2 (tau_k - tau_k-1)``, at rest at the first sample
    (``y_0 = 0``). ``chatter_tv`` sums ``|tau_k - tau_k-1|`` over the control samples: the
    torque is held between them (docs/model.md §4), so this is the total variation of the
    sequence of commands. Written without a select between two loaded values (LLVM turns
    one into a load from a selected address, which stops the batched engine's lane loop
    from vectorizing): the control samples enter as a factor 0 or 1. Nor is any store
    conditional: a conditional store becomes a masked store in the lanes' loop, some ten
    times slower than a plain one; each sum takes its old value or the sample's by a select,
    the same numbers.
    """
    pole = rate.chatter_pole
    gain = 0.5 * (1.0 + pole)
    for i in range(e.shape[0]):
        ae = abs(e[i])
        acc[i, A_SUM_E2] += e[i] * e[i]
        acc[i, A_SUM_ABS_E] += ae
        acc[i, A_SUM_K_ABS_E] += k * ae
        acc[i, A_ABS_E_FIRST] = select(first, ae, acc[i, A_ABS_E_FIRST])
        du = select(first, 0.0, tau[i] - acc[i, A_TAU_LAST])
        acc[i, A_TV_TAU] += abs(du)
        y = pole * acc[i, A_HP_LAST] + gain * du
        acc[i, A_HP_LAST] = y
        acc[i, A_SUM_HP2] += y * y
        acc[i, A_TV_CONTROL] += abs(du) * select(at_control, 1.0, 0.0)
        acc[i, A_ABS_E_LAST] = ae
        acc[i, A_SUM_TAU2] += tau[i] * tau[i]
        # The peak by maxNum (a NaN |tau| leaves it as it is), not by a select: see max_num.
        acc[i, A_MAX_ABS_TAU] = max_num(acc[i, A_MAX_ABS_TAU], abs(tau[i]))
        acc[i, A_TAU_LAST] = tau[i]
        # + 0.0 leaves the sums as they are: they start at +0 and never hold -0.
        acc[i, A_SUM_EST2] += select(scored, est_err[i] * est_err[i], 0.0)
        acc[i, A_N_EST] += select(scored, 1.0, 0.0)
        acc[i, A_N] += 1.0


@jitable
def metrics_finalize(acc, dt, out):
    """The metrics of docs/model.md §5 from the running sums, into ``out`` (n, N_METRICS).

    Notes
    -----
    With N + 1 samples, ``t_k = k dt``:

    * rms = sqrt(Σ e² / (N+1)), l2 = sqrt(Σ e²), iae_sum = Σ |e|, itae_sum = Σ k |e|;
    * iae = dt (Σ |e| - (|e_0| + |e_N|)/2) — the trapezoid rule;
    * itae = dt² (Σ k |e| - N |e_N| / 2) — the trapezoid rule on t |e| (zero at t = 0);
    * tau_rms, tau_max = max |tau|, chattering = Σ |tau_k+1 - tau_k|;
    * chatter_hf = sqrt(Σ y² / (N+1)), y the high-passed tau (:func:`metrics_update`);
    * chatter_tv = Σ_k |tau_k - tau_k-1| / (N dt) over the control samples k >= 1 (the
      torque is held between them: the commands' total variation per second);
    * d_hat_error_rms over the scored samples (NaN when none was scored).
    """
    for i in range(acc.shape[0]):
        n_samples = acc[i, A_N]
        last = n_samples - 1.0
        out[i, M_RMS] = math.sqrt(acc[i, A_SUM_E2] / n_samples)
        out[i, M_L2] = math.sqrt(acc[i, A_SUM_E2])
        out[i, M_IAE] = dt * (
            acc[i, A_SUM_ABS_E] - 0.5 * (acc[i, A_ABS_E_FIRST] + acc[i, A_ABS_E_LAST])
        )
        out[i, M_ITAE] = dt * dt * (acc[i, A_SUM_K_ABS_E] - 0.5 * last * acc[i, A_ABS_E_LAST])
        out[i, M_IAE_SUM] = acc[i, A_SUM_ABS_E]
        out[i, M_ITAE_SUM] = acc[i, A_SUM_K_ABS_E]
        out[i, M_TAU_RMS] = math.sqrt(acc[i, A_SUM_TAU2] / n_samples)
        out[i, M_TAU_MAX] = acc[i, A_MAX_ABS_TAU]
        out[i, M_CHATTERING] = acc[i, A_TV_TAU]
        out[i, M_CHATTER_HF] = math.sqrt(acc[i, A_SUM_HP2] / n_samples)
        out[i, M_CHATTER_TV] = acc[i, A_TV_CONTROL] / (last * dt)
        if acc[i, A_N_EST] > 0.0:
            out[i, M_D_HAT_ERROR_RMS] = math.sqrt(acc[i, A_SUM_EST2] / acc[i, A_N_EST])
        else:
            out[i, M_D_HAT_ERROR_RMS] = math.nan


def _accumulate_arrays(e, tau, est_err, first_scored, dt, rate, acc, out):
    for k in range(e.shape[0]):
        at_control = is_control_sample(k, rate)
        metrics_update(
            acc, k, e[k], tau[k], est_err[k], k >= first_scored, k == 0, at_control, rate
        )
    metrics_finalize(acc, dt, out)


_accumulate_arrays_jit = compile_kernel(_accumulate_arrays)


def metric_table(
    e: Array,
    tau: Array | None = None,
    dt: float = 1.0,
    est_err: Array | None = None,
    first_scored: int = 0,
    control_every: int = 1,
    cutoff: float = DEFAULT_CHATTER_CUTOFF,
) -> Array:
    """Every metric of time-first arrays, shape (n, N_METRICS), columns :data:`ALL_METRICS`.

    The same :func:`metrics_update` / :func:`metrics_finalize` kernels run inside the
    simulation loop, so single runs, batches and recorded arrays agree exactly.
    ``control_every`` and ``cutoff`` [Hz] are those of the run (``sim.control_every``,
    ``sim.chatter_cutoff``); ``chatter_hf`` is NaN unless ``cutoff < 1 / (2 dt)``.
    """
    e = np.ascontiguousarray(e, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    tau = np.zeros_like(e) if tau is None else np.ascontiguousarray(tau, dtype=float)
    scored = est_err is not None
    est = np.ascontiguousarray(est_err, dtype=float) if scored else np.zeros_like(e)
    n = e.shape[1]
    acc, out = np.zeros((n, ACC_WIDTH)), np.zeros((n, N_METRICS))
    pole = chatter_pole(cutoff, dt) if 0.0 < cutoff < 0.5 / dt else math.nan
    rate = MetricRate(control_every=int(control_every), chatter_pole=pole)
    first = first_scored if scored else e.shape[0] + 1
    _accumulate_arrays_jit(e, tau, est, first, float(dt), rate, acc, out)
    return out


def rms(x: Array) -> Array:
    """Root mean square over time, per column: ``sqrt(mean(x²))``."""
    return metric_table(x)[:, M_RMS]


def l2(x: Array) -> Array:
    """Euclidean norm over time (no dt), per column: ``sqrt(sum(x²))``."""
    return metric_table(x)[:, M_L2]


def iae(e: Array, dt: float) -> Array:
    """∫ |e| dt by the trapezoid rule on the uniform grid of step ``dt``."""
    return metric_table(e, dt=dt)[:, M_IAE]


def itae(e: Array, dt: float) -> Array:
    """∫ t |e| dt by the trapezoid rule, ``t_k = k dt``."""
    return metric_table(e, dt=dt)[:, M_ITAE]


def iae_sum(e: Array) -> Array:
    """Σ_k |e_k| — the paper's Table 2 convention."""
    return metric_table(e)[:, M_IAE_SUM]


def itae_sum(e: Array) -> Array:
    """Σ_k k |e_k|, k the sample index — the paper's Table 2 convention."""
    return metric_table(e)[:, M_ITAE_SUM]


def peak(x: Array) -> Array:
    """max_k |x_k| per column."""
    x = np.asarray(x, dtype=float)
    return metric_table(np.zeros_like(x), x)[:, M_TAU_MAX]


def total_variation(x: Array) -> Array:
    """Σ_k |x_k+1 - x_k| per column (the chattering index when x is the torque)."""
    x = np.asarray(x, dtype=float)
    return metric_table(np.zeros_like(x), x)[:, M_CHATTERING]


def table_to_dict(table: Array, with_estimate: bool) -> dict[str, Array]:
    """Turn a (n, N_METRICS) table into ``{metric: array (n,)}``."""
    names = ALL_METRICS if with_estimate else TABLE_METRICS
    return {name: table[:, ALL_METRICS.index(name)].copy() for name in names}


def summary(result) -> dict[str, Array]:
    """All metrics of one :class:`~robosmc.sim.result.SimResult`, one value per joint.

    Returns
    -------
    dict
        ``TABLE_METRICS`` keys, plus ``d_hat_error_rms`` when the law estimates d.

    Examples
    --------
    >>> import robosmc
    >>> res = robosmc.simulate(robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.1}))
    >>> m = robosmc.metrics.summary(res)
    >>> sorted(m)[:4], m["rms"].shape
    (['chatter_hf', 'chatter_tv', 'chattering', 'iae'], (2,))
    """
    est = None if result.d_hat is None else result.d_hat - result.d
    sim = result.scenario.sim
    first = first_scored_index(result.dt)
    table = metric_table(
        result.e, result.tau, result.dt, est, first, sim.control_every, sim.chatter_cutoff
    )
    return table_to_dict(table, est is not None)

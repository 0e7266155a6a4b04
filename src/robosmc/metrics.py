"""Performance measures of Table 2 (SPEC §5), per joint, over all N + 1 samples.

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
=============  =====================================================================

For the proposed law also ``d_hat_error_rms``: the RMS of ``d_hat - d`` after 1 s.
Every function takes time-first arrays ``(N + 1, n)`` and returns one value per joint.
"""

from __future__ import annotations

import numpy as np

from robosmc.robots.base import Array

TABLE_METRICS: tuple[str, ...] = (
    "rms",
    "l2",
    "iae",
    "itae",
    "iae_sum",
    "itae_sum",
    "tau_rms",
    "tau_max",
    "chattering",
)
ESTIMATE_SETTLE_TIME = 1.0  # [s] d_hat - d is scored after this time


def rms(x: Array) -> Array:
    """Root mean square over time, per column."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.mean(x * x, axis=0))


def l2(x: Array) -> Array:
    """Euclidean norm over time (no dt), per column."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.sum(x * x, axis=0))


def _trapezoid(y: Array, dt: float) -> Array:
    return dt * (np.sum(y, axis=0) - 0.5 * (y[0] + y[-1]))


def iae(e: Array, dt: float) -> Array:
    """∫ |e| dt by the trapezoid rule on the uniform grid of step ``dt``."""
    return _trapezoid(np.abs(e), dt)


def itae(e: Array, dt: float) -> Array:
    """∫ t |e| dt by the trapezoid rule, ``t_k = k dt``."""
    e = np.abs(np.asarray(e, dtype=float))
    t = np.arange(e.shape[0]) * dt
    return _trapezoid(t[:, None] * e, dt)


def iae_sum(e: Array) -> Array:
    """Σ_k |e_k| — the paper's Table 2 convention."""
    return np.sum(np.abs(e), axis=0)


def itae_sum(e: Array) -> Array:
    """Σ_k k |e_k|, k the sample index — the paper's Table 2 convention."""
    e = np.abs(np.asarray(e, dtype=float))
    return np.arange(e.shape[0]) @ e


def peak(x: Array) -> Array:
    """max_k |x_k| per column."""
    return np.max(np.abs(x), axis=0)


def total_variation(x: Array) -> Array:
    """Σ_k |x_k+1 - x_k| per column (the chattering index when x is the torque)."""
    return np.sum(np.abs(np.diff(x, axis=0)), axis=0)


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
    >>> sorted(m)[:3], m["rms"].shape
    (['chattering', 'iae', 'iae_sum'], (2,))
    """
    e, dt = result.e, result.dt
    out = {
        "rms": rms(e),
        "l2": l2(e),
        "iae": iae(e, dt),
        "itae": itae(e, dt),
        "iae_sum": iae_sum(e),
        "itae_sum": itae_sum(e),
        "tau_rms": rms(result.tau),
        "tau_max": peak(result.tau),
        "chattering": total_variation(result.tau),
    }
    if result.d_hat is not None:
        settled = result.t >= ESTIMATE_SETTLE_TIME
        if np.any(settled):
            out["d_hat_error_rms"] = rms(result.d_hat[settled] - result.d[settled])
    return out

"""Figures of a run and of the paper's experiment (Figs 2–9).

Every function returns :class:`matplotlib.figure.Figure` objects attached to an Agg canvas;
nothing touches ``pyplot`` or its global state, so figures are garbage-collected like any
other object and the module is safe to use from scripts, tests and servers alike.

Long records (``N + 1 = 200 001`` samples for the paper's 20 s at ``dt = 1e-4``) are
decimated before plotting, honestly:

- :func:`minmax_decimate` keeps, in each of ``max_points / 2`` windows, the window's
  smallest and largest sample (in time order). At the resolution of a figure the result
  draws exactly like the full trace, so the 100 Hz chattering of a torque shows as the band
  it really is instead of being aliased away by plotting every k-th sample.
- :func:`peak_envelope` keeps the largest sample of each window; the log-scale ``|e|``
  panels use it (the window minimum of ``|e|`` is a zero crossing, meaningless on a log axis).
- Close-up panels plot every sample.

Colours are fixed per controller (:data:`CONTROLLER_COLORS`) across all figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robosmc import metrics
from robosmc.control.laws import LAWS
from robosmc.metrics import ESTIMATE_SETTLE_TIME, UNITS
from robosmc.robots.base import Array

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from robosmc.sim.result import SimResult

CONTROLLER_COLORS: dict[str, str] = {
    "ctc": "#1f77b4",  # blue
    "smc": "#ff7f0e",  # orange
    "ntsmc": "#2ca02c",  # green
    "stismc": "#d62728",  # red: the proposed law
}
CONTROLLER_LABELS: dict[str, str] = {name: law.display_label for name, law in LAWS.items()}
# The colours of plugin laws (docs/laws.md), in the order they are registered.
PLUGIN_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
# Axis units, from the metric records: positions and errors, torques, accelerations (d).
Q_UNIT, TAU_UNIT, D_UNIT = UNITS["rms"], UNITS["tau_rms"], UNITS["d_hat_error_rms"]
REFERENCE_COLOR = "black"
TRUTH_COLOR = "0.35"
MAX_POINTS = 4000  # points per decimated line (2000 min/max windows)
TRANSIENT_TRACKING = 3.0  # [s] length of the transient zoom of tracking and error figures
TRANSIENT_TORQUE = 0.5  # [s] length of the transient zoom of torque figures
CLOSE_UP = 0.05  # [s] length of the every-sample close-up (5 periods of the 100 Hz term)

# The paper's figure numbers: (kind, joint) -> figure number.
PAPER_FIGURES: dict[tuple[str, int], int] = {
    ("tracking", 1): 2,
    ("tracking", 2): 3,
    ("errors", 1): 4,
    ("errors", 2): 5,
    ("torque", 1): 6,
    ("torque", 2): 7,
    ("estimate", 1): 8,
    ("estimate", 2): 9,
}
_PAPER_CAPTIONS = {
    "tracking": "Joint {j} Position Tracking",
    "errors": "Joint {j} Position Tracking Error",
    "torque": "Joint {j} Position Tracking Control Input",
    "estimate": "Disturbance Estimation in Joint {j}",
}


# --------------------------------------------------------------------------- decimation


def minmax_decimate(t: Array, y: Array, max_points: int = MAX_POINTS) -> tuple[Array, Array]:
    """Keep each window's minimum and maximum sample, in time order.

    Parameters
    ----------
    t : array (N,)
        Sample times [s].
    y : array (N,)
        One signal sampled at ``t``.
    max_points : int
        At most about this many points are returned (two per window).

    Returns
    -------
    t_out, y_out : array (M,)
        Actual samples of ``(t, y)``, ``M <= max_points + 2``; the input itself when
        it is already short enough.

    Examples
    --------
    >>> t = np.arange(10.0)
    >>> y = np.array([0, 5, 1, 2, -3, 0, 0, 1, 0, 9.0])
    >>> minmax_decimate(t, y, max_points=4)[1].tolist()
    [5.0, -3.0, 0.0, 9.0]
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.shape[0]
    if n <= max_points:
        return t, y
    k = int(np.ceil(n / max(max_points // 2, 1)))
    n_bins = n // k
    blocks = y[: n_bins * k].reshape(n_bins, k)
    base = np.arange(n_bins) * k
    idx = np.sort(
        np.stack([base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1)], axis=1),
        axis=1,
    ).ravel()
    tail = np.arange(n_bins * k, n)
    if tail.size:
        tail = tail[[np.argmin(y[tail]), np.argmax(y[tail])]]
        idx = np.concatenate([idx, np.sort(tail)])
    return t[idx], y[idx]


def peak_envelope(t: Array, y: Array, max_bins: int = MAX_POINTS // 2) -> tuple[Array, Array]:
    """The largest sample of each of ``max_bins`` windows (for log-scale ``|e|`` panels).

    Parameters
    ----------
    t : array (N,)
        Sample times [s].
    y : array (N,)
        A non-negative signal, e.g. ``|e_i|``.
    max_bins : int
        Number of windows.

    Returns
    -------
    t_out, y_out : array (M,)
        Window-centre times and window maxima; the input when already short enough.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.shape[0]
    if n <= max_bins:
        return t, y
    k = int(np.ceil(n / max_bins))
    n_bins = n // k
    peaks = y[: n_bins * k].reshape(n_bins, k).max(axis=1)
    centres = t[: n_bins * k].reshape(n_bins, k).mean(axis=1)
    if n_bins * k < n:
        peaks = np.append(peaks, y[n_bins * k :].max())
        centres = np.append(centres, t[n_bins * k :].mean())
    return centres, peaks


def _window(t: Array, t0: float, t1: float) -> slice:
    i0 = int(np.searchsorted(t, t0, side="left"))
    i1 = int(np.searchsorted(t, t1, side="right"))
    return slice(i0, max(i1, i0 + 2))


# --------------------------------------------------------------------------- infrastructure


def new_figure(width: float, height: float) -> Figure:
    """An empty Figure (width x height inches) on an Agg canvas, without ``pyplot``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path, *, dpi: int = 100) -> Path:
    """Write ``fig`` as a PNG (or any format its suffix names) and return the path.

    Parameters
    ----------
    fig : Figure
        A figure from this module.
    path : str or Path
        Target file; its parent must exist.
    dpi : int
        Resolution [dots per inch].
    """
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def color_of(controller: str) -> str:
    """The fixed colour of a law in every figure (grey for an unknown name)."""
    if controller in CONTROLLER_COLORS:
        return CONTROLLER_COLORS[controller]
    plugins = [name for name in LAWS if name not in CONTROLLER_COLORS]
    if controller in plugins:  # a plugin law (docs/laws.md): the next colour, in order
        return PLUGIN_COLORS[plugins.index(controller) % len(PLUGIN_COLORS)]
    return "#7f7f7f"


def label_of(controller: str) -> str:
    """The display name of a law (e.g. "ST-ISMC (proposed)")."""
    if controller in CONTROLLER_LABELS:
        return CONTROLLER_LABELS[controller]
    return LAWS[controller].display_label if controller in LAWS else controller


def _rms(x: Array) -> float:
    """RMS of one signal, by the library's metric (:func:`robosmc.metrics.rms`)."""
    return float(metrics.rms(np.asarray(x)[:, None])[0])


def _tv(x: Array) -> float:
    """Total variation of one signal (the chattering index, :func:`robosmc.metrics`)."""
    return float(metrics.total_variation(np.asarray(x)[:, None])[0])


def _horizon(results: Sequence[SimResult]) -> float:
    return float(min(r.t[-1] for r in results))


def _close_up_window(t_final: float) -> tuple[float, float]:
    """A late, short window: from half the horizon, 50 ms (or a tenth of the horizon)."""
    t0 = 0.5 * t_final
    return t0, t0 + min(CLOSE_UP, 0.1 * t_final)


def _style(ax: Axes, ylabel: str, title: str, *, xlabel: str = "t [s]") -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="medium")
    ax.grid(True, alpha=0.3)


def _legend(fig: Figure, ax: Axes, ncols: int, title: str | None = None) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles,
            labels,
            loc="outside lower center",
            ncols=ncols,
            fontsize="small",
            title=title,
            title_fontsize="small",
        )


# --------------------------------------------------------------------------- panels


def _panel_position(ax: Axes, results, j: int, t0: float, t1: float, every: bool) -> None:
    for r in results:
        sl = _window(r.t, t0, t1)
        t, y = r.t[sl], r.q[sl, j]
        if not every:
            t, y = minmax_decimate(t, y)
        rms = _rms(r.e[:, j])
        ax.plot(
            t,
            y,
            color=color_of(r.controller),
            lw=1.2,
            label=f"{label_of(r.controller)}  (RMS e{j + 1} = {rms:.3g} rad)",
        )
    ref = results[0]
    sl = _window(ref.t, t0, t1)
    t, y = ref.t[sl], ref.q_ref[sl, j]
    if not every:
        t, y = minmax_decimate(t, y)
    ax.plot(t, y, color=REFERENCE_COLOR, ls="--", lw=1.4, label=f"desired q{j + 1}_ref")
    ax.set_xlim(t[0], t[-1])


def _panel_error_linear(ax: Axes, results, j: int, t0: float, t1: float) -> None:
    for r in results:
        sl = _window(r.t, t0, t1)
        t, y = minmax_decimate(r.t[sl], r.e[sl, j])
        ax.plot(t, y, color=color_of(r.controller), lw=1.2, label=label_of(r.controller))
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xlim(t0, t1)


def _panel_error_log(ax: Axes, results, j: int) -> None:
    floor = np.inf
    for r in results:
        t, y = peak_envelope(r.t, np.abs(r.e[:, j]))
        y = np.where(y > 0.0, y, np.nan)
        if np.any(np.isfinite(y)):
            floor = min(floor, float(np.nanmin(y)))
        ax.plot(t, y, color=color_of(r.controller), lw=1.2, label=label_of(r.controller))
    ax.set_yscale("log")
    if np.isfinite(floor):
        ax.set_ylim(bottom=max(floor * 0.5, 1e-14))
    ax.set_xlim(0.0, _horizon(results))


def _panel_torque(ax: Axes, results, j: int, t0: float, t1: float, every: bool) -> None:
    # The law with the widest chattering band goes at the bottom so it hides nothing.
    order = sorted(results, key=lambda r: -_tv(r.tau[:, j]))
    for z, r in enumerate(order):
        sl = _window(r.t, t0, t1)
        t, y = r.t[sl], r.tau[sl, j]
        if every:
            ax.step(t, y, where="post", color=color_of(r.controller), lw=1.0, zorder=2 + z)
        else:
            t, y = minmax_decimate(t, y)
            ax.plot(t, y, color=color_of(r.controller), lw=0.8, zorder=2 + z)
    for r in results:  # legend entries in the canonical order, with the torque figures
        tv = _tv(r.tau[:, j])
        ax.plot(
            [],
            [],
            color=color_of(r.controller),
            label=(
                f"{label_of(r.controller)}  (max|τ{j + 1}| = {np.max(np.abs(r.tau[:, j])):.3g}"
                f" {TAU_UNIT}, RMS {_rms(r.tau[:, j]):.3g} {TAU_UNIT}, TV {tv:.3g} {TAU_UNIT})"
            ),
        )
    ax.set_xlim(t0, t1)


def _panel_estimate(ax: Axes, r: SimResult, j: int, t0: float, t1: float, every: bool) -> None:
    sl = _window(r.t, t0, t1)
    t = r.t[sl]
    d, d_hat = r.d[sl, j], r.d_hat[sl, j]
    settled = r.t >= ESTIMATE_SETTLE_TIME
    err = (
        f" (RMS d̂−d after {ESTIMATE_SETTLE_TIME:g} s = "
        f"{_rms(r.d_hat[settled, j] - r.d[settled, j]):.3g} {D_UNIT})"
        if np.any(settled)
        else ""
    )
    if every:
        ax.plot(t, d, color=TRUTH_COLOR, lw=1.6, label=f"true lumped disturbance d{j + 1}")
        ax.plot(
            t, d_hat, color=color_of(r.controller), lw=1.2, label=f"estimate d̂{j + 1} = −v{err}"
        )
    else:
        ax.plot(
            *minmax_decimate(t, d),
            color=TRUTH_COLOR,
            lw=0.8,
            label=f"true lumped disturbance d{j + 1}",
        )
        ax.plot(
            *minmax_decimate(t, d_hat),
            color=color_of(r.controller),
            lw=0.8,
            alpha=0.9,
            label=f"estimate d̂{j + 1} = −v{err}",
        )
    ax.set_xlim(t[0], t[-1])


# --------------------------------------------------------------------------- figures


def _check(results: Sequence[SimResult], joints: Sequence[int]) -> list[SimResult]:
    results = list(results)
    if not results:
        raise ValueError("need at least one result to plot")
    n = results[0].q.shape[1]
    for j in joints:
        if not 1 <= j <= n:
            raise ValueError(f"joint must be in 1..{n}, got {j}")
    return results


def _suptitle(fig: Figure, kind: str, joints: Sequence[int], results, title: str | None) -> None:
    if title is None:
        q0 = tuple(float(x) for x in results[0].scenario.initial.q0)
        names = ", ".join(label_of(r.controller) for r in results)
        what = {
            "tracking": "position tracking",
            "errors": "tracking error",
            "torque": "control torque",
            "estimate": "disturbance estimate",
        }[kind]
        js = ", ".join(str(j) for j in joints)
        title = f"Joint {js} {what} — {names}, q(0) = {q0}"
    fig.suptitle(title, fontsize="large", weight="bold")


def tracking_figure(
    results: Sequence[SimResult], joints: Sequence[int] = (1,), *, title: str | None = None
) -> Figure:
    """Joint positions of one or more runs against the desired trajectory.

    One row per joint: (a) the whole horizon, (b) the first 3 s, where the laws differ.

    Parameters
    ----------
    results : sequence of SimResult
        Runs on the same reference and time grid (e.g. the four laws of the paper).
    joints : sequence of int
        1-based joint numbers, one row each.
    title : str, optional
        Figure title; a descriptive default names the joints, laws and q(0).

    Returns
    -------
    Figure
    """
    results = _check(results, joints)
    t_final = _horizon(results)
    t_zoom = min(TRANSIENT_TRACKING, t_final)
    fig = new_figure(12.0, 1.2 + 3.4 * len(joints))
    axes = fig.subplots(len(joints), 2, squeeze=False, width_ratios=[1.6, 1.0])
    for row, j in enumerate(joints):
        a, b = axes[row]
        _panel_position(a, results, j - 1, 0.0, t_final, every=False)
        _style(a, f"q{j} [{Q_UNIT}]", f"(a) joint {j}, 0–{t_final:g} s")
        _panel_position(b, results, j - 1, 0.0, t_zoom, every=False)
        _style(b, f"q{j} [{Q_UNIT}]", f"(b) zoom: first {t_zoom:g} s")
    _suptitle(fig, "tracking", joints, results, title)
    _legend(fig, axes[0, 0], ncols=min(len(results) + 1, 3))
    return fig


def error_figure(
    results: Sequence[SimResult], joints: Sequence[int] = (1,), *, title: str | None = None
) -> Figure:
    """Tracking errors ``e = q - q_ref``: linear over the transient, log ``|e|`` overall.

    One row per joint: (a) ``e_j`` [rad] over the first 3 s, (b) the peak ``|e_j|`` per
    10 ms window over the whole horizon on a log axis, where errors that differ by orders
    of magnitude stay visible.

    Parameters
    ----------
    results : sequence of SimResult
        Runs on the same time grid.
    joints : sequence of int
        1-based joint numbers, one row each.
    title : str, optional
        Figure title.

    Returns
    -------
    Figure
    """
    results = _check(results, joints)
    t_final = _horizon(results)
    t_zoom = min(TRANSIENT_TRACKING, t_final)
    fig = new_figure(12.0, 1.2 + 3.4 * len(joints))
    axes = fig.subplots(len(joints), 2, squeeze=False)
    for row, j in enumerate(joints):
        a, b = axes[row]
        _panel_error_linear(a, results, j - 1, 0.0, t_zoom)
        _style(a, f"e{j} = q{j} − q{j}_ref [{Q_UNIT}]", f"(a) joint {j} error, first {t_zoom:g} s")
        _panel_error_log(b, results, j - 1)
        window = t_final / (MAX_POINTS // 2)
        _style(
            b,
            f"|e{j}| [{Q_UNIT}] (peak per {window * 1e3:.3g} ms)",
            f"(b) |e{j}| on a log scale, 0–{t_final:g} s",
        )
    _suptitle(fig, "errors", joints, results, title)
    _legend(fig, axes[0, 0], ncols=len(results))
    return fig


def torque_figure(
    results: Sequence[SimResult], joints: Sequence[int] = (1,), *, title: str | None = None
) -> Figure:
    """Applied torques: whole horizon, start-up transient, and an every-sample close-up.

    One row per joint: (a) the whole horizon as a min/max envelope (the chattering band is
    real, not an artefact), (b) the first 0.5 s, (c) 50 ms at mid-horizon with every
    zero-order-hold sample drawn as a step.

    Parameters
    ----------
    results : sequence of SimResult
        Runs on the same time grid.
    joints : sequence of int
        1-based joint numbers, one row each.
    title : str, optional
        Figure title.

    Returns
    -------
    Figure
    """
    results = _check(results, joints)
    t_final = _horizon(results)
    t_zoom = min(TRANSIENT_TORQUE, t_final)
    c0, c1 = _close_up_window(t_final)
    fig = new_figure(14.0, 1.6 + 3.4 * len(joints))
    axes = fig.subplots(len(joints), 3, squeeze=False, width_ratios=[1.5, 1.0, 1.0])
    for row, j in enumerate(joints):
        a, b, c = axes[row]
        _panel_torque(a, results, j - 1, 0.0, t_final, every=False)
        _style(a, f"τ{j} [{TAU_UNIT}]", f"(a) joint {j}, 0–{t_final:g} s (min/max envelope)")
        _panel_torque(b, results, j - 1, 0.0, t_zoom, every=False)
        _style(b, f"τ{j} [{TAU_UNIT}]", f"(b) start-up, first {t_zoom:g} s")
        _panel_torque(c, results, j - 1, c0, c1, every=True)
        _style(c, f"τ{j} [{TAU_UNIT}]", f"(c) close-up {c0:g}–{c1:g} s, every sample")
    _suptitle(fig, "torque", joints, results, title)
    dt = results[0].dt
    _legend(
        fig,
        axes[0, 0],
        ncols=2,
        title=f"TV = Σ_k |τ_k+1 − τ_k|, the chattering index, at dt = {dt:g} s",
    )
    return fig


def estimate_figure(
    result: SimResult, joints: Sequence[int] = (1,), *, title: str | None = None
) -> Figure:
    """The proposed law's disturbance estimate ``d_hat = -v`` against the true ``d``.

    Both in acceleration units [rad/s²] (``ë = w + d``). One row per joint: (a) the whole
    horizon (min/max envelopes), (b) the first second, where ``v`` converges, (c) 50 ms at
    mid-horizon, every sample, where the 100 Hz part of ``d`` shows.

    Parameters
    ----------
    result : SimResult
        A run of a law that estimates ``d`` (``result.d_hat`` not None).
    joints : sequence of int
        1-based joint numbers, one row each.
    title : str, optional
        Figure title.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        If the run has no estimate.
    """
    if result.d_hat is None:
        raise ValueError(f"the {result.controller!r} run has no disturbance estimate d_hat")
    (result,) = _check([result], joints)
    t_final = float(result.t[-1])
    t_zoom = min(ESTIMATE_SETTLE_TIME, t_final)
    c0, c1 = _close_up_window(t_final)
    fig = new_figure(14.0, 1.4 + 3.4 * len(joints))
    axes = fig.subplots(len(joints), 3, squeeze=False, width_ratios=[1.5, 1.0, 1.0])
    for row, j in enumerate(joints):
        a, b, c = axes[row]
        ylabel = f"d{j} [{D_UNIT}]"
        _panel_estimate(a, result, j - 1, 0.0, t_final, every=False)
        _style(a, ylabel, f"(a) joint {j}, 0–{t_final:g} s (min/max envelope)")
        _panel_estimate(b, result, j - 1, 0.0, t_zoom, every=False)
        _style(b, ylabel, f"(b) convergence, first {t_zoom:g} s")
        _panel_estimate(c, result, j - 1, c0, c1, every=True)
        _style(c, ylabel, f"(c) close-up {c0:g}–{c1:g} s, every sample")
    _suptitle(fig, "estimate", joints, [result], title)
    _legend(fig, axes[0, 0], ncols=2)
    return fig


_BUILDERS = {
    "tracking": tracking_figure,
    "errors": error_figure,
    "torque": torque_figure,
}


def paper_figures(results: Sequence[SimResult]) -> dict[str, Figure]:
    """The paper's Figs 2–9 from the runs of its four laws (one start).

    Parameters
    ----------
    results : sequence of SimResult
        One run per law, from the same start (the paper's figures: q(0) = (1.0, 1.5)); the
        run of the law with an estimate (``stismc``) gives Figs 8–9.

    Returns
    -------
    dict
        ``{"fig2": Figure, …, "fig9": Figure}``; Figs 8–9 are absent when no run has an
        estimate.
    """
    results = _check(results, (1, 2))
    q0 = tuple(float(x) for x in results[0].scenario.initial.q0)
    estimating = [r for r in results if r.d_hat is not None]
    figures: dict[str, Figure] = {}
    for (kind, j), num in sorted(PAPER_FIGURES.items(), key=lambda kv: kv[1]):
        caption = _PAPER_CAPTIONS[kind].format(j=j)
        title = f"Fig. {num}. {caption}  (cf. the paper's Fig. {num}; q(0) = {q0}, dq(0) = 0)"
        if kind == "estimate":
            if not estimating:
                continue
            figures[f"fig{num}"] = estimate_figure(estimating[0], (j,), title=title)
        else:
            figures[f"fig{num}"] = _BUILDERS[kind](results, (j,), title=title)
    return figures


def plot_run(result: SimResult | Sequence[SimResult]) -> dict[str, Figure]:
    """The figures of ``robosmc run``: every joint in each figure, one or several laws.

    Parameters
    ----------
    result : SimResult or sequence of SimResult
        One run, or runs of several laws on the same scenario (``[compare]`` tables).

    Returns
    -------
    dict
        ``"tracking"``, ``"errors"``, ``"torque"`` and, when a law estimates the
        disturbance, ``"estimate"`` (of the first such law) → Figure.
    """
    results = list(result) if isinstance(result, Sequence) else [result]
    first = results[0]
    joints = tuple(range(1, first.q.shape[1] + 1))
    name = first.scenario.name
    label = label_of(first.controller) if len(results) == 1 else "four laws"
    if 1 < len(results) != 4:
        label = f"{len(results)} laws"
    figures = {
        "tracking": tracking_figure(results, joints, title=f"{name}: position tracking — {label}"),
        "errors": error_figure(results, joints, title=f"{name}: tracking error — {label}"),
        "torque": torque_figure(results, joints, title=f"{name}: control torque — {label}"),
    }
    estimating = [r for r in results if r.d_hat is not None]
    if estimating:
        figures["estimate"] = estimate_figure(
            estimating[0],
            joints,
            title=f"{name}: disturbance estimate d̂ = −v vs true d [{D_UNIT}] — "
            f"{label_of(estimating[0].controller)}",
        )
    return figures

"""Figures of a study: distributions per controller, grid maps, sensitivities, the worst case.

Like :mod:`robosmc.plots` (whose colours and decimation it uses), every function returns a
:class:`matplotlib.figure.Figure` on an Agg canvas and never touches ``pyplot``; matplotlib
is imported inside the functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from robosmc.metrics import UNITS
from robosmc.plots import color_of, label_of, minmax_decimate, new_figure
from robosmc.robots.base import Array

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

MAX_SCATTER = 2000  # points per controller in a sensitivity panel


def _wide(values: Array) -> bool:
    """Whether positive values span more than two decades (then: log axis)."""
    v = values[np.isfinite(values)]
    return v.size > 1 and bool(np.all(v > 0)) and v.max() / v.min() > 100.0


def distribution_figure(
    data: Mapping[str, Mapping[str, Array]],
    metrics: Sequence[str],
    units: Mapping[str, str],
    *,
    title: str = "",
    colors: Mapping[str, str] | None = None,
) -> Figure:
    """Box plots of each metric per controller, one panel per metric and joint.

    Parameters
    ----------
    data : mapping
        ``data[controller][f"{metric}_j{joint}"]`` → values over the samples (NaN for a
        diverged sample; left out, and counted in the panel's title).
    metrics : sequence of str
        Metric names (rows of panels).
    units : mapping
        Unit of each metric.
    title : str
        Figure title.
    colors : mapping, optional
        Box colour per key of ``data`` (default: the controllers' colours).

    Returns
    -------
    Figure
        Boxes span the quartiles, whiskers the 5th to 95th percentiles, the white line is
        the median; the points beyond are drawn small.
    """
    controllers = list(data)
    cols = sorted({k.rsplit("_j", 1)[1] for c in controllers for k in data[c]}, key=int)
    fig = new_figure(3.2 * len(cols) + 0.6, 2.4 * len(metrics) + 0.6)
    axes = fig.subplots(len(metrics), len(cols), squeeze=False)
    for i, m in enumerate(metrics):
        for j, joint in enumerate(cols):
            ax = axes[i][j]
            key = f"{m}_j{joint}"
            series = [np.asarray(data[c].get(key, []), dtype=float) for c in controllers]
            finite = [s[np.isfinite(s)] for s in series]
            shown = [(c, f) for c, f in zip(controllers, finite, strict=True) if f.size]
            if not shown:
                ax.set_axis_off()
                continue
            box = ax.boxplot(
                [f for _, f in shown],
                whis=(5, 95),
                patch_artist=True,
                widths=0.6,
                medianprops={"color": "white", "lw": 1.5},
                flierprops={"marker": ".", "markersize": 2, "alpha": 0.4},
            )
            for patch, (c, _) in zip(box["boxes"], shown, strict=True):
                patch.set_facecolor((colors or {}).get(c, color_of(c)))
            ax.set_xticks(range(1, len(shown) + 1), [c for c, _ in shown])
            if _wide(np.concatenate([f for _, f in shown])):
                ax.set_yscale("log")
            n_div = sum(int((~np.isfinite(s)).sum()) for s in series)
            extra = f" ({n_div} diverged)" if n_div else ""
            ax.set_title(f"{m}, joint {joint}{extra}", fontsize="medium")
            ax.set_ylabel(f"{m} [{units.get(m, '-')}]")
            ax.grid(True, axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def grid_heatmap(
    x_path: str,
    x_values: Sequence[float],
    y_path: str,
    y_values: Sequence[float],
    maps: Mapping[str, Array],
    diverged: Mapping[str, Array],
    *,
    label: str,
    title: str = "",
) -> Figure:
    """One heat map per controller of a score over a 2-D grid.

    Parameters
    ----------
    x_path, y_path : str
        The two grid paths (columns and rows of each map).
    x_values, y_values : sequence
        Their values.
    maps : mapping of str to array (len(y_values), len(x_values))
        The score per controller (e.g. the median over the random samples).
    diverged : mapping of str to array (len(y_values), len(x_values))
        Diverged samples per cell (shown as ``×k``).
    label : str
        Colour bar label.
    title : str
        Figure title.
    """
    from matplotlib.colors import LogNorm, Normalize

    controllers = list(maps)
    stacked = np.concatenate([np.ravel(maps[c]) for c in controllers])
    finite = stacked[np.isfinite(stacked)]
    if finite.size and np.all(finite > 0) and finite.max() / finite.min() > 10:
        norm = LogNorm(finite.min(), finite.max())
    elif finite.size:
        norm = Normalize(finite.min(), finite.max())
    else:
        norm = Normalize(0, 1)
    ncols = min(len(controllers), 2)
    nrows = -(-len(controllers) // ncols)
    fig = new_figure(4.6 * ncols + 1.0, 3.8 * nrows + 0.6)
    axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False))
    image = None
    annotate = len(x_values) * len(y_values) <= 144
    digits = 3
    if finite.size > 1 and finite.max() > finite.min():  # enough digits to tell cells apart
        spread = (finite.max() - finite.min()) / np.abs(finite).max()
        digits = int(np.clip(np.ceil(-np.log10(spread)) + 2, 3, 8))
    for k, ax in enumerate(axes.ravel()):
        if k >= len(controllers):
            ax.set_axis_off()
            continue
        c = controllers[k]
        z = np.asarray(maps[c], dtype=float)
        image = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", norm=norm)
        ax.set_xticks(range(len(x_values)), [f"{v:.3g}" for v in x_values], rotation=45)
        ax.set_yticks(range(len(y_values)), [f"{v:.3g}" for v in y_values])
        ax.set_xlabel(x_path)
        ax.set_ylabel(y_path)
        ax.set_title(label_of(c), fontsize="medium")
        if annotate:
            div = np.asarray(diverged[c])
            for iy in range(z.shape[0]):
                for ix in range(z.shape[1]):
                    text = "div." if not np.isfinite(z[iy, ix]) else f"{z[iy, ix]:.{digits}g}"
                    if div[iy, ix] and np.isfinite(z[iy, ix]):
                        text += f"\n×{int(div[iy, ix])}"
                    bright = np.isfinite(z[iy, ix]) and norm(z[iy, ix]) > 0.6
                    color = "k" if bright else "w"
                    ax.text(ix, iy, text, ha="center", va="center", fontsize=7, color=color)
    if image is not None:
        bar = fig.colorbar(image, ax=axes.ravel().tolist(), label=label, shrink=0.9)
        if not isinstance(norm, LogNorm):
            bar.formatter.set_useOffset(False)
            bar.update_ticks()
    if title:
        fig.suptitle(title)
    return fig


def grid_lines(
    path: str,
    values: Sequence[float],
    median: Mapping[str, Array],
    p95: Mapping[str, Array],
    *,
    label: str,
    title: str = "",
) -> Figure:
    """The median (line) and 95th percentile (dashed) of a score along a 1-D grid."""
    fig = new_figure(6.4, 4.0)
    ax = fig.subplots()
    x = np.asarray(values, dtype=float)
    for c in median:
        ax.plot(x, median[c], "o-", color=color_of(c), label=f"{label_of(c)} median")
        ax.plot(x, p95[c], "--", color=color_of(c), alpha=0.7, label=f"{label_of(c)} p95")
    if _wide(np.concatenate([np.asarray(v, dtype=float) for v in median.values()])):
        ax.set_yscale("log")
    if x.size > 1 and np.all(x > 0) and x.max() / x.min() > 20:
        ax.set_xscale("log")
    ax.set_xlabel(path)
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title, fontsize="medium")
    return fig


def sensitivity_figure(
    factors: Mapping[str, Mapping[str, Array]],
    scores: Mapping[str, Array],
    *,
    label: str,
    title: str = "",
) -> Figure:
    """The score against each sampled factor, one point per sample and controller.

    Parameters
    ----------
    factors : mapping
        ``factors[name][controller]`` → the factor's value on that controller's rows (one
        panel per factor).
    scores : mapping of str to array
        ``scores[controller]``: the score of the same rows (a diverged row is left out).
    label : str
        The score's axis label.
    title : str
        Figure title.
    """
    names = list(factors)
    ncols = min(len(names), 3)
    nrows = -(-len(names) // ncols)
    fig = new_figure(4.2 * ncols, 3.2 * nrows + 0.4)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    rng = np.random.default_rng(0)  # only thins the points drawn
    for k, ax in enumerate(axes):
        if k >= len(names):
            ax.set_axis_off()
            continue
        for c, y in scores.items():
            x, y = np.asarray(factors[names[k]][c], dtype=float), np.asarray(y, dtype=float)
            if x.size > MAX_SCATTER:
                keep = rng.choice(x.size, MAX_SCATTER, replace=False)
                x, y = x[keep], y[keep]
            ax.scatter(x, y, s=4, alpha=0.5, color=color_of(c), label=label_of(c))
        if _wide(np.concatenate([np.asarray(v, dtype=float) for v in scores.values()])):
            ax.set_yscale("log")
        ax.set_xlabel(names[k])
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="small", markerscale=3)
    if title:
        fig.suptitle(title)
    return fig


def worst_case_figure(cases: Sequence[Mapping[str, object]], *, title: str = "") -> Figure:
    """Tracking error and torque of each controller's worst sample over time.

    Parameters
    ----------
    cases : sequence of mapping
        One per controller: ``controller``, ``row``, ``t`` (T,), ``e`` (T, n), ``tau`` (T, n)
        and ``t_stop`` (NaN when the run completed).
    title : str
        Figure title.
    """
    n = int(np.asarray(cases[0]["e"]).shape[1])
    fig = new_figure(5.2 * n, 6.0)
    axes = fig.subplots(2, n, squeeze=False, sharex=True)
    for case in cases:
        c = str(case["controller"])
        t = np.asarray(case["t"], dtype=float)
        e = np.asarray(case["e"], dtype=float)
        tau = np.asarray(case["tau"], dtype=float)
        stop = float(case.get("t_stop", np.nan))  # type: ignore[arg-type]
        keep = t <= stop if np.isfinite(stop) else slice(None)
        label = f"{label_of(c)}, row {case['row']}" + (
            f" (diverged at {stop:.3g} s)" if np.isfinite(stop) else ""
        )
        for j in range(n):
            te, ej = minmax_decimate(t[keep], e[keep, j])
            axes[0][j].plot(te, ej, color=color_of(c), lw=0.8, label=label)
            axes[1][j].plot(*minmax_decimate(t[keep], tau[keep, j]), color=color_of(c), lw=0.6)
    for j in range(n):
        axes[0][j].set_ylabel(f"e{j + 1} [{UNITS['rms']}]")
        axes[0][j].set_title(f"joint {j + 1}: tracking error", fontsize="medium")
        axes[1][j].set_ylabel(f"tau{j + 1} [{UNITS['tau_rms']}]")
        axes[1][j].set_title(f"joint {j + 1}: torque", fontsize="medium")
        axes[1][j].set_xlabel("t [s]")
        for ax in (axes[0][j], axes[1][j]):
            ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return fig

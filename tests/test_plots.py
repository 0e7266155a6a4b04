"""Figures build from short runs, with labelled axes, legends and honest decimation."""

from __future__ import annotations

import numpy as np
import pytest

import robosmc
from robosmc import plots
from robosmc.experiments.paper import PAPER_CONTROLLERS


@pytest.fixture(scope="module")
def results():
    return [
        robosmc.simulate(robosmc.paper_scenario(c).replace(**{"sim.t_final": 0.6}))
        for c in PAPER_CONTROLLERS
    ]


def _assert_readable(fig):
    axes = fig.get_axes()
    assert axes
    for ax in axes:
        assert ax.get_xlabel(), ax.get_title()
        assert ax.get_ylabel(), ax.get_title()
        assert "[" in ax.get_ylabel()  # a unit
        assert ax.lines
    assert fig.legends or any(ax.get_legend() is not None for ax in axes)
    assert fig.get_suptitle()


def test_paper_figures_2_to_9(results):
    figs = plots.paper_figures(results)
    assert list(figs) == [f"fig{k}" for k in range(2, 10)]
    for name, fig in figs.items():
        _assert_readable(fig)
        num = name.removeprefix("fig")
        assert f"Fig. {num}." in fig.get_suptitle()
    assert "rad/s²" in figs["fig8"].get_axes()[0].get_ylabel()
    assert figs["fig4"].get_axes()[1].get_yscale() == "log"


def test_colours_are_fixed_per_controller(results):
    fig = plots.tracking_figure(results, (1,))
    colours = {line.get_label().split()[0]: line.get_color() for line in fig.get_axes()[0].lines}
    assert colours["CTC"] == plots.CONTROLLER_COLORS["ctc"]
    assert colours["ST-ISMC"] == plots.CONTROLLER_COLORS["stismc"]


def test_plot_run_has_estimate_only_for_the_proposed_law(results, tmp_path):
    by_law = dict(zip(PAPER_CONTROLLERS, results, strict=True))
    figs = plots.plot_run(by_law["stismc"])
    assert set(figs) == {"tracking", "errors", "torque", "estimate"}
    for fig in figs.values():
        _assert_readable(fig)
        assert len(fig.get_axes()) >= 4  # both joints
    assert set(plots.plot_run(by_law["ctc"])) == {"tracking", "errors", "torque"}
    path = plots.save_figure(figs["torque"], tmp_path / "torque.png", dpi=40)
    assert path.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="no disturbance estimate"):
        plots.estimate_figure(by_law["ctc"])


def test_minmax_decimation_keeps_the_extremes_of_a_fast_oscillation():
    t = np.linspace(0.0, 20.0, 200_001)
    y = np.sin(2 * np.pi * 100.0 * t) + 0.1 * t  # 100 Hz on a slow ramp
    td, yd = plots.minmax_decimate(t, y, max_points=4000)
    assert yd.size <= 4002
    assert np.all(np.diff(td) >= 0.0)
    assert np.isin(yd, y).all()  # real samples, no interpolation
    assert yd.max() == y.max() and yd.min() == y.min()
    # every-k-th sampling would alias the 100 Hz term away; the envelope keeps its ±1 band
    windows = np.array_split(np.arange(yd.size), 20)
    spans = [yd[w].max() - yd[w].min() for w in windows]
    assert min(spans) > 1.9


def test_peak_envelope_bounds_the_signal():
    t = np.arange(10_000) * 1e-3
    y = np.abs(np.sin(t * 37.0)) * np.exp(-t)
    tc, peaks = plots.peak_envelope(t, y, max_bins=100)
    assert peaks.size == 100
    assert np.isclose(peaks.max(), y.max())
    assert np.all(np.interp(t[::100] + 0.05, tc, peaks) > 0.0)


def test_bad_joint_is_refused(results):
    with pytest.raises(ValueError, match="joint"):
        plots.error_figure(results, (3,))

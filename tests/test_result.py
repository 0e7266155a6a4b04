"""A saved run reads back as it was: SimResult.save and SimResult.load (docs/model.md §4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import robosmc
from robosmc.errors import ConfigError
from robosmc.sim.result import SimResult


def assert_same_run(loaded: SimResult, saved: SimResult) -> None:
    """Every attribute equal: arrays bit for bit (dtype, shape, values), the rest by ==."""
    for f in dataclasses.fields(SimResult):
        a, b = getattr(loaded, f.name), getattr(saved, f.name)
        if b is None:
            assert a is None, f.name
        elif isinstance(b, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
            assert not a.flags.writeable, f.name
        elif f.name == "loop_metrics":
            assert set(a) == set(b)
            for key, value in b.items():
                np.testing.assert_array_equal(a[key], value, err_msg=key)
        elif isinstance(b, Exception):
            assert type(a) is type(b) and str(a) == str(b), f.name
        elif isinstance(b, float) and np.isnan(b):
            assert np.isnan(a), f.name
        else:
            assert a == b and type(a) is type(b), f.name


@pytest.mark.parametrize("controller", robosmc.control.LAW_NAMES)
def test_save_then_load_round_trips(controller, tmp_path):
    sc = robosmc.paper_scenario(controller).replace(**{"sim.t_final": 0.03})
    res = robosmc.simulate(sc)
    path = tmp_path / "run.npz"
    res.save(path)
    loaded = SimResult.load(path)
    assert_same_run(loaded, res)
    assert loaded.scenario == sc
    # The metrics of the loaded record agree with those the loop accumulated.
    summary = robosmc.metrics.summary(loaded)
    assert set(summary) == set(res.loop_metrics)
    for key, value in res.loop_metrics.items():
        np.testing.assert_allclose(summary[key], value, rtol=1e-12, atol=1e-15, err_msg=key)


def test_a_scenario_off_every_default_round_trips(tmp_path):
    """Per-joint gains, limits, a filter, noise, a control period, a name: all come back."""
    sc = robosmc.paper_scenario("smc").replace(
        **{
            "name": "off-default",
            "controller.k1": [4.0, 5.5],
            "robot.m2": 1.7,
            "sim.t_final": 0.02,
            "sim.tau_max": [50.0, 9.0],
            "sim.tau_filter_tc": 2e-3,
            "sim.control_every": 3,
            "noise.q_std": 1e-4,
            "noise.dq_std": 1e-3,
            "noise.seed": 9,
            "initial.q0": [0.9, 1.6],
        }
    )
    res = robosmc.simulate(sc)
    res.save(tmp_path / "run.npz")
    loaded = SimResult.load(tmp_path / "run.npz")
    assert loaded.scenario == sc
    assert_same_run(loaded, res)
    # The loaded scenario reproduces the run.
    assert_same_run(robosmc.simulate(loaded.scenario), res)


def test_npz_suffix_is_added_as_save_adds_it(tmp_path):
    res = robosmc.simulate(robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.01}))
    res.save(str(tmp_path / "run"))
    assert (tmp_path / "run.npz").is_file()
    assert_same_run(SimResult.load(tmp_path / "run"), res)
    assert_same_run(SimResult.load(str(tmp_path / "run.npz")), res)


def test_loading_a_file_that_is_no_saved_run_names_the_missing_entry(tmp_path):
    path = tmp_path / "other.npz"
    np.savez_compressed(path, t=np.zeros(3))
    with pytest.raises(ConfigError) as info:
        SimResult.load(path)
    assert info.value.field == "scenario"


def test_a_diverged_run_round_trips(tmp_path):
    """Status, stop time, the reason and the cut traces come back; metrics stay NaN."""
    sc = robosmc.paper_scenario("ctc").replace(
        **{"sim.t_final": 0.5, "sim.dt": 1e-3, "controller.kp": 1.6e7, "controller.kv": 0.0}
    )
    res = robosmc.simulate(sc)
    assert res.diverged and res.t.shape[0] < sc.sim.n_steps + 1
    res.save(tmp_path / "run.npz")
    loaded = SimResult.load(tmp_path / "run.npz")
    assert loaded.diverged and loaded.t_stop == res.t_stop
    assert_same_run(loaded, res)
    with pytest.raises(type(res.divergence), match=r"^ctc: simulation diverged"):
        loaded.raise_if_diverged()

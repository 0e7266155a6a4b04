"""The speed baselines compute the same runs as the engine (so the ratios are honest)."""

from __future__ import annotations

import numpy as np

import robosmc
from robosmc.bench_numpy import numpy_batch_rms
from robosmc.sim.simulate import expand


def test_numpy_baseline_computes_the_same_runs():
    base = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.3})
    scenarios = expand(base, {"robot.m1": np.array([0.45, 0.55]), "robot.m2": [1.3, 1.7]})
    engine = robosmc.simulate_batch(scenarios).metrics["rms"]
    np.testing.assert_allclose(numpy_batch_rms(scenarios), engine, rtol=1e-8)


def test_bench_batch_json_fields():
    from robosmc.bench import bench_batch

    res = bench_batch(8, t_final=0.05, threads=1, numpy_t_final=0.02, single_subset=2)
    for key in (
        "batch_scenario_steps_per_s",
        "threads",
        "single_run_ms",
        "peak_rss_mb",
        "single_loop_scenario_steps_per_s",
        "numpy_scenario_steps_per_s",
    ):
        assert key in res
    assert set(res["single_run_ms"]) == {"ctc", "smc", "ntsmc", "stismc"}
    assert res["threads"] == 1 and res["batch_scenario_steps_per_s"] > 0


def test_bench_hardware_times_both_batches_and_their_ratio():
    from robosmc.bench import HARDWARE, bench_hardware

    # Limits and a filter that change nothing: the kernels of tests/test_batch.py's batches
    # (every feature on), so that this test compiles nothing new.
    fields = {**HARDWARE, "sim.tau_max": [1e6, 1e6], "sim.tau_filter_tc": 1e-9}
    res = bench_hardware(8, t_final=0.05, threads=1, repeat=1, hardware=fields)
    ideal, hardware = res["ideal_scenario_steps_per_s"], res["hardware_scenario_steps_per_s"]
    assert ideal > 0 and hardware > 0 and res["ratio"] == hardware / ideal
    assert res["diverged"] == {"ideal": 0, "hardware": 0}
    assert res["hardware"] == fields and res["threads"] == 1

"""The speed baselines compute the same runs as the engine (so the ratios are honest)."""

from __future__ import annotations

import numpy as np
import pytest

import robosmc
from robosmc.bench_numpy import numpy_batch_rms
from robosmc.sim.simulate import expand


@pytest.mark.slow
def test_numpy_baseline_computes_the_same_runs():
    base = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.05})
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

    # Limits and a motor lag that change nothing (a pole of exp(-T_c / T_m) = 4e-44, which
    # still compiles the lag in): the kernels of the batch tests' scenarios (every feature
    # on), so that this test compiles nothing new.
    fields = {**HARDWARE, "sim.tau_max": [1e6, 1e6], "sim.tau_filter_tc": 1e-6}
    res = bench_hardware(8, t_final=0.05, threads=1, repeat=1, hardware=fields)
    ideal, hardware = res["ideal_scenario_steps_per_s"], res["hardware_scenario_steps_per_s"]
    assert ideal > 0 and hardware > 0 and res["ratio"] == hardware / ideal
    assert res["diverged"] == {"ideal": 0, "hardware": 0}
    assert res["hardware"] == fields and res["threads"] == 1


def test_the_parts_of_the_hardware_stages_make_up_every_field():
    from robosmc.bench import HARDWARE, HARDWARE_PARTS

    alone = ("sensing and actuation", "friction", "noise")  # disjoint, and all of HARDWARE
    picked = [k for name in alone for k in HARDWARE if k.startswith(HARDWARE_PARTS[name])]
    assert sorted(picked) == sorted(HARDWARE)
    rest = [k for k in HARDWARE if k.startswith(HARDWARE_PARTS["all but friction"])]
    assert sorted(rest) == sorted(k for k in HARDWARE if not k.startswith("friction."))


def test_bench_hardware_times_each_part_against_the_same_ideal_batch():
    from robosmc.bench import HARDWARE_PARTS, bench_hardware, format_hardware

    # The noise alone (the sweep tests' kernels): the parts without it run the ideal batch's.
    fields = {"noise.q_std": 1e-4, "noise.dq_std": 1e-3}
    res = bench_hardware(8, t_final=0.05, threads=1, repeat=1, hardware=fields, parts=True)
    assert list(res["parts"]) == list(HARDWARE_PARTS)
    assert res["parts"]["noise"]["fields"] == res["parts"]["all but friction"]["fields"] == fields
    assert (
        res["parts"]["friction"]["fields"] == res["parts"]["sensing and actuation"]["fields"] == {}
    )
    for part in res["parts"].values():
        assert part["ratio"] == part["scenario_steps_per_s"] / res["ideal_scenario_steps_per_s"]
    assert res["diverged"] == dict.fromkeys(["ideal", "hardware", *HARDWARE_PARTS], 0)
    table = format_hardware(res)
    assert all(name in table for name in HARDWARE_PARTS)
    assert "warning" not in table
    res["diverged"]["hardware"] = 3
    assert "warning: runs diverged (3 of the hardware batch)" in format_hardware(res)


def test_the_benchs_hardware_runs_last_its_whole_horizon():
    """A run that diverges is held at rest for the rest of the batch, which would time
    something else than the stages: the bench's hardware run (the proposed law with every
    stage of HARDWARE, the bench's default T = 20 s) does not, at the extreme masses of its
    batch either."""
    from robosmc.bench import HARDWARE

    base = robosmc.paper_scenario().replace(**{"sim.t_final": 20.0, **HARDWARE})
    for m in (0.8, 1.2):
        scenario = base.replace(**{"robot.m1": base.robot.m1 * m, "robot.m2": base.robot.m2 * m})
        assert not robosmc.simulate(scenario).diverged


def test_bench_parts_without_hardware_is_one_line_and_exit_2(capsys):
    from robosmc.cli import main

    assert main(["bench", "--parts"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "robosmc: error: --parts: times the hardware stages by part: give --hardware too"
    ]

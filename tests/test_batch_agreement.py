"""The batched engine agrees with single runs, every feature of the loop on.

Beside ``test_batch.py`` in a file of its own, so that the test runner, which keeps a file's
tests on one worker, can run the two files' compilations side by side.
"""

from __future__ import annotations

import numpy as np
import pytest

import robosmc
from _batch_scenarios import mixed as _mixed
from robosmc.control.laws import PROPOSED_LAW


# The proposed law's in the fast tier, the others slow: each law's lanes are a compilation.
@pytest.mark.parametrize(
    "controller",
    [
        n if n == PROPOSED_LAW else pytest.param(n, marks=pytest.mark.slow)
        for n in robosmc.control.LAW_NAMES
    ],
)
def test_batch_equals_single_runs(controller):
    scenarios = _mixed(controller)
    res = robosmc.simulate_batch(scenarios)
    assert not res.diverged.any()
    for b, sc in enumerate(scenarios):
        single = robosmc.simulate(sc).loop_metrics
        assert set(single) == set(res.metrics)
        for name, value in single.items():
            np.testing.assert_allclose(res.metrics[name][b], value, rtol=1e-12, atol=0)


def test_torque_limits_and_filter_in_a_batch_equal_single_runs():
    # Limits on some scenarios only, a filter on all: the batch compiles those branches in
    # (the features of robosmc.sim.batch) and must still agree with every single run.
    scenarios = _mixed("stismc", 4, 0.3)
    scenarios = [
        sc.replace(
            **{
                "sim.tau_max": (120.0, 8.0) if b % 2 == 0 else None,
                "sim.tau_filter_tc": 1e-3 * (1 + b),
            }
        )
        for b, sc in enumerate(scenarios)
    ]
    res = robosmc.simulate_batch(scenarios)
    assert res.metrics["tau_max"][0, 0] <= 120.0 < res.metrics["tau_max"][1, 0]
    for b, sc in enumerate(scenarios):
        single = robosmc.simulate(sc).loop_metrics
        for name, value in single.items():
            np.testing.assert_allclose(res.metrics[name][b], value, rtol=1e-12, atol=0)

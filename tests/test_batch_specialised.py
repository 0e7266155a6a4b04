"""The batched engine's loop compiled for some hardware stages only agrees with the loop
compiled for all of them (``specialize``, ``robosmc.sim.batch.fold_hardware``), and the loop
compiled for long delays with single runs.

In a file of its own, so that the test runner, which keeps a file's tests on one worker,
compiles its kernels beside ``test_batch_agreement.py``'s.
"""

from __future__ import annotations

import numpy as np

import robosmc
from _batch_scenarios import mixed as _mixed
from robosmc.config import MAX_DELAY
from robosmc.sim.batch import F_FRICTION, F_HARDWARE, F_LONG_DELAY, features_of
from robosmc.sim.kernel_io import pack, stack_inputs

NO_SENSING = {
    "sensing.encoder_counts": 0,
    "sensing.delay": 0,
    "sensing.dq_estimator": "exact",
    "actuation.delay": 0,
    "actuation.rate_limit": None,
}
NO_FRICTION = {"friction.coulomb": 0.0, "friction.viscous": 0.0}


def test_specialised_hardware_kernels_equal_the_folded_one():
    """A batch of friction alone compiles a loop without the sensing and actuation stages
    (``features_of``); the folded loop, every stage on wherever one is (as in single runs and
    studies: ``specialize=False``), gives its numbers bit for bit. Noise, torque limits and
    the motor lag stay on. (The folded loop agrees with single runs: ``test_batch_agreement``.)"""
    scenarios = [sc.replace(**NO_SENSING) for sc in _mixed("stismc", 6, 0.3)]
    assert _hardware_features(scenarios) == F_FRICTION
    specialised = robosmc.simulate_batch(scenarios)
    folded = robosmc.simulate_batch(scenarios, specialize=False)
    assert not specialised.diverged.any()
    for name, value in specialised.metrics.items():
        np.testing.assert_array_equal(folded.metrics[name], value, err_msg=name)


def test_sensing_and_actuation_alone_with_long_delays_equal_single_runs():
    """A batch of the sensing and actuation stages alone, some delay beyond ``SHORT_DELAY``:
    its loop compiles neither friction nor the short delay lines (``F_LONG_DELAY``: every row
    of each line), and gives each scenario's single run (whose lines use every row) bit for
    bit. Batches of short delays: ``test_batch_agreement``, ``test_batch`` (control rate)."""
    delays = {"sensing.delay": np.arange(6) % 4, "actuation.delay": [MAX_DELAY, 0, 3, 1, 2, 5]}
    scenarios = [
        sc.replace(**NO_FRICTION, **{k: int(v[b]) for k, v in delays.items()})
        for b, sc in enumerate(_mixed("stismc", 6, 0.3))
    ]
    assert _hardware_features(scenarios) == F_HARDWARE | F_LONG_DELAY
    batch = robosmc.simulate_batch(scenarios)
    assert not batch.diverged.any()
    for b, sc in enumerate(scenarios):
        for name, value in robosmc.simulate(sc).loop_metrics.items():
            np.testing.assert_array_equal(batch.metrics[name][b], value, err_msg=name)


def _hardware_features(scenarios: list) -> int:
    stacked = stack_inputs([pack(s) for s in scenarios])
    features = features_of(stacked.sensing, stacked.actuation, stacked.plant)
    return features & (F_FRICTION | F_HARDWARE | F_LONG_DELAY)

"""The batched engine's loop compiled for some hardware stages only agrees with the loop
compiled for all of them (``specialize``, ``robosmc.sim.batch.fold_hardware``).

In a file of its own, so that the test runner, which keeps a file's tests on one worker,
compiles its kernels beside ``test_batch_agreement.py``'s.
"""

from __future__ import annotations

import numpy as np

import robosmc
from _batch_scenarios import mixed as _mixed
from robosmc.sim.batch import F_FRICTION, F_HARDWARE, features_of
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
    """A batch of friction alone, and one of the sensing and actuation stages alone, each
    compile a loop without the other stages (``features_of``); the folded loop, every stage
    on wherever one is (as in single runs and studies: ``specialize=False``), gives their
    numbers bit for bit. Noise, torque limits and the motor lag stay on in both. (The folded
    loop agrees with single runs: ``test_batch_agreement``.)"""
    for fields, stages in ((NO_SENSING, F_FRICTION), (NO_FRICTION, F_HARDWARE)):
        scenarios = [sc.replace(**fields) for sc in _mixed("stismc", 6, 0.3)]
        stacked = stack_inputs([pack(s) for s in scenarios])
        features = features_of(stacked.sensing, stacked.actuation, stacked.plant)
        assert features & (F_FRICTION | F_HARDWARE) == stages
        specialised = robosmc.simulate_batch(scenarios)
        folded = robosmc.simulate_batch(scenarios, specialize=False)
        assert not specialised.diverged.any()
        for name, value in specialised.metrics.items():
            np.testing.assert_array_equal(folded.metrics[name], value, err_msg=name)

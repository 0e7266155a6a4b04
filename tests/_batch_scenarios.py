"""Scenarios for the batched engine's tests (imported by them: ``tests`` is on the path)."""

from __future__ import annotations

import numpy as np

import robosmc
from robosmc.sim.simulate import expand


def mixed(controller: str, b: int = 6, t_final: float = 1.2) -> list[robosmc.Scenario]:
    """Scenarios that differ in every way a batch allows."""
    rng = np.random.default_rng(42)
    base = robosmc.paper_scenario(controller).replace(**{"sim.t_final": t_final})
    gain = {"ctc": "controller.kp", "smc": "controller.k1", "ntsmc": "controller.k2"}.get(
        controller, "controller.k1"
    )
    g0 = base.to_dict()["controller"][gain.split(".")[1]]
    return expand(
        base,
        {
            "robot.m1": rng.uniform(0.4, 0.6, b),
            "robot.m2": rng.uniform(1.2, 1.8, b),
            "robot.m2_nominal": rng.uniform(1.0, 1.4, b),
            gain: g0 * rng.uniform(0.8, 1.2, b),
            "disturbance.amplitude_scale": rng.uniform(0.5, 1.5, b),
            "disturbance.frequency_scale": np.where(np.arange(b) % 2 == 0, 1.0, 1.1),
            "initial.q0": rng.uniform([0.8, 1.3], [1.2, 1.7], (b, 2)),
            "noise.q_std": np.where(np.arange(b) % 3 == 0, 0.0, 1e-4),
            "noise.seed": np.arange(b),
            # Torque limits that bind on some, and a filter (some of them all but off): every
            # feature of the loop is compiled in, the same kernels for every test here.
            "sim.tau_max": np.where((np.arange(b) % 3 == 1)[:, None], [120.0, 8.0], [1e6, 1e6]),
            "sim.tau_filter_tc": np.where(np.arange(b) % 2 == 1, 1e-3, 1e-9),
            # The hardware stages (docs/model.md §7), different in every scenario, some off.
            "sensing.encoder_counts": np.where(np.arange(b) % 3 == 0, 0, 1 << 16),
            "sensing.delay": np.arange(b) % 3,
            "sensing.dq_estimator": [("exact", "levant", "filtered")[i % 3] for i in range(b)],
            "sensing.dq_cutoff": np.full(b, 300.0),
            "sensing.levant_lipschitz": np.full(b, 2000.0),
            "actuation.delay": np.arange(b) % 2,
            "actuation.rate_limit": np.where(np.arange(b) % 2 == 0, 1e5, 5e3),
            "friction.coulomb": np.where(np.arange(b) % 3 == 2, 0.0, 0.5),
            "friction.viscous": rng.uniform(0.0, 0.3, b),
        },
    )

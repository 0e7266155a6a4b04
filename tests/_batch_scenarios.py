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
            **hardware_overrides(b, rng),
        },
    )


def hardware_overrides(b: int, rng: np.random.Generator) -> dict[str, object]:
    """The hardware stages (docs/model.md §7) for ``b`` scenarios, different in every
    scenario, some off; the viscous friction drawn from ``rng``."""
    i = np.arange(b)
    return {
        "sensing.encoder_counts": np.where(i % 3 == 0, 0, 1 << 16),
        "sensing.delay": i % 3,
        "sensing.dq_estimator": [("exact", "levant", "filtered")[j % 3] for j in i],
        "sensing.dq_cutoff": np.full(b, 300.0),
        "sensing.levant_lipschitz": np.full(b, 2000.0),
        "actuation.delay": i % 2,
        "actuation.rate_limit": np.where(i % 2 == 0, 1e5, 5e3),
        "friction.coulomb": np.where(i % 3 == 2, 0.0, 0.5),
        "friction.viscous": rng.uniform(0.0, 0.3, b),
    }

"""The immutable record of one run."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robosmc.config import Scenario
from robosmc.robots.base import Array


@dataclass(frozen=True)
class SimResult:
    """Every recorded signal of one closed-loop run (SPEC §4); arrays are read-only.

    All arrays are time first, shape ``(N + 1, n)`` (``t``: ``(N + 1,)``), SI units.

    Attributes
    ----------
    scenario : Scenario
        What produced this run.
    t : array (N+1,)
        Sample times ``t_k = k dt`` [s].
    q, dq : array (N+1, n)
        True joint positions [rad] and velocities [rad/s].
    q_ref, dq_ref, ddq_ref : array (N+1, n)
        The reference and its derivatives.
    tau : array (N+1, n)
        Applied torque [N m], held from ``t_k`` to ``t_{k+1}``.
    w : array (N+1, n)
        The law's outer acceleration command [rad/s²].
    s : array (N+1, n) or None
        The law's sliding variable (None for CTC).
    d_hat : array (N+1, n) or None
        The disturbance estimate ``-v`` [rad/s²] (proposed law only).
    d : array (N+1, n)
        The true lumped disturbance ``d = ddq - ddq_ref - w`` [rad/s²].
    loop_metrics : dict, optional
        The metrics accumulated inside the loop (equal to ``metrics.summary(result)``).
    """

    scenario: Scenario
    t: Array
    q: Array
    dq: Array
    q_ref: Array
    dq_ref: Array
    ddq_ref: Array
    tau: Array
    w: Array
    s: Array | None
    d_hat: Array | None
    d: Array
    loop_metrics: dict[str, Array] | None = None

    def __post_init__(self) -> None:
        for name in ("t", "q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d"):
            arr = getattr(self, name)
            if arr is not None:
                arr.flags.writeable = False

    @property
    def controller(self) -> str:
        return self.scenario.controller.name

    @property
    def dt(self) -> float:
        return self.scenario.sim.dt

    @property
    def e(self) -> Array:
        """Tracking error ``q - q_ref`` [rad]."""
        return self.q - self.q_ref

    @property
    def de(self) -> Array:
        """Tracking-error rate ``dq - dq_ref`` [rad/s]."""
        return self.dq - self.dq_ref

    @property
    def tau_d_hat(self) -> Array | None:
        """The disturbance estimate in torque units, ``M0(q) d_hat`` [N m]."""
        if self.d_hat is None:
            return None
        from robosmc.sim.simulate import build_robots

        _, nominal = build_robots(self.scenario)
        return np.einsum(
            "kij,kj->ki", np.array([nominal.mass_matrix(q) for q in self.q]), self.d_hat
        )

    def save(self, path: str | Path) -> None:
        """Write every array and the scenario to a compressed ``.npz``."""
        import json

        arrays = {
            k: getattr(self, k)
            for k in ("t", "q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d")
            if getattr(self, k) is not None
        }
        np.savez_compressed(path, scenario=json.dumps(self.scenario.to_dict()), **arrays)

"""The immutable record of one run."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robosmc.config import Scenario, scenario_from_dict
from robosmc.errors import ConfigError, SimulationDiverged
from robosmc.robots.base import Array


@dataclass(frozen=True)
class SimResult:
    """Every recorded signal of one closed-loop run (docs/model.md §4); arrays are read-only.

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
        The metrics accumulated inside the loop (equal to ``metrics.summary(result)``);
        NaN for a run that diverged.
    status : int
        0 for a completed run, else the loop's status code (:mod:`robosmc.sim.loop`).
    t_stop : float
        Time [s] at which a diverged run stopped (NaN when it completed); its traces end
        at the last sample reached.
    divergence : SimulationDiverged or None
        Why the run stopped (time, state, reason; its message is the one every driver
        gives), None when it completed.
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
    status: int = 0
    t_stop: float = float("nan")
    divergence: SimulationDiverged | None = None

    def __post_init__(self) -> None:
        for name in ("t", "q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d"):
            arr = getattr(self, name)
            if arr is not None:
                arr.flags.writeable = False

    @property
    def diverged(self) -> bool:
        """Whether the run stopped early (non-finite state, or beyond ``state_bound``)."""
        return self.status != 0

    def raise_if_diverged(self) -> SimResult:
        """``self``, or raise :class:`~robosmc.errors.SimulationDiverged` if it diverged."""
        if self.divergence is not None:
            raise self.divergence
        return self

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
        from robosmc.robots.build import build_robots

        _, nominal = build_robots(self.scenario.robot)
        return np.einsum(
            "kij,kj->ki", np.array([nominal.mass_matrix(q) for q in self.q]), self.d_hat
        )

    def save(self, path: str | Path) -> None:
        """Write the run to a compressed ``.npz`` that :meth:`load` reads back exactly.

        Parameters
        ----------
        path : str or Path
            The file; ``.npz`` is appended when missing (as :func:`numpy.savez` does).

        Notes
        -----
        The archive holds each recorded array under its attribute name (``s`` and
        ``d_hat`` only when the law has them), ``scenario`` (the JSON text of
        :meth:`Scenario.to_dict <robosmc.config.Scenario.to_dict>`), ``metrics.<name>``
        for each loop metric, the scalar attributes as 0-d arrays and, for a diverged run,
        ``divergence`` (the JSON of its time, state and reason).
        """
        entries: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if f.name == "scenario":
                entries["scenario"] = np.array(json.dumps(value.to_dict()))
            elif f.name == "loop_metrics":
                entries.update({f"{_METRIC}{k}": np.asarray(v) for k, v in value.items()})
            elif isinstance(value, SimulationDiverged):
                state = {k: getattr(value, k) for k in _DIVERGENCE_FIELDS}
                state["q"], state["dq"] = list(map(float, value.q)), list(map(float, value.dq))
                entries[f.name] = np.array(json.dumps(state))
            else:
                entries[f.name] = np.asarray(value)
        np.savez_compressed(path, **entries)

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a run written by :meth:`save`: arrays, scenario and metrics as they were.

        Parameters
        ----------
        path : str or Path
            The ``.npz`` file (``.npz`` is appended when missing, as :meth:`save` does).

        Returns
        -------
        SimResult
            Equal to the saved run: every array bit for bit, the scenario (read back through
            :func:`robosmc.config.scenario_from_dict`, so validated) and ``loop_metrics``.

        Raises
        ------
        robosmc.errors.ConfigError
            When the file is no saved run (naming the missing entry) or its scenario is
            invalid (naming the field).
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        kwargs: dict[str, Any] = {}
        with np.load(path, allow_pickle=False) as data:
            names = set(data.files)
            for f in dataclasses.fields(cls):
                if f.name == "loop_metrics":
                    metrics = {
                        k[len(_METRIC) :]: data[k] for k in data.files if k.startswith(_METRIC)
                    }
                    kwargs[f.name] = metrics or None
                elif f.name not in names:
                    if f.name in _OPTIONAL:
                        kwargs[f.name] = None
                    elif f.default is dataclasses.MISSING:
                        raise ConfigError(f.name, f"missing from {path}: not a saved SimResult")
                elif f.name == "scenario":
                    kwargs[f.name] = scenario_from_dict(json.loads(str(data[f.name])))
                elif f.name == "divergence":
                    kwargs[f.name] = SimulationDiverged(**json.loads(str(data[f.name])))
                elif data[f.name].ndim == 0:
                    kwargs[f.name] = data[f.name].item()
                else:
                    kwargs[f.name] = data[f.name]
        return cls(**kwargs)


_METRIC = "metrics."  # key prefix of the loop metrics in a saved run
_OPTIONAL = ("s", "d_hat")  # arrays that only some laws record (absent: None)
_DIVERGENCE_FIELDS = ("controller", "t", "q", "dq", "reason")  # SimulationDiverged's arguments

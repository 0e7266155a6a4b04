"""The exceptions robosmc raises on purpose."""

from __future__ import annotations

from typing import Any


class RobosmcError(Exception):
    """Base class of robosmc's own errors."""


class ConfigError(RobosmcError, ValueError):
    """Bad configuration: names the offending field (dotted path) in its message."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


def divergence_message(controller: str, t: float, q: Any, dq: Any, reason: str) -> str:
    """The one wording of a divergence, used by every driver and by :class:`SimulationDiverged`."""
    return (
        f"{controller}: simulation diverged at t = {t:.6g} s ({reason}); "
        f"q = {list(map(float, q))}, dq = {list(map(float, dq))}"
    )


class SimulationDiverged(RobosmcError, RuntimeError):
    """A closed-loop run whose state became non-finite or left the sane bound."""

    def __init__(self, controller: str, t: float, q: Any, dq: Any, reason: str):
        self.controller = controller
        self.t = t
        self.q = q
        self.dq = dq
        self.reason = reason
        super().__init__(divergence_message(controller, t, q, dq, reason))

    def __reduce__(self) -> tuple:
        return (type(self), (self.controller, self.t, self.q, self.dq, self.reason))

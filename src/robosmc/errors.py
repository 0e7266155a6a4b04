"""The exceptions robosmc raises on purpose."""

from __future__ import annotations


class RobosmcError(Exception):
    """Base class of robosmc's own errors."""


class ConfigError(RobosmcError, ValueError):
    """Bad configuration: names the offending field (dotted path) in its message."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class SimulationDiverged(RobosmcError, RuntimeError):
    """A closed-loop run whose state became non-finite or left the sane bound."""

    def __init__(self, controller: str, t: float, q, dq, reason: str):
        self.controller = controller
        self.t = t
        self.q = q
        self.dq = dq
        self.reason = reason
        super().__init__(
            f"{controller}: simulation diverged at t = {t:.6g} s ({reason}); "
            f"q = {list(map(float, q))}, dq = {list(map(float, dq))}"
        )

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


class NonFiniteTorque(RobosmcError, FloatingPointError):
    """A control sample of :class:`robosmc.Controller` whose torque would not be finite.

    Finite measurements can overflow inside a law (``q = 1e200``); the sample is refused
    and undone, so the controller's state is the one before the call. ``quantity`` names
    the first non-finite result (``"tau"``, ``"ddq_cmd"``, ``"w"``, …) and ``value`` holds
    it.
    """

    def __init__(self, t: float, q: Any, dq: Any, quantity: str, value: Any):
        self.t = t
        self.q = q
        self.dq = dq
        self.quantity = quantity
        self.value = value
        super().__init__(
            f"{quantity} = {list(map(float, value))} is not finite at t = {t!r} for "
            f"q = {list(map(float, q))}, dq = {list(map(float, dq))}: the step is refused "
            "and the controller's state is unchanged"
        )

    def __reduce__(self) -> tuple:
        return (type(self), (self.t, self.q, self.dq, self.quantity, self.value))

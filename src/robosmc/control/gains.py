"""Gain sets: frozen, validated, packed into the (n, P) arrays the kernels take.

Every gain may be a scalar (the same on every joint, the paper's ``k I``) or a sequence
of one value per joint (a diagonal gain matrix).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from robosmc.robots.base import Array

GainValue = float | tuple[float, ...]


def _as_joint_vector(name: str, value: GainValue, n: int) -> Array:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(
            f"gain {name!r} must be a scalar or have {n} entries, got shape {arr.shape}"
        )
    return arr.copy()


@dataclasses.dataclass(frozen=True)
class Gains:
    """Base class of the laws' gain sets.

    Subclasses declare their fields in kernel column order and a ``constraints`` mapping
    ``name -> (low, high, low_inclusive)`` checked at construction.
    """

    constraints: ClassVar[dict[str, tuple[float, float, bool]]] = {}

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            raw = getattr(self, f.name)
            if isinstance(raw, Sequence) and not isinstance(raw, str):
                object.__setattr__(self, f.name, tuple(float(x) for x in raw))
                values = np.asarray(getattr(self, f.name))
            else:
                try:
                    values = np.asarray(float(raw))
                except (TypeError, ValueError):
                    raise ValueError(f"gain {f.name!r} must be a number, got {raw!r}") from None
                object.__setattr__(self, f.name, float(raw))
            if values.size == 0 or not np.all(np.isfinite(values)):
                raise ValueError(f"gain {f.name!r} must be finite, got {raw!r}")
            low, high, inclusive = self.constraints.get(f.name, (0.0, math.inf, True))
            ok_low = np.all(values >= low) if inclusive else np.all(values > low)
            if not (ok_low and np.all(values <= high)):
                bracket = "[" if inclusive else "("
                raise ValueError(
                    f"gain {f.name!r} must lie in {bracket}{low}, {high}], got {raw!r}"
                )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The gain names, in kernel column order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_array(self, n: int) -> Array:
        """Pack into a ``(n, P)`` array: column j is gain j, one row per joint."""
        cols = [_as_joint_vector(name, getattr(self, name), n) for name in self.names()]
        return np.ascontiguousarray(np.stack(cols, axis=1))

    def as_dict(self) -> dict[str, GainValue]:
        return {name: getattr(self, name) for name in self.names()}

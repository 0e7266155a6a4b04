"""The paper's SMC written as a plugin law, through robosmc's public interface only.

Used by ``tests/test_plugin_laws.py``: it must give the built-in SMC's numbers bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

from robosmc.control import Gains, GainValue, jitable, register_law


@jitable
def _sat(y):
    if y > 1.0:
        return 1.0
    if y < -1.0:
        return -1.0
    return y


@dataclasses.dataclass(frozen=True)
class SMCPluginGains(Gains):
    """The SMC's gains, under another name: α [1/s], K1 [rad/s²], K2 [1/s], φ [rad/s]."""

    alpha: GainValue = 6.0
    k1: GainValue = 4.3
    k2: GainValue = 2.6
    phi: GainValue = 0.009

    constraints = {"phi": (0.0, math.inf, False)}  # noqa: RUF012


@register_law(
    "smc_plugin",
    gains=SMCPluginGains,
    label="SMC-plugin",
    description="the paper's SMC, as a plugin",
    has_sliding_variable=True,
)
class SMCPlugin:
    """The paper's SMC, as a plugin."""

    @staticmethod
    def init(P, e, de, z):
        for i in range(z.shape[0]):
            for j in range(z.shape[1]):
                z[i, j] = 0.0

    @staticmethod
    def step(P, z, e, de, dt, w, z_next, aux):
        for i in range(e.shape[0]):
            alpha = P[i, 0]
            s = alpha * e[i] + de[i]
            w[i] = -alpha * de[i] - P[i, 1] * _sat(s / P[i, 3]) - P[i, 2] * s
            z_next[i, 0] = 0.0
            aux[i, 0] = s
            aux[i, 1] = 0.0

"""Boundary-layer sliding mode control (the paper's SMC benchmark, docs/model.md §3).

Notes
-----
    s = α e + de,     w = -α de - K1 sat(s/φ) - K2 s

so that ``ṡ = -K1 sat(s/φ) - K2 s + d`` under ``ddot e = w + d``. The paper writes the
same law with ``e = qd - q`` and + signs.
"""

from __future__ import annotations

import dataclasses
import math

from robosmc._jit import jitable
from robosmc.control._math import sat
from robosmc.control.gains import Gains, GainValue

SMC_ALPHA, SMC_K1, SMC_K2, SMC_PHI = 0, 1, 2, 3


@dataclasses.dataclass(frozen=True)
class SMCGains(Gains):
    """Gains of the SMC law; paper: α = 6, K1 = 4.3, K2 = 2.6, φ = 0.009.

    Attributes
    ----------
    alpha : float or tuple
        Sliding-surface slope [1/s].
    k1 : float or tuple
        Switching gain [rad/s²].
    k2 : float or tuple
        Proportional reaching gain [1/s].
    phi : float or tuple
        Boundary-layer width [rad/s], > 0.
    """

    alpha: GainValue = 6.0
    k1: GainValue = 4.3
    k2: GainValue = 2.6
    phi: GainValue = 0.009

    constraints = {"phi": (0.0, math.inf, False)}  # noqa: RUF012


@jitable
def smc_init(P, e, de, z):
    """SMC has no internal state."""
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            z[i, j] = 0.0


@jitable
def smc_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of SMC; ``aux[:, 0]`` gets s."""
    for i in range(e.shape[0]):
        alpha = P[i, SMC_ALPHA]
        s = alpha * e[i] + de[i]
        w[i] = -alpha * de[i] - P[i, SMC_K1] * sat(s / P[i, SMC_PHI]) - P[i, SMC_K2] * s
        z_next[i, 0] = 0.0
        aux[i, 0] = s
        aux[i, 1] = 0.0

"""Nonsingular terminal sliding mode control (the paper's NTSMC benchmark, docs/model.md §3).

Notes
-----
    s = e + β sig(de)^γ,
    w = -(βγ)^-1 sig(de)^(2-γ) - K1 sat(s/φ) - K2 sig(s)^ρ

With ``1 < γ < 2`` the law has no negative power of de, so it stays finite at de = 0
(the "nonsingular" of its name). The paper gives K1 = K2 = 2.5, β = 1, γ = 1.5; it does
not give ρ or φ — robosmc uses ρ = 0.5 and φ = 0.009 (SMC's boundary layer).
"""

from __future__ import annotations

import dataclasses
import math

from robosmc._jit import jitable
from robosmc.control._math import sat, sig_pow
from robosmc.control.gains import Gains, GainValue

NT_K1, NT_K2, NT_BETA, NT_GAMMA, NT_RHO, NT_PHI = 0, 1, 2, 3, 4, 5


@dataclasses.dataclass(frozen=True)
class NTSMCGains(Gains):
    """Gains of the NTSMC law.

    Attributes
    ----------
    k1 : float or tuple
        Switching gain (paper 2.5).
    k2 : float or tuple
        Power-rate reaching gain (paper 2.5).
    beta : float or tuple
        Surface coefficient, > 0 (paper 1).
    gamma : float or tuple
        Surface power, in (1, 2) (paper 1.5).
    rho : float or tuple
        Reaching power, in (0, 1] (not in the paper; 0.5).
    phi : float or tuple
        Boundary-layer width, > 0 (not in the paper; 0.009).
    """

    k1: GainValue = 2.5
    k2: GainValue = 2.5
    beta: GainValue = 1.0
    gamma: GainValue = 1.5
    rho: GainValue = 0.5
    phi: GainValue = 0.009

    constraints = {  # noqa: RUF012
        "beta": (0.0, math.inf, False),
        "gamma": (1.0, 2.0, False),
        "rho": (0.0, 1.0, False),
        "phi": (0.0, math.inf, False),
    }


@jitable
def ntsmc_init(P, e, de, z):
    """NTSMC has no internal state."""
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            z[i, j] = 0.0


@jitable
def ntsmc_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of NTSMC; ``aux[:, 0]`` gets s."""
    for i in range(e.shape[0]):
        beta = P[i, NT_BETA]
        gamma = P[i, NT_GAMMA]
        s = e[i] + beta * sig_pow(de[i], gamma)
        w[i] = (
            -sig_pow(de[i], 2.0 - gamma) / (beta * gamma)
            - P[i, NT_K1] * sat(s / P[i, NT_PHI])
            - P[i, NT_K2] * sig_pow(s, P[i, NT_RHO])
        )
        z_next[i, 0] = 0.0
        aux[i, 0] = s
        aux[i, 1] = 0.0

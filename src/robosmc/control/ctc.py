"""Computed-torque control (the paper's CTC benchmark, docs/model.md §3).

Notes
-----
With the inverse-dynamics inner loop on the nominal model,
``tau = M0 (ddq_ref + w) + C0 dq + G0``, the outer law is

    w = -Kp e - Kv de,     e = q - q_ref

which is the paper's ``tau = M0 (Kp e + Kv ė + q̈d) + C0 + G0`` with its ``e = qd - q``.
"""

from __future__ import annotations

import dataclasses

from robosmc._jit import jitable
from robosmc.control.gains import Gains, GainValue

CTC_KP, CTC_KV = 0, 1


@dataclasses.dataclass(frozen=True)
class CTCGains(Gains):
    """Gains of the CTC law; paper: ``Kp = 25 I``, ``Kv = 10 I``.

    Attributes
    ----------
    kp : float or tuple
        Proportional gain [1/s²].
    kv : float or tuple
        Derivative gain [1/s].
    """

    kp: GainValue = 25.0
    kv: GainValue = 10.0


@jitable
def ctc_init(P, e, de, z):
    """CTC has no internal state."""
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            z[i, j] = 0.0


@jitable
def ctc_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of CTC: ``w = -Kp e - Kv de``; ``aux`` gets s = 0, d_hat = 0."""
    for i in range(e.shape[0]):
        w[i] = -P[i, CTC_KP] * e[i] - P[i, CTC_KV] * de[i]
        z_next[i, 0] = 0.0
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0

"""Torque-level laws written as plugins, through robosmc's public interface only.

Used by ``tests/test_torque_laws.py``: ``ctc_torque`` is the paper's CTC written at the
torque level (``tau = M0 (ddq_ref - Kp e - Kv de) + C0 dq + G0`` from the nominal terms
the drivers hand it), which must agree with the built-in CTC to rounding; ``pdg_plugin`` is
PD control with gravity compensation.
"""

from __future__ import annotations

import dataclasses

from robosmc.control import Gains, GainValue, register_law


def no_state(P, t, q, dq, ref, z):
    """The init of a torque-level law without state: z = 0."""
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            z[i, j] = 0.0


@dataclasses.dataclass(frozen=True)
class CTCTorqueGains(Gains):
    """The CTC's gains: Kp [1/s²], Kv [1/s]."""

    kp: GainValue = 25.0
    kv: GainValue = 10.0


@register_law("ctc_torque", gains=CTCTorqueGains, label="CTC-tau", level="torque")
class CTCTorque:
    """the paper's CTC, at the torque level"""

    init = staticmethod(no_state)

    @staticmethod
    def step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
        n = q.shape[0]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                a = ref[2, j] - P[j, 0] * (q[j] - ref[0, j]) - P[j, 1] * (dq[j] - ref[1, j])
                acc += M0[i, j] * a
            tau[i] = acc + c0[i] + g0[i]
            z_next[i, 0] = 0.0
            aux[i, 0] = 0.0
            aux[i, 1] = 0.0


@dataclasses.dataclass(frozen=True)
class PDGravityGains(Gains):
    """Kp [N m/rad], Kd [N m s/rad]."""

    kp: GainValue = 400.0
    kd: GainValue = 60.0


@register_law("pdg_plugin", gains=PDGravityGains, label="PDG-plugin", level="torque")
class PDGravity:
    """PD control with gravity compensation"""

    init = staticmethod(no_state)

    @staticmethod
    def step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
        for i in range(q.shape[0]):
            tau[i] = g0[i] - P[i, 0] * (q[i] - ref[0, i]) - P[i, 1] * (dq[i] - ref[1, i])
            z_next[i, 0] = 0.0
            aux[i, 0] = 0.0
            aux[i, 1] = 0.0

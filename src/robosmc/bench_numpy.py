"""A numpy-vectorized implementation of the paper's run, kept only as a speed baseline.

This is deliberately *not* the library's maths: it re-types the two-link model (docs/model.md §1),
the reference (eq. 19), the disturbance (eq. 18) and the proposed law (eq. 10–16) with
numpy arrays of shape (B, 2), the way one would vectorize the study by hand, so that
``robosmc bench --batch`` can show what the batched engine gains over it. A test
(``tests/test_bench.py``) checks that it computes the same runs as the engine.
Only what the benchmark needs is supported: the physical model, the proposed law with the
paper's gains, shared reference and disturbance, no noise, limits or filter.
"""

from __future__ import annotations

import numpy as np

from robosmc.config import Scenario
from robosmc.robots.base import Array


def numpy_batch_rms(scenarios: list[Scenario]) -> Array:
    """RMS tracking error (B, 2) of the proposed law on each scenario, numpy-vectorized."""
    s0 = scenarios[0]
    if (
        s0.controller.name != "stismc"
        or s0.robot.kind != "two_link"
        or s0.robot.model != "physical"
    ):
        raise ValueError(
            "the numpy baseline supports the proposed law on the physical two-link arm"
        )
    r = s0.robot
    m1 = np.array([s.robot.m1 for s in scenarios])
    m2 = np.array([s.robot.m2 for s in scenarios])
    m1n = np.array([s.robot.m1_nominal for s in scenarios])
    m2n = np.array([s.robot.m2_nominal for s in scenarios])
    l1, l2, J1, J2, g = r.l1, r.l2, r.J1, r.J2, r.g
    gains = s0.controller.gains
    eta1, eta2, k1, k2, k3, k4 = (gains.eta1, gains.eta2, gains.k1, gains.k2, gains.k3, gains.k4)
    dt, n_steps = s0.sim.dt, s0.sim.n_steps
    dist = np.array(s0.disturbance.terms, dtype=float).reshape(2, -1, 3)
    offset = np.array(s0.reference.offset)
    ref_terms = np.array(s0.reference.terms, dtype=float).reshape(2, -1, 3)

    def terms(ma, mb, q, dq):
        s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
        s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
        c12 = c1 * c2 - s1 * s2
        m12 = mb * l2 * l2 + mb * l1 * l2 * c2
        m11 = (ma + mb) * l1 * l1 + mb * l2 * l2 + 2.0 * mb * l1 * l2 * c2 + J1
        m22 = mb * l2 * l2 + J2
        h = mb * l1 * l2 * s2
        g2 = g * mb * l2 * c12
        b1 = g * (ma + mb) * l1 * c1 + g2 - h * (2.0 * dq[:, 0] * dq[:, 1] + dq[:, 1] ** 2)
        b2 = g2 + h * dq[:, 0] ** 2
        return m11, m12, m22, b1, b2

    def forward(q, dq, tau):
        m11, m12, m22, b1, b2 = terms(m1, m2, q, dq)
        r1, r2 = tau[:, 0] - b1, tau[:, 1] - b2
        det = m11 * m22 - m12 * m12
        return np.stack([(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det], axis=1)

    def tau_ext(t):
        return np.sum(dist[:, :, 0] * np.sin(dist[:, :, 1] * t + dist[:, :, 2]), axis=1)

    def reference(t):
        x = ref_terms[:, :, 0] * np.exp(ref_terms[:, :, 1] * t)
        rate = ref_terms[:, :, 1]
        return offset + x.sum(1), (rate * x).sum(1), (rate * rate * x).sum(1)

    def unit_pow(x, p):
        nrm = np.linalg.norm(x, axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(nrm > 0, x / nrm**p, 0.0)

    B = len(scenarios)
    q = np.array([s.initial.q0 for s in scenarios], dtype=float)
    dq = np.array([s.initial.dq0 for s in scenarios], dtype=float)
    int_unom, v = np.zeros((B, 2)), np.zeros((B, 2))
    de0 = None
    sum_e2 = np.zeros((B, 2))
    for k in range(n_steps + 1):
        t = k * dt
        q_ref, dq_ref, ddq_ref = reference(t)
        e, de = q - q_ref, dq - dq_ref
        if de0 is None:
            de0 = de.copy()
        u_nom = -eta1 * unit_pow(e, 2.0 / 3.0) - eta2 * unit_pow(de, 0.5)
        s = de - de0 - int_unom
        w = u_nom - k1 * unit_pow(s, 0.5) - k2 * s + v
        int_unom += dt * u_nom
        v += dt * (-k3 * unit_pow(s, 1.0) - k4 * s)
        ddq_cmd = ddq_ref + w
        m11, m12, m22, b1, b2 = terms(m1n, m2n, q, dq)
        tau = np.stack(
            [m11 * ddq_cmd[:, 0] + m12 * ddq_cmd[:, 1] + b1,
             m12 * ddq_cmd[:, 0] + m22 * ddq_cmd[:, 1] + b2], axis=1,
        )  # fmt: skip
        sum_e2 += (q - q_ref) ** 2
        if k == n_steps:
            break
        te0, te1, te2 = tau_ext(t), tau_ext((k + 0.5) * dt), tau_ext((k + 1) * dt)
        a1 = forward(q, dq, tau + te0)
        a2 = forward(q + 0.5 * dt * dq, dq + 0.5 * dt * a1, tau + te1)
        dq2 = dq + 0.5 * dt * a1
        a3 = forward(q + 0.5 * dt * dq2, dq + 0.5 * dt * a2, tau + te1)
        dq3 = dq + 0.5 * dt * a2
        a4 = forward(q + dt * dq3, dq + dt * a3, tau + te2)
        dq4 = dq + dt * a3
        q = q + dt / 6.0 * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4)
        dq = dq + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return np.sqrt(sum_e2 / (n_steps + 1))

"""External torques and measurement noise.

External torque (paper eq. 18) as a sum of sinusoids per joint,
``tau_ext_i(t) = Σ_j A_ij sin(ω_ij t + φ_ij)``, described by a table (n, K, 3) of
``(A, ω, φ)``. The paper's ``cos 2t`` is ``sin(2t + π/2)``.

Measurement noise (zero-mean Gaussian on the measured q and dq) is drawn inside the loop
from a seeded generator, :mod:`robosmc.rng`, so every run is reproducible.
"""

from __future__ import annotations

import math

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import sin_cos
from robosmc.robots.base import Array


@jitable
def sinusoid_sum_into(terms, t, out):
    """tau_ext(t) = Σ_j A_ij sin(ω_ij t + φ_ij) into ``out`` (size n)."""
    for i in range(out.shape[0]):
        acc = 0.0
        for j in range(terms.shape[1]):
            acc += terms[i, j, 0] * sin_cos(terms[i, j, 1] * t + terms[i, j, 2])[0]
        out[i] = acc


@jitable
def sinusoid_sum_table_into(terms, dt, k0, shift, rows, out):
    """``out[:, r] = tau_ext((k0 + r + shift) dt)`` for ``r < rows`` (``out``: n, >= rows).

    The same sums as :func:`sinusoid_sum_into`, term by term in the same order, so every
    value is bit for bit the one evaluated at that time alone; the loop over the rows is
    innermost, so that it vectorizes (give the whole table: its layout, known to be
    C-contiguous, lets the stores be vector stores).
    """
    for i in range(out.shape[0]):
        for r in range(rows):
            out[i, r] = 0.0
        for j in range(terms.shape[1]):
            amplitude = terms[i, j, 0]
            omega = terms[i, j, 1]
            phase = terms[i, j, 2]
            for r in range(rows):
                t = (float(k0 + r) + shift) * dt
                out[i, r] += amplitude * sin_cos(omega * t + phase)[0]


def paper_disturbance_terms() -> Array:
    """Eq. 18: τ_ex1 = 2 sin t + ½ sin(200πt), τ_ex2 = cos 2t + ½ sin(200πt)."""
    return np.array(
        [
            [[2.0, 1.0, 0.0], [0.5, 200.0 * math.pi, 0.0]],
            [[1.0, 2.0, 0.5 * math.pi], [0.5, 200.0 * math.pi, 0.0]],
        ]
    )


def external_torque(terms: Array, t: float) -> Array:
    """Evaluate the external torque table at time ``t`` [s] (size n)."""
    out = np.empty(terms.shape[0])
    sinusoid_sum_into(terms, float(t), out)
    return out

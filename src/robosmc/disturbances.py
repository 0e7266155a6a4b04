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
from robosmc.robots.base import Array


@jitable
def sinusoid_sum_into(terms, t, out):
    """tau_ext(t) = Σ_j A_ij sin(ω_ij t + φ_ij) into ``out`` (size n)."""
    for i in range(out.shape[0]):
        acc = 0.0
        for j in range(terms.shape[1]):
            acc += terms[i, j, 0] * math.sin(terms[i, j, 1] * t + terms[i, j, 2])
        out[i] = acc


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

"""Desired joint trajectories with analytic derivatives.

Two families, both evaluated by one compiled kernel (:func:`reference_into`):

* ``"exponential"``: ``q_ref_i(t) = c_i + Σ_j a_ij exp(λ_j t)`` — the paper's eq. 19 is
  ``c = (1.25, 1.25)``, ``λ = (-1, -4)``, ``a = [[-7/5, 7/20], [1, -1/4]]``.
* ``"sinusoid"``: ``q_ref_i(t) = c_i + Σ_j a_ij sin(ω_ij t + φ_ij)`` — smooth periodic
  references for larger robots.

A reference is described by an ``offset`` (size n) and a ``terms`` table (n, K, 3): for
exponentials ``(a, λ, unused)``, for sinusoids ``(a, ω, φ)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import exp, sin_cos
from robosmc.robots.base import Array

REF_EXPONENTIAL = 0
REF_SINUSOID = 1
REFERENCE_KINDS = {"exponential": REF_EXPONENTIAL, "sinusoid": REF_SINUSOID}


@jitable
def reference_into(kind, offset, terms, t, q_ref, dq_ref, ddq_ref):
    """Evaluate the reference at time ``t`` into ``q_ref``, ``dq_ref``, ``ddq_ref`` (size n)."""
    for i in range(q_ref.shape[0]):
        q = offset[i]
        dq = 0.0
        ddq = 0.0
        for j in range(terms.shape[1]):
            a = terms[i, j, 0]
            rate = terms[i, j, 1]
            if kind == REF_EXPONENTIAL:
                x = a * exp(rate * t)
                q += x
                dq += rate * x
                ddq += rate * rate * x
            else:
                sin_p, cos_p = sin_cos(rate * t + terms[i, j, 2])
                s = a * sin_p
                q += s
                dq += a * rate * cos_p
                ddq -= rate * rate * s
        q_ref[i] = q
        dq_ref[i] = dq
        ddq_ref[i] = ddq


@jitable
def reference_table_into(kind, offset, terms, dt, k0, rows, out):
    """The reference at ``t = (k0 + r) dt`` into ``out[:, :, r]``, ``r < rows`` (3, n, >= rows).

    The same sums as :func:`reference_into`, term by term in the same order, so every value
    is bit for bit the one evaluated at that time alone; the loop over the rows is
    innermost, so that it vectorizes (give the whole table: its layout, known to be
    C-contiguous, lets the stores be vector stores).
    """
    for i in range(out.shape[1]):
        for r in range(rows):
            out[0, i, r] = offset[i]
            out[1, i, r] = 0.0
            out[2, i, r] = 0.0
        for j in range(terms.shape[1]):
            a = terms[i, j, 0]
            rate = terms[i, j, 1]
            shift = terms[i, j, 2]
            if kind == REF_EXPONENTIAL:
                for r in range(rows):
                    x = a * exp(rate * (float(k0 + r) * dt))
                    out[0, i, r] += x
                    out[1, i, r] += rate * x
                    out[2, i, r] += rate * rate * x
            else:
                for r in range(rows):
                    sin_p, cos_p = sin_cos(rate * (float(k0 + r) * dt) + shift)
                    s = a * sin_p
                    out[0, i, r] += s
                    out[1, i, r] += a * rate * cos_p
                    out[2, i, r] -= rate * rate * s


@dataclass(frozen=True)
class Reference:
    """A desired trajectory: ``kind``, ``offset`` (size n) and ``terms`` (n, K, 3)."""

    kind: str
    offset: Array
    terms: Array

    @property
    def kind_id(self) -> int:
        return REFERENCE_KINDS[self.kind]

    @property
    def n(self) -> int:
        return int(self.offset.shape[0])

    def __call__(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(q_ref, dq_ref, ddq_ref)`` at time ``t`` [s]."""
        q, dq, ddq = np.empty(self.n), np.empty(self.n), np.empty(self.n)
        reference_into(self.kind_id, self.offset, self.terms, float(t), q, dq, ddq)
        return q, dq, ddq


def paper_reference() -> Reference:
    """The paper's eq. 19: q_ref(0) = (0.2, 2.0), dq_ref(0) = 0, q_ref(∞) = (1.25, 1.25)."""
    terms = np.array(
        [
            [[-7.0 / 5.0, -1.0, 0.0], [7.0 / 20.0, -4.0, 0.0]],
            [[1.0, -1.0, 0.0], [-1.0 / 4.0, -4.0, 0.0]],
        ]
    )
    return Reference("exponential", np.array([1.25, 1.25]), terms)

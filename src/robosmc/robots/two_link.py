"""The paper's two-link manipulator (eq. 17, Table 1), analytic and JIT-compilable.

Two variants share one parameter vector:

* ``"physical"`` (default): point masses at the link ends, the physically consistent model
  of docs/model.md §1, for which ``dM/dt - 2 C`` is skew-symmetric (property P2).
* ``"paper_literal"``: the paper's printed ``C q̇ = [-b12 q̇1² - 2 b12 q̇1 q̇2, b12 q̇2²]`` and
  ``c1 = (m1+m2) l1 cos q2 + m2 l2 cos(q1+q2)``. They violate P2 and the physics; the
  variant exists only to show what the printed equations do.

The kernels (``two_link_*_into``) take the packed parameter vector ``p`` (see
:meth:`TwoLinkParams.to_array`) and write into preallocated outputs, so the compiled
simulator calls them without allocating. :class:`TwoLinkArm` wraps them in the
:class:`~robosmc.robots.base.RobotModel` protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import sin_cos
from robosmc.robots.base import Array

Variant = Literal["physical", "paper_literal"]
VARIANTS: tuple[str, ...] = ("physical", "paper_literal")

# Index of each entry in the packed parameter vector.
P_L1, P_L2, P_M1, P_M2, P_J1, P_J2, P_G, P_LITERAL = range(8)
N_PARAMS = 8


# Table 1's estimated masses [kg] (m̂1, m̂2), 20 % below the true ones: the nominal model.
M1_NOMINAL = 0.4
M2_NOMINAL = 1.2


@dataclass(frozen=True)
class TwoLinkParams:
    """Physical parameters of the two-link arm (paper Table 1).

    ============  =====================================  ==========  ===================
    field         meaning                                value       source
    ============  =====================================  ==========  ===================
    ``l1``        length of link 1 [m]                   1.0         Table 1
    ``l2``        length of link 2 [m]                   0.85        Table 1
    ``m1``        mass of link 1 (point mass at its end) 0.5 kg      Table 1 (true)
    ``m2``        mass of link 2 (point mass at its end) 1.5 kg      Table 1 (true)
    ``J1``        motor 1 inertia [kg m²], adds to M11   5.0         Table 1 ("kg m")
    ``J2``        motor 2 inertia [kg m²], adds to M22   5.0         Table 1 ("kg m")
    ``g``         gravitational acceleration [m/s²]      9.8         Table 1
    ============  =====================================  ==========  ===================

    The controller's nominal model uses the estimated masses m̂1 = 0.4 kg, m̂2 = 1.2 kg
    (Table 1, i.e. 20 % low): :meth:`paper_nominal`.
    """

    l1: float = 1.0
    l2: float = 0.85
    m1: float = 0.5
    m2: float = 1.5
    J1: float = 5.0
    J2: float = 5.0
    g: float = 9.8

    def __post_init__(self) -> None:
        for name in ("l1", "l2", "m1", "m2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"TwoLinkParams.{name} must be a finite number > 0, got {value}")
        for name in ("J1", "J2", "g"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"TwoLinkParams.{name} must be a finite number >= 0, got {value}")

    @classmethod
    def paper_true(cls) -> TwoLinkParams:
        """The true plant of Table 1 (m1 = 0.5 kg, m2 = 1.5 kg)."""
        return cls()

    @classmethod
    def paper_nominal(cls) -> TwoLinkParams:
        """The controller's model of Table 1 (m̂1 = 0.4 kg, m̂2 = 1.2 kg)."""
        return cls(m1=M1_NOMINAL, m2=M2_NOMINAL)

    def scaled_masses(self, factor: float) -> TwoLinkParams:
        """A copy with both link masses multiplied by ``factor``."""
        return replace(self, m1=self.m1 * factor, m2=self.m2 * factor)

    def to_array(self, variant: Variant = "physical") -> Array:
        """Pack into the parameter vector the kernels take (size ``N_PARAMS``)."""
        if variant not in VARIANTS:
            raise ValueError(f"unknown two-link variant {variant!r}; expected one of {VARIANTS}")
        return np.array(
            [
                self.l1,
                self.l2,
                self.m1,
                self.m2,
                self.J1,
                self.J2,
                self.g,
                1.0 if variant == "paper_literal" else 0.0,
            ]
        )


# --------------------------------------------------------------------------- kernels


@jitable
def two_link_terms(p, q, dq1, dq2):
    """``(m11, m12, m22, b1, b2)``: M(q) and the bias C(q, dq) dq + G(q) of eq. 17.

    Every other kernel derives from this one, which needs only sin and cos of q1 and q2
    (``cos(q1 + q2) = c1 c2 - s1 s2``), both from :func:`robosmc._vmath.sin_cos`: plain
    arithmetic, so that the batched engine's lane loop vectorizes it.
    """
    l1, l2, m1, m2, g = p[P_L1], p[P_L2], p[P_M1], p[P_M2], p[P_G]
    s1, c1 = sin_cos(q[0])
    s2, c2 = sin_cos(q[1])
    c12 = c1 * c2 - s1 * s2
    m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
    m11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2 + p[P_J1]
    m22 = m2 * l2 * l2 + p[P_J2]
    h = m2 * l1 * l2 * s2
    g2 = g * m2 * l2 * c12
    if p[P_LITERAL] != 0.0:
        # As printed: C q̇ = [-b12 q̇1² - 2 b12 q̇1 q̇2, b12 q̇2²], c1 with cos(q2).
        b1 = g * (m1 + m2) * l1 * c2 + g2 - h * dq1 * dq1 - 2.0 * h * dq1 * dq2
        b2 = g2 + h * dq2 * dq2
    else:
        b1 = g * (m1 + m2) * l1 * c1 + g2 - h * (2.0 * dq1 * dq2 + dq2 * dq2)
        b2 = g2 + h * dq1 * dq1
    return m11, m12, m22, b1, b2


@jitable
def two_link_mass_matrix_into(p, q, out):
    """M(q) of eq. 17 into ``out`` (2 x 2)."""
    m11, m12, m22, _, _ = two_link_terms(p, q, 0.0, 0.0)
    out[0, 0] = m11
    out[0, 1] = m12
    out[1, 0] = m12
    out[1, 1] = m22


@jitable
def two_link_coriolis_matrix_into(p, q, dq, out):
    """C(q, dq) into ``out`` (2 x 2).

    Physical: ``h [[-dq2, -(dq1+dq2)], [dq1, 0]]`` with ``h = m2 l1 l2 sin q2``.
    Paper literal: ``b12 [[-dq1, -2 dq1], [0, dq2]]``, the matrix whose product with dq is
    the paper's printed vector.
    """
    h = p[P_M2] * p[P_L1] * p[P_L2] * sin_cos(q[1])[0]
    if p[P_LITERAL] != 0.0:
        out[0, 0] = -h * dq[0]
        out[0, 1] = -2.0 * h * dq[0]
        out[1, 0] = 0.0
        out[1, 1] = h * dq[1]
    else:
        out[0, 0] = -h * dq[1]
        out[0, 1] = -h * (dq[0] + dq[1])
        out[1, 0] = h * dq[0]
        out[1, 1] = 0.0


@jitable
def two_link_gravity_into(p, q, out):
    """G(q) of eq. 17 into ``out`` (size 2): the bias at dq = 0."""
    _, _, _, b1, b2 = two_link_terms(p, q, 0.0, 0.0)
    out[0] = b1
    out[1] = b2


@jitable
def two_link_bias_into(p, q, dq, out):
    """C(q, dq) dq + G(q) into ``out`` (size 2)."""
    _, _, _, b1, b2 = two_link_terms(p, q, dq[0], dq[1])
    out[0] = b1
    out[1] = b2


@jitable
def two_link_inverse_dynamics_into(p, q, dq, ddq, out):
    """tau = M(q) ddq + C(q, dq) dq + G(q) into ``out`` (size 2)."""
    m11, m12, m22, b1, b2 = two_link_terms(p, q, dq[0], dq[1])
    out[0] = m11 * ddq[0] + m12 * ddq[1] + b1
    out[1] = m12 * ddq[0] + m22 * ddq[1] + b2


@jitable
def two_link_forward_dynamics_into(p, q, dq, tau, out):
    """ddq = M(q)^-1 (tau - C dq - G) into ``out`` (size 2), closed-form 2 x 2 solve."""
    m11, m12, m22, b1, b2 = two_link_terms(p, q, dq[0], dq[1])
    r1 = tau[0] - b1
    r2 = tau[1] - b2
    inv_det = 1.0 / (m11 * m22 - m12 * m12)
    out[0] = (m22 * r1 - m12 * r2) * inv_det
    out[1] = (m11 * r2 - m12 * r1) * inv_det


def two_link_potential_energy(p: Array, q: Array) -> float:
    """Potential energy V(q) with G = dV/dq (physical variant only)."""
    l1, l2, m1, m2, g = p[P_L1], p[P_L2], p[P_M1], p[P_M2], p[P_G]
    return g * ((m1 + m2) * l1 * sin_cos(q[0])[0] + m2 * l2 * sin_cos(q[0] + q[1])[0])


# --------------------------------------------------------------------------- model


class TwoLinkArm:
    """The two-link arm as a :class:`~robosmc.robots.base.RobotModel`.

    Parameters
    ----------
    params : TwoLinkParams
        Physical parameters (default: the true plant of Table 1).
    variant : {"physical", "paper_literal"}
        Which printed form of eq. 17 to use (see module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> arm = TwoLinkArm()
    >>> q, dq = np.array([0.3, 1.1]), np.array([0.5, -0.2])
    >>> tau = arm.inverse_dynamics(q, dq, np.array([1.0, 2.0]))
    >>> np.allclose(arm.forward_dynamics(q, dq, tau), [1.0, 2.0])
    True
    """

    n = 2

    def __init__(self, params: TwoLinkParams | None = None, variant: Variant = "physical"):
        self.params = params if params is not None else TwoLinkParams()
        self.variant = variant
        self._p = self.params.to_array(variant)
        self._p.flags.writeable = False

    def __repr__(self) -> str:
        return f"TwoLinkArm({self.params!r}, variant={self.variant!r})"

    @property
    def packed(self) -> Array:
        """The read-only parameter vector that the compiled kernels take."""
        return self._p

    def mass_matrix(self, q: Array) -> Array:
        out = np.empty((2, 2))
        two_link_mass_matrix_into(self._p, np.asarray(q, float), out)
        return out

    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        out = np.empty((2, 2))
        two_link_coriolis_matrix_into(self._p, np.asarray(q, float), np.asarray(dq, float), out)
        return out

    def gravity_torque(self, q: Array) -> Array:
        out = np.empty(2)
        two_link_gravity_into(self._p, np.asarray(q, float), out)
        return out

    def bias_torque(self, q: Array, dq: Array) -> Array:
        out = np.empty(2)
        two_link_bias_into(self._p, np.asarray(q, float), np.asarray(dq, float), out)
        return out

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        out = np.empty(2)
        two_link_inverse_dynamics_into(
            self._p, np.asarray(q, float), np.asarray(dq, float), np.asarray(ddq, float), out
        )
        return out

    def forward_dynamics(self, q: Array, dq: Array, tau: Array) -> Array:
        out = np.empty(2)
        two_link_forward_dynamics_into(
            self._p, np.asarray(q, float), np.asarray(dq, float), np.asarray(tau, float), out
        )
        return out

    def energy(self, q: Array, dq: Array) -> float:
        """Kinetic plus potential energy [J] (meaningful for the physical variant)."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return 0.5 * float(dq @ self.mass_matrix(q) @ dq) + two_link_potential_energy(self._p, q)

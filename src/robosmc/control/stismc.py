"""The proposed law: integral sliding mode with a super-twisting continuous part.

Notes
-----
Paper eq. 10–16, as read in docs/model.md §3. With ``x = [e; de]``, ``ẋ = A x + B (w + d)``,
``A = [[0, I], [0, 0]]``, ``B = [0; I]`` and ``w = u_nom + u_c``:

* nominal control (the paper's η-terms, a homogeneous finite-time law)::

      u_nom = -η1 e/‖e‖^(2/3) - η2 de/‖de‖^(1/2)

* integral sliding variable (eq. 11) with ``Gs = [0, I]``, so ``s(0) = 0`` and
  ``ṡ = u_c + d``::

      s = de(t) - de(0) - ∫0^t u_nom dτ

* continuous part, multivariable super-twisting (eq. 14,
  :func:`~robosmc.control.supertwisting.supertwisting_into`)::

      u_c = -k1 s/‖s‖^(1/2) - k2 s + v,    v̇ = -k3 s/‖s‖ - k4 s,    v(0) = 0

* in sliding mode ``v → -d`` (eq. 16): ``d_hat = -v`` estimates the lumped disturbance in
  acceleration units.

The internal states ``∫u_nom`` and ``v`` advance by forward Euler over the control period.
State layout ``z`` (n, 3): ``[∫u_nom, v, de(0)]``.
"""

from __future__ import annotations

import dataclasses

from robosmc._jit import jitable
from robosmc.control._math import inv_norm_pow
from robosmc.control.gains import Gains, GainValue
from robosmc.control.supertwisting import supertwisting_component, supertwisting_norms

ST_ETA1, ST_ETA2, ST_K1, ST_K2, ST_K3, ST_K4 = 0, 1, 2, 3, 4, 5
Z_INT_UNOM, Z_V, Z_DE0 = 0, 1, 2
# Exponents of the nominal law: α2 = 1/2, α1 = α2 / (2 - α2) = 1/3 (docs/model.md §3).
E_POWER = 2.0 / 3.0
DE_POWER = 0.5


@dataclasses.dataclass(frozen=True)
class STISMCGains(Gains):
    """Gains of the proposed law; paper: η1 = 35, η2 = 15, k1 = 2.1, k2 = 40, k3 = 2.5, k4 = 60.

    Attributes
    ----------
    eta1, eta2 : float or tuple
        Nominal-law gains on e and de.
    k1, k2, k3, k4 : float or tuple
        Super-twisting gains of eq. 14.
    """

    eta1: GainValue = 35.0
    eta2: GainValue = 15.0
    k1: GainValue = 2.1
    k2: GainValue = 40.0
    k3: GainValue = 2.5
    k4: GainValue = 60.0


@jitable
def stismc_init(P, e, de, z):
    """Start on the sliding surface: ∫u_nom = 0, v = 0, remember de(0)."""
    for i in range(e.shape[0]):
        z[i, Z_INT_UNOM] = 0.0
        z[i, Z_V] = 0.0
        z[i, Z_DE0] = de[i]


@jitable
def stismc_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of ST-ISMC; ``aux`` gets s and d_hat = -v."""
    n = e.shape[0]
    r_e = inv_norm_pow(e, E_POWER)
    r_de = inv_norm_pow(de, DE_POWER)
    # s = de - de(0) - ∫u_nom (eq. 11 with Gs = [0, I]), kept in aux[:, 0].
    for i in range(n):
        aux[i, 0] = de[i] - z[i, Z_DE0] - z[i, Z_INT_UNOM]
    r_half, r_one = supertwisting_norms(aux[:, 0])
    for i in range(n):
        s_i = aux[i, 0]
        v_i = z[i, Z_V]
        u_nom = -P[i, ST_ETA1] * e[i] * r_e - P[i, ST_ETA2] * de[i] * r_de
        u_c, dv = supertwisting_component(
            P[i, ST_K1], P[i, ST_K2], P[i, ST_K3], P[i, ST_K4], s_i, v_i, r_half, r_one
        )
        w[i] = u_nom + u_c
        z_next[i, Z_INT_UNOM] = z[i, Z_INT_UNOM] + dt * u_nom
        z_next[i, Z_V] = v_i + dt * dv
        z_next[i, Z_DE0] = z[i, Z_DE0]
        aux[i, 1] = -v_i

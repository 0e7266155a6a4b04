"""The multivariable super-twisting algorithm (paper eq. 5–9), a component on its own.

For the system ``ẋ = B (d + u)`` (eq. 5) the law (eq. 6) is

    u = B^-1 [ -k1 x/‖x‖^(1/2) - k2 x + v ],     v̇ = -k3 x/‖x‖ - k4 x,     v(0) = 0

and once ``x`` has reached 0 in finite time, ``v = -B d`` (eq. 9; ``-d`` for B = I): the
algorithm is both a controller and a disturbance estimator, ``d_hat = -v``. The same kernel
(:func:`supertwisting_into`) is the continuous part of the proposed ST-ISMC law, acting on
its sliding variable.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import sqrt
from robosmc.control._math import inv_norm_pow
from robosmc.control.gains import Gains, GainValue
from robosmc.robots.base import Array


@jitable
def supertwisting_component(k1, k2, k3, k4, x_i, v_i, r_half, r_one):
    """Eq. 6 (without ``B^-1``) for component i: ``(u_i, v̇_i)``.

    ``r_half = 1/‖x‖^(1/2)`` and ``r_one = 1/‖x‖`` (0 at x = 0) couple the components
    through the norm of the whole vector x; :func:`supertwisting_into` computes them.
    """
    u_i = -k1 * x_i * r_half - k2 * x_i + v_i
    dv_i = -k3 * x_i * r_one - k4 * x_i
    return u_i, dv_i


@jitable
def supertwisting_norms(x):
    """``(1/‖x‖^(1/2), 1/‖x‖)`` of eq. 6, both 0 at x = 0."""
    r_one = inv_norm_pow(x, 1.0)
    return sqrt(r_one), r_one


@jitable
def supertwisting_into(k1, k2, k3, k4, x, v, u, dv):
    """Eq. 6 without ``B^-1``: ``u`` and ``dv = v̇`` into the outputs (size n).

    ``k1`` … ``k4`` are per-component gain vectors (size n).
    """
    r_half, r_one = supertwisting_norms(x)
    for i in range(x.shape[0]):
        u[i], dv[i] = supertwisting_component(
            k1[i], k2[i], k3[i], k4[i], x[i], v[i], r_half, r_one
        )


@dataclasses.dataclass(frozen=True)
class SuperTwistingGains(Gains):
    """Gains k1 … k4 > 0 of eq. 6 (defaults: the paper's ST-ISMC values)."""

    k1: GainValue = 2.1
    k2: GainValue = 40.0
    k3: GainValue = 2.5
    k4: GainValue = 60.0


@dataclasses.dataclass(frozen=True)
class SuperTwistingRun:
    """Record of :func:`simulate_supertwisting`: arrays of shape (N+1, n), time first."""

    t: Array
    x: Array
    u: Array
    v: Array
    d: Array
    B: Array

    @property
    def d_hat(self) -> Array:
        """The disturbance estimate ``-B^-1 v`` (eq. 9; ``-v`` for B = I).

        In closed loop ``ẋ = B d - k1 x/‖x‖^(1/2) - k2 x + v``, so at x = 0, ``v = -B d``.
        """
        return -np.linalg.solve(self.B, self.v.T).T


def simulate_supertwisting(
    d: Callable[[float], Array],
    x0: Array,
    *,
    gains: SuperTwistingGains | None = None,
    B: Array | None = None,
    dt: float = 1e-4,
    t_final: float = 5.0,
) -> SuperTwistingRun:
    """Run the closed loop ``ẋ = B (d(t) + u)`` under eq. 6 by forward Euler.

    Parameters
    ----------
    d : callable
        The unknown disturbance, ``d(t) -> array (size n)``.
    x0 : array (size n)
        Initial state.
    gains : SuperTwistingGains, optional
        k1 … k4 (default: the paper's).
    B : array (n x n), optional
        The known invertible input matrix (default identity).
    dt, t_final : float
        Step and horizon [s].

    Returns
    -------
    SuperTwistingRun
        With ``d_hat = -B^-1 v`` converging to ``d`` once ``x`` has reached 0.

    Examples
    --------
    >>> import numpy as np
    >>> run = simulate_supertwisting(lambda t: np.array([1.0, -0.5]), np.array([0.1, 0.0]))
    >>> bool(np.allclose(run.d_hat[-1], [1.0, -0.5], atol=1e-3))
    True
    """
    gains = gains if gains is not None else SuperTwistingGains()
    x = np.array(x0, dtype=float)
    n = x.shape[0]
    B = np.eye(n) if B is None else np.asarray(B, dtype=float)
    B_inv = np.linalg.inv(B)
    P = gains.to_array(n)
    k1, k2, k3, k4 = (np.ascontiguousarray(P[:, j]) for j in range(4))
    n_steps = round(t_final / dt)
    t = np.arange(n_steps + 1) * dt
    xs, us, vs, ds = (np.empty((n_steps + 1, n)) for _ in range(4))
    v = np.zeros(n)
    u_st, dv = np.empty(n), np.empty(n)
    for k in range(n_steps + 1):
        dk = np.asarray(d(t[k]), dtype=float)
        supertwisting_into(k1, k2, k3, k4, x, v, u_st, dv)
        u = B_inv @ u_st
        xs[k], us[k], vs[k], ds[k] = x, u, v, dk
        x = x + dt * (B @ (dk + u))
        v = v + dt * dv
    return SuperTwistingRun(t, xs, us, vs, ds, B)

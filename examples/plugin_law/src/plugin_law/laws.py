"""The example's laws (robosmc's ``docs/laws.md``), at both levels.

``ast_smc`` and ``ct_pid`` are acceleration-level laws: they return the virtual input ``w``;
robosmc forms the torque through the nominal inverse dynamics,
``tau = M0 (ddq_ref + w) + C0 dq + G0``, so that ``ddot e = w + d`` with ``d`` the lumped
disturbance in acceleration units. ``pd_gravity`` is a torque-level law: it returns the
torque itself, from the measurement, the reference and the nominal model's terms
(``M0``, ``C0 dq``, ``G0`` at the measurement) that robosmc hands it.
"""

from __future__ import annotations

import dataclasses
import math

from robosmc.control import Gains, GainValue, jitable, register_law

# Columns of the packed gains, in the order of the dataclass fields.
A_LAM, A_ALPHA0, A_ALPHA_MIN, A_OMEGA, A_GAMMA, A_MU, A_EPS = range(7)
Z_V, Z_ALPHA = 0, 1
P_KP, P_KD, P_KI = range(3)
Z_INT_E = 0
G_KP, G_KD = range(2)


@jitable
def sign(x):
    """The sign of ``x`` (0 at 0)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@dataclasses.dataclass(frozen=True)
class ASTSMCGains(Gains):
    """Gains of the adaptive-gain super-twisting law.

    Attributes
    ----------
    lam : float or tuple
        Slope of the sliding surface ``s = de + lam e`` [1/s].
    alpha0 : float or tuple
        The gain ``alpha`` at the start [rad^(1/2)/s^(3/2)], >= ``alpha_min``.
    alpha_min : float or tuple
        The least ``alpha`` the adaptation keeps [rad^(1/2)/s^(3/2)], > 0.
    omega, gamma : float or tuple
        Adaptation rate ``omega sqrt(gamma / 2)`` of ``alpha`` [rad^(1/2)/s^(5/2)].
    mu : float or tuple
        Half-width of the band of ``s`` in which ``alpha`` decreases [rad/s], > 0.
    eps : float or tuple
        ``beta = 2 eps alpha``: the integral gain's ratio to ``alpha`` [1/s^(1/2)], > 0.
    """

    lam: GainValue = 6.0
    alpha0: GainValue = 2.0
    alpha_min: GainValue = 0.5
    omega: GainValue = 40.0
    gamma: GainValue = 2.0
    mu: GainValue = 0.05
    eps: GainValue = 1.0

    constraints = {  # noqa: RUF012
        "alpha_min": (0.0, math.inf, False),
        "mu": (0.0, math.inf, False),
        "eps": (0.0, math.inf, False),
    }


def ast_init(P, e, de, z):
    """Start with ``v = 0`` and ``alpha = alpha0``."""
    for i in range(e.shape[0]):
        z[i, Z_V] = 0.0
        z[i, Z_ALPHA] = P[i, A_ALPHA0]
        z[i, 2] = 0.0


def ast_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of the adaptive super-twisting law.

    Shtessel, Taleb & Plestan, "A novel adaptive-gain supertwisting sliding mode controller:
    methodology and application", Automatica 48(5), 2012, eq. (6)-(8)::

        s = de + lam e,     u = -alpha |s|^(1/2) sign(s) + v,     v' = -beta sign(s)
        alpha' = omega sqrt(gamma/2) sign(|s| - mu)   (while alpha > alpha_min; else it
                 grows back),   beta = 2 eps alpha

    and ``w = -lam de + u``, so that ``s' = u + d``. ``aux``: ``s`` and the estimate
    ``d_hat = -v``. Forward Euler over the control period ``dt``.
    """
    for i in range(e.shape[0]):
        lam = P[i, A_LAM]
        s = de[i] + lam * e[i]
        v = z[i, Z_V]
        alpha = z[i, Z_ALPHA]
        sg = sign(s)
        u = -alpha * math.sqrt(abs(s)) * sg + v
        w[i] = -lam * de[i] + u
        rate = P[i, A_OMEGA] * math.sqrt(0.5 * P[i, A_GAMMA])
        dalpha = rate * sign(abs(s) - P[i, A_MU])
        if alpha <= P[i, A_ALPHA_MIN]:
            dalpha = rate
        z_next[i, Z_V] = v - dt * 2.0 * P[i, A_EPS] * alpha * sg
        z_next[i, Z_ALPHA] = max(alpha + dt * dalpha, P[i, A_ALPHA_MIN])
        z_next[i, 2] = 0.0
        aux[i, 0] = s
        aux[i, 1] = -v


register_law(
    "ast_smc",
    gains=ASTSMCGains,
    init=ast_init,
    step=ast_step,
    label="AST-SMC",
    description="adaptive-gain super-twisting sliding mode control (Shtessel et al. 2012)",
    state_width=2,
    has_sliding_variable=True,
    has_estimate=True,
)


@dataclasses.dataclass(frozen=True)
class CTPIDGains(Gains):
    """Gains of computed-torque PID control: ``w = -kp e - kd de - ki ∫e``.

    Attributes
    ----------
    kp : float or tuple
        Proportional gain [1/s²].
    kd : float or tuple
        Derivative gain [1/s].
    ki : float or tuple
        Integral gain [1/s³]; the closed loop ``s³ + kd s² + kp s + ki`` is stable for
        ``kd kp > ki`` (Routh).
    """

    kp: GainValue = 100.0
    kd: GainValue = 20.0
    ki: GainValue = 200.0


def pid_init(P, e, de, z):
    """The integral of the error starts at zero."""
    for i in range(e.shape[0]):
        for c in range(z.shape[1]):
            z[i, c] = 0.0


def pid_step(P, z, e, de, dt, w, z_next, aux):
    """One sample of computed-torque PID (Craig, "Introduction to Robotics", §10.6):
    the outer loop of computed-torque control with integral action, which removes a
    constant disturbance's steady error. ``aux``: none (zeros)."""
    for i in range(e.shape[0]):
        integral = z[i, Z_INT_E]
        w[i] = -P[i, P_KP] * e[i] - P[i, P_KD] * de[i] - P[i, P_KI] * integral
        z_next[i, Z_INT_E] = integral + dt * e[i]
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0


register_law(
    "ct_pid",
    gains=CTPIDGains,
    init=pid_init,
    step=pid_step,
    label="CT-PID",
    description="computed-torque control with integral action",
    state_width=1,
)


@dataclasses.dataclass(frozen=True)
class PDGravityGains(Gains):
    """Gains of PD control with gravity compensation: ``tau = G0(q) - kp e - kd de``.

    Attributes
    ----------
    kp : float or tuple
        Stiffness [N m/rad].
    kd : float or tuple
        Damping [N m s/rad].
    """

    kp: GainValue = 2500.0
    kd: GainValue = 200.0


def pdg_init(P, t, q, dq, ref, z):
    """No state."""
    for i in range(q.shape[0]):
        for c in range(z.shape[1]):
            z[i, c] = 0.0


def pdg_step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
    """One sample of PD control with gravity compensation (Takegaki & Arimoto, "A new
    feedback method for dynamic control of manipulators", J. Dyn. Sys. Meas. Control
    103(2), 1981), written for tracking: ``tau = g0 - kp (q - q_ref) - kd (dq - dq_ref)``,
    with ``g0 = G0(q)`` the nominal model's gravity at the measurement. It uses no model of
    the inertia, so it tracks a moving reference with an error that falls as the gains
    rise; at rest on the reference with an exact model it holds the arm with ``G(q)``.
    ``aux``: none (zeros)."""
    for i in range(q.shape[0]):
        e = q[i] - ref[0, i]
        de = dq[i] - ref[1, i]
        tau[i] = g0[i] - P[i, G_KP] * e - P[i, G_KD] * de
        z_next[i, 0] = 0.0
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0


register_law(
    "pd_gravity",
    gains=PDGravityGains,
    init=pdg_init,
    step=pdg_step,
    label="PD+G",
    description="PD control with gravity compensation, at the torque level",
    level="torque",
)

"""The two doors of DESIGN.md: ``inverse_dynamics`` for the controller, ``forward_dynamics``
for the plant, callable from the one sampled-data loop on either path.

In compiled code a robot is the packed parameter vector of the analytic two-link arm
(:meth:`TwoLinkArm.packed`). In Python a robot may also be any object with
``inverse_dynamics_into(q, dq, ddq, out)`` and ``forward_dynamics_into(q, dq, tau, out)``
(a URDF robot through Pinocchio, say); the readable loop then drives it unchanged.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.extending import overload

from robosmc._jit import jitable
from robosmc.robots.two_link import (
    two_link_forward_dynamics_into,
    two_link_inverse_dynamics_into,
)


def robot_inverse_dynamics(robot, q, dq, ddq, out):
    """tau = M ddq + C dq + G of ``robot`` into ``out``."""
    if isinstance(robot, np.ndarray):
        two_link_inverse_dynamics_into(robot, q, dq, ddq, out)
    else:
        robot.inverse_dynamics_into(q, dq, ddq, out)


def robot_forward_dynamics(robot, q, dq, tau, out):
    """ddq = M^-1 (tau - C dq - G) of ``robot`` into ``out``."""
    if isinstance(robot, np.ndarray):
        two_link_forward_dynamics_into(robot, q, dq, tau, out)
    else:
        robot.forward_dynamics_into(q, dq, tau, out)


@overload(robot_inverse_dynamics)
def _robot_inverse_dynamics_jit(robot, q, dq, ddq, out):
    if isinstance(robot, types.Array):

        def impl(robot, q, dq, ddq, out):
            two_link_inverse_dynamics_into(robot, q, dq, ddq, out)

        return impl
    return None


@overload(robot_forward_dynamics)
def _robot_forward_dynamics_jit(robot, q, dq, tau, out):
    if isinstance(robot, types.Array):

        def impl(robot, q, dq, tau, out):
            two_link_forward_dynamics_into(robot, q, dq, tau, out)

        return impl
    return None


@jitable
def nominal_terms(robot, q, dq, scratch, M, c, g):
    """``M(q)``, ``c = C(q, dq) dq`` and ``g = G(q)`` of ``robot`` from its inverse dynamics
    alone (DESIGN.md: the robot enters through its two doors), n + 2 calls: ``g`` at rest,
    ``c`` at zero acceleration less ``g``, and column j of ``M`` from the unit
    acceleration e_j less ``g`` (docs/laws.md, the torque level).

    ``scratch`` (3, n) is overwritten; ``M`` (n, n), ``c`` and ``g`` (n,) are written. The
    door loop (:mod:`robosmc.sim.doors.derive`) inlines this body into the loop it derives,
    so that each call is a door of its own.
    """
    zero = scratch[0]
    unit = scratch[1]
    col = scratch[2]
    for i in range(q.shape[0]):
        zero[i] = 0.0
        unit[i] = 0.0
    robot_inverse_dynamics(robot, q, zero, zero, g)
    robot_inverse_dynamics(robot, q, dq, zero, c)
    for i in range(q.shape[0]):
        c[i] -= g[i]
    for j in range(q.shape[0]):
        unit[j] = 1.0
        robot_inverse_dynamics(robot, q, zero, unit, col)
        unit[j] = 0.0
        for i in range(q.shape[0]):
            M[i, j] = col[i] - g[i]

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

"""Robot models: the :class:`RobotModel` protocol, the paper's two-link arm, URDF robots.

:class:`PinocchioRobot` imports Pinocchio only when a robot is built (the ``[robots]``
extra); without it, building one says what to install.
"""

from robosmc.robots.base import RobotModel
from robosmc.robots.pinocchio_robot import PinocchioRobot
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams

__all__ = ["PinocchioRobot", "RobotModel", "TwoLinkArm", "TwoLinkParams"]

"""Robot models: the :class:`RobotModel` protocol, the paper's two-link arm, URDF robots,
MuJoCo models.

:class:`PinocchioRobot` imports Pinocchio only when a robot is built (the ``[robots]``
extra), :class:`MujocoModel` and :func:`mujoco_from_urdf` (a URDF compiled by MuJoCo, for a
loop of your own) import MuJoCo only when called (the ``[mujoco]`` extra); without them,
building one says what to install.
"""

from robosmc.robots.base import RobotModel
from robosmc.robots.mujoco_robot import MujocoModel, mujoco_from_urdf
from robosmc.robots.pinocchio_robot import PinocchioRobot
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams

__all__ = [
    "MujocoModel",
    "PinocchioRobot",
    "RobotModel",
    "TwoLinkArm",
    "TwoLinkParams",
    "mujoco_from_urdf",
]

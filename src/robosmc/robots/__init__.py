"""Robot models: the :class:`RobotModel` protocol and the paper's two-link arm."""

from robosmc.robots.base import RobotModel
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams

__all__ = ["RobotModel", "TwoLinkArm", "TwoLinkParams"]

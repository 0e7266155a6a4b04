"""robosmc — robust tracking control of robot manipulators.

Reproduces *Design of Super Twisting Integral Sliding Mode Control for Industrial Robot
Manipulator* exactly (as read in docs/model.md) and fast.

>>> import robosmc
>>> scenario = robosmc.paper_scenario(controller="stismc", q0=(1.0, 1.5))
>>> scenario.controller.name, scenario.sim.t_final
('stismc', 20.0)
"""

from robosmc import metrics
from robosmc._version import package_version
from robosmc.config import Scenario, load_scenario, with_overrides
from robosmc.controller import Controller
from robosmc.errors import ConfigError, NonFiniteTorque, RobosmcError, SimulationDiverged
from robosmc.experiments.paper import paper_scenario
from robosmc.robots import RobotModel, TwoLinkArm, TwoLinkParams
from robosmc.sim.batch import BatchResult
from robosmc.sim.result import SimResult
from robosmc.sim.simulate import simulate, simulate_batch

__version__ = package_version()

__all__ = [
    "BatchResult",
    "ConfigError",
    "Controller",
    "NonFiniteTorque",
    "RobosmcError",
    "RobotModel",
    "Scenario",
    "SimResult",
    "SimulationDiverged",
    "TwoLinkArm",
    "TwoLinkParams",
    "__version__",
    "load_scenario",
    "metrics",
    "paper_scenario",
    "simulate",
    "simulate_batch",
    "with_overrides",
]

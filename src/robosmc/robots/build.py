"""From a ``[robot]`` section to the two robots of a run: the true plant and the nominal model.

* ``kind = "two_link"``: the paper's arm, :class:`~robosmc.robots.two_link.TwoLinkArm` with
  the true masses and with the estimated ones (Table 1).
* ``kind = "urdf"`` / ``"example"``: a :class:`~robosmc.robots.pinocchio_robot.PinocchioRobot`
  loaded once per process (cached), and a nominal model derived from it
  (:mod:`robosmc.robots.uncertainty`): ``nominal = "scale"`` multiplies every body's mass and
  inertia by ``mass_scale_nominal`` (the paper's 0.8); ``"random"`` draws one factor per body
  in ``[perturbation_low, perturbation_high]`` from ``perturbation_seed``; ``"same"`` is the
  true model (no uncertainty).
* ``kind = "mujoco"``: a :class:`~robosmc.robots.mujoco_robot.MujocoModel` plant and the
  nominal model of :func:`~robosmc.robots.mujoco_robot.build_mujoco_robots` (Pinocchio on the
  matching URDF, or MuJoCo's ``mj_inverse`` for an MJCF alone).
"""

from __future__ import annotations

from typing import Any

from robosmc.errors import ConfigError
from robosmc.robots.base import file_stamp
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams
from robosmc.robots.uncertainty import nominal_model

_ROBOT_CACHE: dict[tuple, Any] = {}


def load_true_robot(cfg: Any) -> Any:
    """The true URDF robot of a robot section (loaded once per process).

    Raises
    ------
    ConfigError
        Naming ``robot.urdf``, ``robot.example``, ``robot.lock_joints`` … for a missing or
        malformed URDF, an unknown robot or joint, or an unsupported model.
    """
    from robosmc.robots.pinocchio_robot import PinocchioRobot

    source = cfg.example if cfg.kind == "example" else cfg.urdf
    stamp = file_stamp(getattr(cfg, "urdf", ""))  # an edited URDF is loaded again
    key = (cfg.kind, source, cfg.lock_joints, cfg.armature, cfg.g, stamp)
    if key not in _ROBOT_CACHE:
        kwargs: dict[str, Any] = {
            "lock_joints": cfg.lock_joints,
            "gravity": (0.0, 0.0, -cfg.g),
            "armature": cfg.armature or None,
        }
        try:
            if cfg.kind == "example":
                robot = PinocchioRobot.from_example(cfg.example, **kwargs)
            else:
                robot = PinocchioRobot.from_urdf(cfg.urdf, **kwargs)
        except ConfigError as exc:
            field = exc.field if exc.field.startswith("robot") else f"robot.{exc.field}"
            raise ConfigError(field, str(exc).split(": ", 1)[-1]) from None
        _ROBOT_CACHE[key] = robot
    return _ROBOT_CACHE[key]


def robot_dof(cfg: Any) -> int:
    """Degrees of freedom of a robot section (a URDF robot is loaded once to count them).

    Raises
    ------
    ConfigError
        As :func:`load_true_robot`, for a URDF robot that cannot be loaded.
    """
    if cfg.kind == "two_link":
        return TwoLinkArm.n
    if cfg.kind == "mujoco":
        from robosmc.robots.mujoco_robot import load_plant

        return load_plant(cfg).n
    return load_true_robot(cfg).n


def robot_gravity(cfg: Any) -> tuple[float, float, float]:
    """The gravity [m/s², world frame] of a robot section's plant.

    ``(0, 0, -g)`` for URDF robots and the two-link arm (whose plane of motion is upright,
    as in ``robots/data/two_link.urdf``); for a MuJoCo robot the plant's own:
    ``robot.gravity``, an MJCF's ``<option gravity>``, or ``(0, 0, -g)``
    (:func:`~robosmc.robots.mujoco_robot.config_gravity`).
    """
    if cfg.kind == "mujoco":
        from robosmc.robots.mujoco_robot import plant_gravity

        return plant_gravity(cfg)
    return (0.0, 0.0, -float(cfg.g))


def build_robots(cfg: Any) -> tuple[Any, Any]:
    """``(true, nominal)`` robots of a robot section (:data:`robosmc.config.RobotConfig`)."""
    if cfg.kind == "two_link":
        common = {"l1": cfg.l1, "l2": cfg.l2, "J1": cfg.J1, "J2": cfg.J2, "g": cfg.g}
        true = TwoLinkParams(m1=cfg.m1, m2=cfg.m2, **common)
        nominal = TwoLinkParams(m1=cfg.m1_nominal, m2=cfg.m2_nominal, **common)
        return TwoLinkArm(true, cfg.model), TwoLinkArm(nominal, cfg.model)
    if cfg.kind == "mujoco":
        from robosmc.robots.mujoco_robot import build_mujoco_robots

        return build_mujoco_robots(cfg)
    true = load_true_robot(cfg)
    return true, nominal_model(true, cfg)

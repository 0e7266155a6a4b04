"""Scenarios: TOML files mapped onto frozen, validated msgspec Structs.

A :class:`Scenario` says everything one closed-loop run needs: the robot (true and nominal,
``docs/model.md §1``), the controller and its gains (§3), the reference, the disturbance and
the sensor noise (§2), the initial state and the simulation settings (§4). Every field has a
unit and a default, the paper's (§6): ``Scenario()`` is ``robosmc.paper_scenario()`` but for
its name. Bad input fails at load time with a :class:`~robosmc.errors.ConfigError` of one
line that names the field by its dotted path, the bad value, and for an unknown key the
closest valid one.

Dotted paths (``"robot.m2"``, ``"controller.k1"``, ``"initial.q0"``) address fields for
overrides (:func:`with_overrides`), sweeps and studies.

The schema
----------
Each section is a frozen :class:`msgspec.Struct` with ``forbid_unknown_fields=True``; the
robot is a union tagged by ``kind`` (:class:`TwoLinkRobot`, :class:`UrdfRobot`,
:class:`ExampleRobot`, :class:`MujocoRobot`), the controller section of a file a union
tagged by ``name`` of one Struct per law, generated from the law's gain class. msgspec
converts and type-checks a parsed file in one pass; :func:`validate` adds the domain rules
(masses > 0, dt > 0, shapes against the robot's degrees of freedom, finite values).
``robosmc schema scenario`` prints the JSON Schema of a scenario file
(:func:`scenario_json_schema`).

msgspec rather than pydantic v2 (both were measured on the shipped ``paper.toml``): msgspec
converts the parsed file about five times faster (a cost :func:`with_overrides` pays for
every scenario of a batch), imports in less than half the time, and its frozen Structs
compare and hash like the dataclasses they replace.
pydantic's errors are richer (location tuple, input value, error type); msgspec's are one
message ending in the location (``Expected `float`, got `str` - at `$.sim.dt```), which one
function here reads with one pattern; it looks the bad value up in the input and the closest
valid key up in the schema (:func:`msgspec.inspect.type_info`).
"""

from __future__ import annotations

import difflib
import functools
import json
import math
import operator
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import msgspec
import numpy as np
import tomli_w

from robosmc.control.gains import Gains, GainValue
from robosmc.control.laws import (
    LAW_NAMES,
    LAWS,
    check_law,
    gains_class,
    law_names,
    law_record,
    on_register,
)
from robosmc.disturbances import paper_disturbance_terms
from robosmc.errors import ConfigError
from robosmc.limits import MAX_INT, check_data, check_int, check_name, check_steps
from robosmc.metrics import DEFAULT_CHATTER_CUTOFF
from robosmc.references import REFERENCE_KINDS, paper_reference
from robosmc.robots.build import robot_dof
from robosmc.robots.pinocchio_robot import check_urdf_path
from robosmc.robots.two_link import VARIANTS, TwoLinkParams

NOMINAL_KINDS = ("scale", "random", "same")

Terms = tuple[tuple[tuple[float, ...], ...], ...]  # (n, K, 3) table of sinusoids/exponentials


def did_you_mean(word: Any, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` to ``word``, or ``""``."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def choice_message(value: Any, choices: Iterable[str]) -> str:
    """``"unknown value 'x', expected one of a, b; did you mean 'a'?"``."""
    choices = list(choices)
    return f"unknown value {value!r}, expected one of {', '.join(choices)}" + did_you_mean(
        value, choices
    )


def _to_tuple(a: Any) -> Any:
    if isinstance(a, np.ndarray | list | tuple):
        return tuple(_to_tuple(x) for x in a)
    return float(a)


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A TOML table: frozen, no unknown keys."""


# --------------------------------------------------------------------------- robots


class _Robot(_Table, frozen=True, kw_only=True):
    @property
    def kind(self) -> str:
        """The robot's kind, the tag of the union (``"two_link"``, ``"urdf"``, …)."""
        return self.__struct_config__.tag  # type: ignore[return-value]


_TABLE_1 = TwoLinkParams.paper_true()
_TABLE_1_NOMINAL = TwoLinkParams.paper_nominal()


class TwoLinkRobot(_Robot, frozen=True, kw_only=True, tag_field="kind", tag="two_link"):
    """The paper's two-link arm, true and nominal (``docs/model.md §1``, Table 1)."""

    # Defaults: Table 1, whose one home is robosmc.robots.two_link.TwoLinkParams.
    model: Literal[VARIANTS] = "physical"  # "physical" or "paper_literal" (eq. 17 as printed)
    l1: float = _TABLE_1.l1  # [m] length of link 1
    l2: float = _TABLE_1.l2  # [m] length of link 2
    m1: float = _TABLE_1.m1  # [kg] true mass of link 1
    m2: float = _TABLE_1.m2  # [kg] true mass of link 2
    J1: float = _TABLE_1.J1  # [kg m²] motor 1 inertia
    J2: float = _TABLE_1.J2  # [kg m²] motor 2 inertia
    g: float = _TABLE_1.g  # [m/s²] gravity
    m1_nominal: float = _TABLE_1_NOMINAL.m1  # [kg] estimated mass of link 1 (m̂1)
    m2_nominal: float = _TABLE_1_NOMINAL.m2  # [kg] estimated mass of link 2 (m̂2)


class _PinocchioRobot(_Robot, frozen=True, kw_only=True):
    """Fields of every robot simulated through Pinocchio (``docs/robots.md``)."""

    lock_joints: tuple[str, ...] = ()  # joints held fixed at 0 (fingers)
    armature: tuple[float, ...] = ()  # [kg m²] rotor inertia per joint
    nominal: Literal[NOMINAL_KINDS] = "scale"  # "scale", "random" (seeded factors) or "same"
    mass_scale_nominal: float = 0.8  # [-] nominal = "scale": every mass and inertia × this
    perturbation_low: float = 0.8  # [-] nominal = "random": lowest factor
    perturbation_high: float = 1.2  # [-] nominal = "random": highest factor
    perturbation_seed: int = 0  # nominal = "random": seed of the factors
    g: float = 9.8  # [m/s²] gravity, along -z of the world


class UrdfRobot(_PinocchioRobot, frozen=True, kw_only=True, tag_field="kind", tag="urdf"):
    """A fixed-base robot from a URDF file (relative: from the scenario file's folder)."""

    urdf: str


class ExampleRobot(_PinocchioRobot, frozen=True, kw_only=True, tag_field="kind", tag="example"):
    """A robot shipped by example-robot-data, by name (e.g. ``"panda"``)."""

    example: str


MUJOCO_INTEGRATORS = ("model", "RK4", "Euler", "implicit", "implicitfast")
MUJOCO_DISABLE = ("contact", "limit", "damping", "frictionloss", "spring")


class MujocoRobot(_PinocchioRobot, frozen=True, kw_only=True, tag_field="kind", tag="mujoco"):
    """A plant simulated by MuJoCo (``docs/robots.md``, "MuJoCo as the plant").

    At most one of ``mjcf``, ``urdf`` and ``example`` names the model; none: the paper's
    two-link arm (``robots/data/two_link.xml``, Table 1). The controller's nominal model is
    Pinocchio on the matching URDF (``urdf``, ``example``, ``nominal_urdf``, the paper's
    arm), else MuJoCo's ``mj_inverse`` on a copy of the model with the nominal masses. The
    fields inherited from the URDF robots (``lock_joints`` … ``g``) mean the same here.
    """

    mjcf: str = ""  # MJCF file (relative: from the scenario file's folder)
    urdf: str = ""  # URDF file that MuJoCo compiles (and Pinocchio loads as the nominal)
    example: str = ""  # example-robot-data robot by name (its URDF), e.g. "panda"
    nominal_urdf: str = ""  # with mjcf: the same robot as URDF, for a Pinocchio nominal
    integrator: Literal[MUJOCO_INTEGRATORS] = "model"  # "model": the file's own
    disable: tuple[Literal[MUJOCO_DISABLE], ...] = ()  # model features to switch off
    # [m/s²] the world's gravity (x, y, z), replacing the model's; unset: an MJCF's own
    # <option gravity>, and (0, 0, -g) for a URDF, an example robot or the paper's arm
    gravity: tuple[float, float, float] | None = None


RobotConfig = TwoLinkRobot | UrdfRobot | ExampleRobot | MujocoRobot

# --------------------------------------------------------------------------- other sections


class ControllerConfig(_Table, frozen=True):
    """The control law by name and its gains (the paper's by default, ``docs/model.md §3``).

    In a file the section is flat (``name = "smc"``, ``alpha = 6.0``, …); see
    :data:`CONTROLLER_FILE`.
    """

    name: str = "stismc"  # one of robosmc.control.LAW_NAMES
    gains: Gains = msgspec.field(default_factory=lambda: gains_class("stismc")())


def _law_table(law: str) -> type:
    """The file form of ``[controller]`` for one law: its gains, tagged by ``name``."""
    defaults = gains_class(law)()
    fields = [(g, GainValue, getattr(defaults, g)) for g in defaults.names()]
    return msgspec.defstruct(
        f"{law}_controller", fields, bases=(_Table,), kw_only=True, tag_field="name", tag=law
    )


LAW_TABLES: dict[str, type] = {law: _law_table(law) for law in LAW_NAMES}
CONTROLLER_FILE = functools.reduce(operator.or_, LAW_TABLES.values())  # tagged by "name"


class ReferenceConfig(_Table, frozen=True):
    """The desired trajectory (``docs/model.md §2``, eq. 19 by default)."""

    kind: Literal[tuple(REFERENCE_KINDS)] = "exponential"  # "exponential" or "sinusoid"
    offset: tuple[float, ...] = (1.25, 1.25)  # [rad] constant part, size n
    terms: Terms = msgspec.field(default_factory=lambda: _to_tuple(paper_reference().terms))


class DisturbanceConfig(_Table, frozen=True):
    """External torque, a sum of sinusoids per joint (``docs/model.md §2``, eq. 18)."""

    terms: Terms = msgspec.field(default_factory=lambda: _to_tuple(paper_disturbance_terms()))
    amplitude_scale: float = 1.0  # [-] multiplies every amplitude
    frequency_scale: float = 1.0  # [-] multiplies every angular frequency


class NoiseConfig(_Table, frozen=True):
    """Zero-mean Gaussian measurement noise on q and dq (off by default)."""

    q_std: float = 0.0  # [rad] standard deviation on measured q
    dq_std: float = 0.0  # [rad/s] standard deviation on measured dq
    seed: int = 0  # seed of numpy.random.default_rng


# --------------------------------------------------------------------------- hardware
# The non-idealities of real hardware (docs/model.md §7, docs/hardware.md), each off by
# default. A per-joint field takes one value per joint or one number for every joint.

MAX_DELAY = 8  # [control samples] the longest measurement or actuation delay
DQ_ESTIMATORS = ("exact", "difference", "filtered", "levant")  # sensing.dq_estimator
PerJoint = float | tuple[float, ...]


class FrictionConfig(_Table, frozen=True):
    """Joint friction of the plant, unknown to the controller (docs/model.md §7).

    tau_f = b dq + (f_c + (f_s - f_c) exp(-(dq / v_s)^2)) tanh(dq / v_eps) per joint, every
    coefficient (b, f_c, f_s) times ``scale``.
    """

    scale: float = 1.0  # [-] multiplies viscous, coulomb and breakaway (0: no friction)
    viscous: PerJoint = 0.0  # [N m s/rad] b >= 0
    coulomb: PerJoint = 0.0  # [N m] f_c >= 0
    breakaway: PerJoint | None = None  # [N m] f_s >= f_c (None: = coulomb, no Stribeck peak)
    stribeck_velocity: PerJoint = 0.1  # [rad/s] v_s > 0
    smoothing_velocity: PerJoint = 1e-3  # [rad/s] v_eps > 0, width of the tanh at dq = 0


class SensingConfig(_Table, frozen=True):
    """What the controller measures (docs/model.md §7): q + noise -> encoder -> delay -> dq.

    The order is fixed: the plant's q plus the Gaussian noise of ``[noise]``, quantized by
    the encoder, delayed, then differentiated by ``dq_estimator``.
    """

    encoder_counts: int | tuple[int, ...] = 0  # [counts/rev] per joint (0: ideal, no rounding)
    delay: int = 0  # [control samples] the controller at t_k sees the measurement of t_{k-d}
    dq_estimator: Literal[DQ_ESTIMATORS] = "exact"  # "exact", "difference", "filtered", "levant"
    dq_cutoff: float = 50.0  # [Hz] cutoff of the "filtered" estimator's low-pass
    # [rad/s³] "levant": a bound L on |d³q/dt³|. The paper's run reaches 1.5e3 under the
    # proposed law; with an L below that the differentiator loses q and the loop with it,
    # and a larger one amplifies quantization (docs/hardware.md, "Choosing a dq estimator").
    levant_lipschitz: float = 1e4


class ActuationConfig(_Table, frozen=True):
    """What becomes of the commanded torque (docs/model.md §7), in this order: transport
    delay, motor lag, rate limit, then the saturation ``sim.tau_max``."""

    delay: int = 0  # [control samples] the torque applied at t_k is the one computed at t_{k-d}
    motor_tc: float | None = None  # [s] time constant T_m of the motor's first-order lag
    rate_limit: PerJoint | None = None  # [N m/s] bound on |dtau/dt| per joint (None: none)


class InitialConfig(_Table, frozen=True):
    """Initial state of the plant (the paper's figures: q0 = (1.0, 1.5), dq0 = 0)."""

    q0: tuple[float, ...] = (1.0, 1.5)  # [rad]
    dq0: tuple[float, ...] = (0.0, 0.0)  # [rad/s]


class SimConfig(_Table, frozen=True):
    """Sampled-data simulation settings (``docs/model.md §4``)."""

    t_final: float = 20.0  # [s] horizon T
    dt: float = 1e-4  # [s] plant step; N = round(T / dt)
    control_every: int = 1  # control period = control_every * dt
    tau_max: tuple[float, ...] | None = None  # [N m] per-joint torque limit (clip)
    tau_filter_tc: float | None = None  # [s] the former name of actuation.motor_tc
    state_bound: float = 1e4  # |q|, |dq| beyond this stop the run as diverged
    chatter_cutoff: float = DEFAULT_CHATTER_CUTOFF  # [Hz] f_h of the chatter_hf metric

    @property
    def n_steps(self) -> int:
        return round(self.t_final / self.dt)


class Scenario(_Table, frozen=True):
    """One closed-loop run, complete; validated on construction (:func:`validate`)."""

    name: str = "paper-stismc"  # every default is the paper's: its proposed-law run
    robot: RobotConfig = TwoLinkRobot()
    controller: ControllerConfig = msgspec.field(default_factory=ControllerConfig)
    reference: ReferenceConfig = msgspec.field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = msgspec.field(default_factory=DisturbanceConfig)
    noise: NoiseConfig = msgspec.field(default_factory=NoiseConfig)
    friction: FrictionConfig = msgspec.field(default_factory=FrictionConfig)
    sensing: SensingConfig = msgspec.field(default_factory=SensingConfig)
    actuation: ActuationConfig = msgspec.field(default_factory=ActuationConfig)
    initial: InitialConfig = msgspec.field(default_factory=InitialConfig)
    sim: SimConfig = msgspec.field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        """A plain nested dict (TOML/JSON-ready) that :func:`scenario_from_dict` reads back."""
        return scenario_to_dict(self)

    def replace(self, **overrides: Any) -> Scenario:
        """A copy with dotted-path overrides, e.g. ``replace(**{"robot.m2": 1.8})``."""
        return with_overrides(self, overrides)


# The type of each section in a file (the controller's is flat: name and gains).
SECTIONS: dict[str, Any] = {
    "robot": RobotConfig,
    "controller": CONTROLLER_FILE,
    "reference": ReferenceConfig,
    "disturbance": DisturbanceConfig,
    "noise": NoiseConfig,
    "friction": FrictionConfig,
    "sensing": SensingConfig,
    "actuation": ActuationConfig,
    "initial": InitialConfig,
    "sim": SimConfig,
}
# Tags a file may leave out: the robot's kind and the law's name.
DEFAULT_TAGS = {"robot": ("kind", "two_link"), "controller": ("name", "stismc")}

ScenarioFile = msgspec.defstruct(
    "ScenarioFile",
    [("name", str, "scenario")]
    + [(key, typ, msgspec.field(default=None)) for key, typ in SECTIONS.items()],
    bases=(_Table,),
)
ScenarioFile.__doc__ = "A scenario file as it is written: every section optional."


def _rebuild_controller_types() -> None:
    """The file form of ``[controller]`` (and of a scenario file) again, from the registry
    of laws: called after every registration, so a plugin law is a ``name`` of the
    section, its gains the section's keys (docs/laws.md)."""
    global LAW_TABLES, CONTROLLER_FILE, ScenarioFile
    LAW_TABLES = {  # a plugin's afresh: registered again, its gains may have changed
        law: LAW_TABLES[law] if record.paper else _law_table(law) for law, record in LAWS.items()
    }
    CONTROLLER_FILE = functools.reduce(operator.or_, LAW_TABLES.values())
    SECTIONS["controller"] = CONTROLLER_FILE
    doc = ScenarioFile.__doc__
    ScenarioFile = msgspec.defstruct(
        "ScenarioFile",
        [("name", str, "scenario")]
        + [(key, typ, msgspec.field(default=None)) for key, typ in SECTIONS.items()],
        bases=(_Table,),
    )
    ScenarioFile.__doc__ = doc


on_register(_rebuild_controller_types)


def section_fields(section: Any) -> tuple[str, ...]:
    """The field names of a section Struct (a robot's ``kind`` first)."""
    tag = ("kind",) if isinstance(section, _Robot) else ()
    return tag + section.__struct_fields__


def field_type(s: Scenario, path: str) -> Any:
    """The annotated type of the field at dotted ``path`` of ``s`` (None if there is none)."""
    section, _, key = path.partition(".")
    if section == "controller":
        return GainValue if key in s.controller.gains.names() else None
    value = getattr(s, section, None)
    if not isinstance(value, _Table) or key not in value.__struct_fields__:
        return None
    return next(f.type for f in msgspec.structs.fields(value) if f.name == key)


def field_paths(s: Scenario) -> list[str]:
    """Every dotted path of ``s`` but the controller's (its robot's kind decides its fields)."""
    return [
        f"{key}.{name}"
        for key in SECTIONS
        if key != "controller"
        for name in section_fields(getattr(s, key))
    ]


JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"  # msgspec's prefixItems


def scenario_json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (what ``robosmc schema scenario`` prints).

    It accepts every file ``robosmc run`` reads, ``[compare.<law>]`` gain tables included
    (:func:`load_run_file`), and the scenarios robosmc writes (``scenario.toml``,
    ``tuned.toml``, a study's ``samples/<row>.toml``). Types, names and tags only: the
    domain rules of :func:`validate` (masses > 0, sizes against the robot) are the loader's.
    """
    law_names()  # the plugins' laws in the schema
    schema = json_schema(
        ScenarioFile,
        DEFAULT_TAGS.values(),
        title="robosmc scenario file",
        description="A scenario TOML file of robosmc (robosmc run); every section optional.",
    )
    defs = schema["$defs"]
    compare = {}
    for law, table in LAW_TABLES.items():  # [compare.<law>]: the law's gains, no tag
        gains = json.loads(json.dumps(defs[table.__name__]))
        gains["title"] = f"{law}_gains"
        del gains["properties"]["name"]
        gains["required"] = [k for k in gains.get("required", ()) if k != "name"]
        if not gains["required"]:
            del gains["required"]
        defs[gains["title"]] = gains
        compare[law] = {"$ref": f"#/$defs/{gains['title']}"}
    defs[ScenarioFile.__name__]["properties"]["compare"] = {
        "description": "[compare.<law>]: run the scenario under each law with these gains",
        "type": "object",
        "properties": compare,
        "additionalProperties": False,
        "minProperties": 1,
    }
    return schema


def json_schema(
    typ: Any,
    optional_tags: Iterable[tuple[str, str]] = (),
    *,
    title: str | None = None,
    description: str | None = None,
) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``typ``; tags in ``optional_tags`` may be omitted.

    ``optional_tags`` holds (field, tag) pairs: the union member tagged ``tag`` alone may
    leave out ``field``, as the loader fills it in (:data:`DEFAULT_TAGS`).
    """
    schema = msgspec.json.schema(typ)
    for prop in schema["$defs"][typ.__name__]["properties"].values():
        if "default" in prop and prop["default"] is None:  # an omitted section
            del prop["default"]
    for field_name, tag in optional_tags:
        for definition in schema.get("$defs", {}).values():
            prop = definition.get("properties", {}).get(field_name, {})
            if prop.get("enum") == [tag] and field_name in definition.get("required", ()):
                definition["required"].remove(field_name)
    head: dict[str, Any] = {"$schema": JSON_SCHEMA_DIALECT}
    head |= {"title": title} if title else {}
    head |= {"description": description} if description else {}
    return head | schema


# --------------------------------------------------------------------------- validation


def _check_finite(path: str, value: Any) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        if arr.ndim == 0:
            raise ConfigError(path, f"must be finite, got {float(arr)}")
        index = [int(i) for i in np.argwhere(~np.isfinite(arr))[0]]  # one line, not the array
        raise ConfigError(path, f"must be finite, got {float(arr[tuple(index)])} at {index}")


def _positive(path: str, value: float, strict: bool = True) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(path, f"must be finite, got {value!r}")
    if (value <= 0.0) if strict else (value < 0.0):
        raise ConfigError(path, f"must be {'>' if strict else '>='} 0, got {value!r}")


def _whole(path: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(path, f"must be an integer >= {low}, got {value!r}")


def _shape(path: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            path, f"must be a numeric array of shape {_fmt(shape)}, got {value!r}"
        ) from None
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        if arr.size == 0 and len(shape) == 3 and arr.ndim < 3:
            return arr.reshape(shape[0] or 0, 0, 3)
        raise ConfigError(path, f"must have shape {_fmt(shape)}, got {arr.shape}")
    _check_finite(path, arr)
    return arr


def _fmt(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("K" if s is None else str(s) for s in shape) + ")"


def validate(s: Scenario) -> None:
    """Check every domain rule of a scenario; raise :class:`ConfigError` naming the field.

    The types, the choices (``robot.model``, ``reference.kind`` …) and the keys are the
    schema's; these are the rules beyond types.
    """
    check_name("name", s.name)
    n = validate_robot(s.robot)

    c = s.controller
    if c.name not in law_names():
        raise ConfigError("controller.name", choice_message(c.name, law_names()))
    if type(c.gains) is not gains_class(c.name):
        raise ConfigError(
            "controller", f"gains of type {type(c.gains).__name__} do not belong to {c.name!r}"
        )
    check_law(law_record(c.name))  # a plugin's law compiles and gives finite values (LawError)
    if any(isinstance(v, tuple) for v in c.gains.as_dict().values()):  # scalars fit any n
        try:
            c.gains.to_array(n)
        except ValueError as exc:
            raise ConfigError("controller", str(exc)) from None

    _shape("reference.offset", s.reference.offset, (n,))
    _shape("reference.terms", s.reference.terms, (n, None, 3))

    d = s.disturbance
    _shape("disturbance.terms", d.terms, (n, None, 3))
    _positive("disturbance.amplitude_scale", d.amplitude_scale, strict=False)
    _positive("disturbance.frequency_scale", d.frequency_scale, strict=False)

    _positive("noise.q_std", s.noise.q_std, strict=False)
    _positive("noise.dq_std", s.noise.dq_std, strict=False)
    _whole("noise.seed", s.noise.seed, 0)
    check_int("noise.seed", s.noise.seed, 0)

    _shape("initial.q0", s.initial.q0, (n,))
    _shape("initial.dq0", s.initial.dq0, (n,))

    sim = s.sim
    _positive("sim.dt", sim.dt)
    _positive("sim.t_final", sim.t_final)
    if sim.t_final < sim.dt:
        raise ConfigError("sim.t_final", f"must be at least one step dt = {sim.dt}")
    default = SimConfig()
    check_steps(sim.t_final, sim.dt, default.t_final, default.dt)
    _whole("sim.control_every", sim.control_every, 1)
    check_int("sim.control_every", sim.control_every, 1, max(sim.n_steps, 1))  # <= the run
    if sim.tau_max is not None:
        arr = _shape("sim.tau_max", sim.tau_max, (n,))
        if np.any(arr <= 0.0):
            raise ConfigError("sim.tau_max", f"must be > 0, got {sim.tau_max!r}")
    if sim.tau_filter_tc is not None:
        _positive("sim.tau_filter_tc", sim.tau_filter_tc)
    _positive("sim.state_bound", sim.state_bound)
    _positive("sim.chatter_cutoff", sim.chatter_cutoff)
    if sim.chatter_cutoff >= 0.5 / sim.dt:
        raise ConfigError(
            "sim.chatter_cutoff",
            f"must be below the Nyquist frequency 1 / (2 dt) = {0.5 / sim.dt:g} Hz",
        )
    validate_hardware(s, n)


def per_joint(value: Any, n: int) -> np.ndarray:
    """A per-joint field as an array (n,): one number broadcasts to every joint."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


def _per_joint(path: str, value: Any, n: int, low: float, strict: bool = False) -> np.ndarray:
    arr = _shape(path, value, () if np.ndim(value) == 0 else (n,))
    if np.any(arr <= low) if strict else np.any(arr < low):
        raise ConfigError(path, f"must be {'>' if strict else '>='} {low:g}, got {value!r}")
    return per_joint(arr, n)


def _delay(path: str, value: Any) -> None:
    _whole(path, value, 0)
    if value > MAX_DELAY:
        raise ConfigError(path, f"must be at most {MAX_DELAY} control samples, got {value!r}")


def validate_hardware(s: Scenario, n: int) -> None:
    """The rules of ``[friction]``, ``[sensing]`` and ``[actuation]`` (docs/model.md §7)."""
    f = s.friction
    _positive("friction.scale", f.scale, strict=False)
    _per_joint("friction.viscous", f.viscous, n, 0.0)
    coulomb = _per_joint("friction.coulomb", f.coulomb, n, 0.0)
    if f.breakaway is not None:
        breakaway = _per_joint("friction.breakaway", f.breakaway, n, 0.0)
        if np.any(breakaway < coulomb):
            raise ConfigError(
                "friction.breakaway", f"must be >= coulomb = {f.coulomb!r}, got {f.breakaway!r}"
            )
    _per_joint("friction.stribeck_velocity", f.stribeck_velocity, n, 0.0, strict=True)
    _per_joint("friction.smoothing_velocity", f.smoothing_velocity, n, 0.0, strict=True)

    m = s.sensing
    counts = m.encoder_counts
    if isinstance(counts, bool) or not all(
        isinstance(c, int) and not isinstance(c, bool) for c in np.ravel(counts).tolist()
    ):
        raise ConfigError("sensing.encoder_counts", f"must be integers, got {counts!r}")
    _per_joint("sensing.encoder_counts", counts, n, 0.0)
    if max(np.ravel(counts).tolist(), default=0) > MAX_INT:
        raise ConfigError("sensing.encoder_counts", f"must be at most 2**63 - 1, got {counts!r}")
    _delay("sensing.delay", m.delay)
    if m.dq_estimator not in DQ_ESTIMATORS:
        raise ConfigError("sensing.dq_estimator", choice_message(m.dq_estimator, DQ_ESTIMATORS))
    _positive("sensing.dq_cutoff", m.dq_cutoff)
    nyquist = 0.5 / (s.sim.dt * s.sim.control_every)
    if m.dq_estimator == "filtered" and m.dq_cutoff > nyquist:
        raise ConfigError(
            "sensing.dq_cutoff",
            f"must be at most the Nyquist frequency of the control rate, {nyquist:g} Hz,"
            f" got {m.dq_cutoff!r}",
        )
    _positive("sensing.levant_lipschitz", m.levant_lipschitz)

    a = s.actuation
    _delay("actuation.delay", a.delay)
    if a.motor_tc is not None:
        _positive("actuation.motor_tc", a.motor_tc)
        if s.sim.tau_filter_tc is not None:
            raise ConfigError(
                "sim.tau_filter_tc", "is the former name of actuation.motor_tc: set only one"
            )
    if a.rate_limit is not None:
        _per_joint("actuation.rate_limit", a.rate_limit, n, 0.0, strict=True)


def validate_robot(r: RobotConfig) -> int:
    """Check the robot section; return its degrees of freedom (loads a URDF robot)."""
    if not isinstance(r, _Robot):
        raise ConfigError("robot", f"must be a robot section, got {r!r}")
    _positive("robot.g", r.g, strict=False)
    if isinstance(r, TwoLinkRobot):
        for name in ("l1", "l2", "m1", "m2", "m1_nominal", "m2_nominal"):
            _positive(f"robot.{name}", getattr(r, name))
        for name in ("J1", "J2"):
            _positive(f"robot.{name}", getattr(r, name), strict=False)
        return robot_dof(r)
    if isinstance(r, MujocoRobot):
        given = [f for f in ("mjcf", "urdf", "example") if getattr(r, f)]
        if len(given) > 1:
            raise ConfigError(f"robot.{given[1]}", f"give at most one of {', '.join(given)}")
        if r.nominal_urdf and not r.mjcf:
            raise ConfigError("robot.nominal_urdf", "goes with robot.mjcf only")
        if r.gravity is not None:
            _shape("robot.gravity", r.gravity, (3,))
    else:
        source = "urdf" if isinstance(r, UrdfRobot) else "example"
        if not getattr(r, source):
            raise ConfigError(f"robot.{source}", f"is required for kind = {r.kind!r}")
    _positive("robot.mass_scale_nominal", r.mass_scale_nominal)
    _positive("robot.perturbation_low", r.perturbation_low)
    _positive("robot.perturbation_high", r.perturbation_high)
    if r.perturbation_low > r.perturbation_high:
        raise ConfigError(
            "robot.perturbation_low",
            f"must be <= perturbation_high = {r.perturbation_high}, got {r.perturbation_low}",
        )
    _whole("robot.perturbation_seed", r.perturbation_seed, 0)
    check_int("robot.perturbation_seed", r.perturbation_seed, 0)
    check_name("robot.example", getattr(r, "example", ""))
    for key in ("mjcf", "urdf", "nominal_urdf"):
        if getattr(r, key, ""):
            check_urdf_path(getattr(r, key), f"robot.{key}")
    for i, joint in enumerate(r.lock_joints):
        check_name(f"robot.lock_joints[{i}]", joint, "a joint name")
    n = robot_dof(r)  # a missing or malformed URDF fails here, naming the field
    if r.armature:
        arr = _shape("robot.armature", r.armature, (n,))
        if np.any(arr < 0.0):
            raise ConfigError("robot.armature", f"must be >= 0, got {r.armature!r}")
    return n


# --------------------------------------------------------------------------- schema errors

_MSGSPEC_ERROR = re.compile(r"(?P<what>.*?)(?: - at `\$(?P<where>[^`]*)`)?", re.S)
_TYPE_NAMES = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "array": "an array",
    "object": "a table",
}
_MISSING = object()


def _path_keys(where: str) -> list[str | int]:
    """``".a.b[0]"`` -> ``["a", "b", 0]``; the path stops at a table's value (``[...]``)."""
    where = where.split("[...]", 1)[0]
    return [int(i) if i else k for k, i in re.findall(r"\.([^.\[]+)|\[(\d+)\]", where)]


def _dotted(prefix: str, keys: Iterable[str | int]) -> str:
    out = prefix
    for k in keys:
        if isinstance(k, str) and not (k and k.isprintable()):  # "", a newline: quoted
            k = json.dumps(k, ensure_ascii=False)
        out = f"{out}[{k}]" if isinstance(k, int) else (f"{out}.{k}" if out else k)
    return out


def _lookup(data: Any, keys: Iterable[str | int]) -> Any:
    for k in keys:
        try:
            data = data[k]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return data


def _resolve(info: Any, value: Any) -> Any:
    """The member of a union that ``value`` is decoded as (by tag, or the Struct/array)."""
    if not isinstance(info, msgspec.inspect.UnionType):
        return info
    structs = [t for t in info.types if isinstance(t, msgspec.inspect.StructType)]
    if structs and isinstance(value, Mapping):
        tag_field = structs[0].tag_field
        tagged = [t for t in structs if tag_field and t.tag == value.get(tag_field)]
        return (tagged or structs)[0]
    arrays = [t for t in info.types if hasattr(t, "item_type")]
    if arrays and isinstance(value, list | tuple):
        return arrays[0]
    literals = [t for t in info.types if isinstance(t, msgspec.inspect.LiteralType)]
    if literals and isinstance(value, str):
        return literals[0]
    return info


def _schema_error(
    exc: msgspec.ValidationError, data: Any, typ: Any, prefix: str = ""
) -> ConfigError:
    """Our one-line :class:`ConfigError` for a msgspec error on converting ``data`` to ``typ``.

    ``prefix`` is the dotted path of ``data`` in the file (``"compare.smc"``).
    """
    m = _MSGSPEC_ERROR.fullmatch(str(exc))
    what, keys = m["what"], _path_keys(m["where"] or "")
    info, node = msgspec.inspect.type_info(typ), data
    choices: tuple[str, ...] = ()
    for k in keys:  # walk the schema along the path, to the field that failed
        union, info, node = info, _resolve(info, node), _lookup(node, [k])
        if isinstance(info, msgspec.inspect.StructType) and k == info.tag_field:
            choices = tuple(str(t.tag) for t in getattr(union, "types", (info,)))
            info = None
        elif isinstance(info, msgspec.inspect.StructType):
            info = next((f.type for f in info.fields if f.name == k), None)
        else:
            info = getattr(info, "item_type", None)
    info = _resolve(info, node)
    path = _dotted(prefix, keys)
    got = "" if node is _MISSING else f", got {node!r}"
    if key := re.fullmatch(r"Object contains unknown field `(.*)`", what, re.S):
        valid = _struct_keys(info)
        hint = did_you_mean(key[1], valid) or f" (valid: {', '.join(valid)})"
        return ConfigError(_dotted(path, [key[1]]), f"unknown key{hint}")
    if key := re.fullmatch(r"Object missing required field `(.*)`", what, re.S):
        tag = getattr(info, "tag", None)
        where = f" for {info.tag_field} = {tag!r}" if tag else ""
        return ConfigError(_dotted(path, [key[1]]), f"is required{where}")
    if bad := re.fullmatch(r"Invalid (?:enum )?value (.*)", what):
        if isinstance(info, msgspec.inspect.LiteralType):
            choices = tuple(str(v) for v in info.values)
        value = node if node is not _MISSING else bad[1]
        return ConfigError(path, choice_message(value, choices))
    if want := re.fullmatch(r"Expected `([^`]*)`, got `[^`]*`", what):
        names = [_TYPE_NAMES.get(t, t) for t in want[1].split(" | ") if t != "null"]
        return ConfigError(path, f"must be {' or '.join(names)}{got}")
    what = what.replace("`", "")
    value = "" if node is _MISSING else f" (value {node!r})"
    return ConfigError(path, f"{what[:1].lower()}{what[1:]}{value}")


def _struct_keys(info: Any) -> list[str]:
    if not isinstance(info, msgspec.inspect.StructType):
        return []
    tag = [info.tag_field] if info.tag_field else []
    return tag + [f.name for f in info.fields]


def convert(data: Any, typ: Any, prefix: str = "") -> Any:
    """``msgspec.convert(data, typ)``; a bad value is a :class:`ConfigError` at ``prefix``."""
    try:
        return msgspec.convert(data, typ)
    except msgspec.ValidationError as exc:
        raise _schema_error(exc, data, typ, prefix) from None


# --------------------------------------------------------------------------- dict <-> Struct


def _with_tags(data: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` with the tags a file may omit set to their defaults (a shallow copy)."""
    out = dict(data)
    for key, (tag_field, default) in DEFAULT_TAGS.items():
        table = out.get(key)
        if isinstance(table, Mapping) and tag_field not in table:
            out[key] = {tag_field: default, **table}
    return out


def _controller(table: Any, where: str = "controller") -> ControllerConfig:
    """A :class:`ControllerConfig` of a parsed law table (tagged by ``name``)."""
    fields = msgspec.structs.asdict(table)
    law = table.__struct_config__.tag
    try:
        gains = gains_class(law)(**fields)
    except ValueError as exc:
        msg = str(exc)
        bad = next((k for k in fields if f"'{k}'" in msg), None)
        raise ConfigError(f"{where}.{bad}" if bad else where, msg) from None
    return ControllerConfig(name=law, gains=gains)


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build a :class:`Scenario` from a nested dict (as TOML parses it)."""
    if not isinstance(data, Mapping):
        raise ConfigError("", "a scenario must be a table")
    check_data(data)
    law_names()  # the plugins' laws, registered before the file is read
    f = convert(_with_tags(data), ScenarioFile)
    sections = {k: getattr(f, k) for k in SECTIONS if getattr(f, k) is not None}
    if "controller" in sections:
        sections["controller"] = _controller(sections["controller"])
    return Scenario(name=f.name, **sections)


def _lists(value: Any) -> Any:
    return [_lists(v) for v in value] if isinstance(value, tuple | list) else value


def _section_dict(s: Scenario, key: str) -> dict[str, Any]:
    section = getattr(s, key)
    if key == "controller":
        table = {"name": section.name, **section.gains.as_dict()}
    else:
        table = msgspec.to_builtins(section)
    return {k: _lists(v) for k, v in table.items() if v is not None}


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The inverse of :func:`scenario_from_dict` (tuples become lists, None is dropped)."""
    return {"name": s.name, **{key: _section_dict(s, key) for key in SECTIONS}}


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or invalid file is a :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", f"{what} file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("", f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError("", f"{path}: not a UTF-8 text file") from None
    except RecursionError:  # tables or arrays nested thousands deep
        raise ConfigError("", f"{path}: tables and arrays nested too deep to parse") from None
    check_data(data)
    return data


def _read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    data = read_toml(path)
    robot = data.get("robot")
    for key in ("urdf", "mjcf", "nominal_urdf"):
        if isinstance(robot, dict) and isinstance(robot.get(key), str) and robot[key]:
            try:
                file = check_urdf_path(robot[key], f"robot.{key}").expanduser()
                if not file.is_absolute():
                    robot[key] = str((path.parent / file).resolve())
            except (OSError, RuntimeError) as exc:  # ~nobody/, a loop of links
                raise ConfigError(f"robot.{key}", f"{robot[key]!r}: {exc}") from None
    return data


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file (a relative ``robot.urdf`` is taken from its folder).

    Raises
    ------
    ConfigError
        For a missing file, TOML that does not parse, or any invalid field.
    """
    return scenario_from_dict(_read_toml(path))


class RunFile(msgspec.Struct, frozen=True):
    """What ``robosmc run`` reads: a scenario and, optionally, laws to compare on it."""

    scenario: Scenario
    compare: dict[str, Gains] | None = None  # law name -> gains, from [compare.<law>]


def load_run_file(path: str | Path) -> RunFile:
    """Read a scenario file that may also hold ``[compare.<law>]`` gain tables.

    Each ``[compare.<law>]`` table runs the same scenario under that law with those gains
    (e.g. the four laws on one robot, ``examples/panda.toml``).
    """
    data = _read_toml(path)
    table = data.pop("compare", None)
    scenario = scenario_from_dict(data)
    if table is None:
        return RunFile(scenario)
    if not isinstance(table, Mapping) or not table:
        raise ConfigError("compare", "must hold one or more [compare.<law>] gain tables")
    compare: dict[str, Gains] = {}
    for law, gains in table.items():
        where = f"compare.{law}"
        if law not in law_names():
            raise ConfigError(where, choice_message(law, law_names()))
        if not isinstance(gains, Mapping):
            raise ConfigError(where, f"must be a table of gains, got {gains!r}")
        if "name" in gains:
            raise ConfigError(f"{where}.name", "the law is the table's name")
        cfg = _controller(convert(dict(gains), LAW_TABLES[law], where), where)
        compare[law] = cfg.gains
        with_controller(scenario, law, cfg.gains)  # validates the gains' sizes
    return RunFile(scenario, compare)


def with_controller(s: Scenario, name: str, gains: Gains) -> Scenario:
    """A copy of ``s`` run by law ``name`` with ``gains`` (validated)."""
    return msgspec.structs.replace(s, controller=ControllerConfig(name=name, gains=gains))


def _plain(value: Any) -> Any:
    """``value`` with numpy arrays and scalars (inside lists and tuples too) as Python's."""
    if isinstance(value, np.ndarray):
        value = value.astype(float).tolist() if value.dtype == np.longdouble else value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):  # longdouble too, whose item() stays a numpy scalar
        return float(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def with_overrides(s: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A copy of ``s`` with fields replaced by dotted path, e.g. ``{"robot.m2": 1.8}``.

    ``"controller.name"`` switches the law (its gains reset to the new law's defaults unless
    overridden in the same call); so does ``"robot.kind"`` for the robot's fields.
    """
    tables: dict[str, dict[str, Any]] = {}
    changes: dict[str, Any] = {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(
            "overrides",
            f"must be a mapping of dotted paths to values, got {type(overrides).__name__}",
        )
    for path, value in overrides.items():
        if not isinstance(path, str):
            raise ConfigError("overrides", f"a key must be a dotted path, got {path!r}")
        value = _plain(value)
        check_data({path: value})
        section, _, key = path.partition(".")
        if path == "name":
            changes["name"] = convert(_plain(value), str, "name")
            continue
        if section not in SECTIONS or not key or "." in key:
            raise ConfigError(path, "not a parameter path (expected 'section.field')")
        if section not in tables:  # a new law or robot kind starts from its defaults
            tag = DEFAULT_TAGS.get(section, ("",))[0]
            switch = overrides.get(f"{section}.{tag}", getattr(getattr(s, section), tag, None))
            new = bool(tag) and switch != getattr(getattr(s, section), tag)
            tables[section] = {} if new else _section_dict(s, section)
        tables[section][key] = _plain(value)
    for section, table in tables.items():
        value = convert(_with_tags({section: table})[section], SECTIONS[section], section)
        changes[section] = _controller(value) if section == "controller" else value
    return msgspec.structs.replace(s, **changes)


def dump_toml(data: Mapping[str, Any]) -> str:
    """Write a scenario dict (nested tables of scalars and arrays) as TOML text (tomli-w).

    What it writes parses back to an equal dict; a value TOML cannot hold (a control
    character other than tab, newline or carriage return in a string) is refused.
    """
    return tomli_w.dumps(data)

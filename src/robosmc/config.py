"""Scenarios: TOML files mapped onto frozen, validated dataclasses.

A :class:`Scenario` says everything one closed-loop run needs: the robot (true and nominal),
the controller and its gains, the reference, the disturbance, the sensor noise, the initial
state and the simulation settings. Every field has a unit and a default (the paper's); bad
input fails at load time with a :class:`~robosmc.errors.ConfigError` that names the field by
its dotted path and, for an unknown key, suggests the closest valid one.

Dotted paths (``"robot.m2"``, ``"controller.k1"``, ``"initial.q0"``) address fields for
overrides (:func:`with_overrides`), sweeps and studies.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robosmc.control.gains import Gains
from robosmc.control.laws import LAW_NAMES, gains_class
from robosmc.disturbances import paper_disturbance_terms
from robosmc.errors import ConfigError
from robosmc.references import REFERENCE_KINDS, paper_reference
from robosmc.robots.two_link import VARIANTS

ROBOT_KINDS = ("two_link", "urdf", "example")


def _paper_ref_terms() -> tuple:
    return _to_tuple(paper_reference().terms)


def _to_tuple(a) -> Any:
    if isinstance(a, np.ndarray | list | tuple):
        return tuple(_to_tuple(x) for x in a)
    return float(a)


@dataclass(frozen=True)
class RobotConfig:
    """The robot: the true plant and the controller's nominal model.

    ``kind = "two_link"`` is the paper's arm (SPEC §1, Table 1), described by the fields
    ``model`` … ``m2_nominal``. ``kind = "urdf"`` (a file) or ``"example"`` (a robot of
    example-robot-data) is any fixed-base robot through Pinocchio (``docs/robots.md``),
    described by the fields ``urdf`` … ``perturbation_seed``; its nominal model is derived
    from the true one. ``g`` is used by every kind.
    """

    kind: str = "two_link"  # "two_link" (the paper's arm), "urdf" or "example"
    model: str = "physical"  # two_link: "physical" or "paper_literal" (eq. 17 as printed)
    l1: float = 1.0  # [m] two_link: length of link 1, Table 1
    l2: float = 0.85  # [m] two_link: length of link 2, Table 1
    m1: float = 0.5  # [kg] two_link: true mass of link 1, Table 1
    m2: float = 1.5  # [kg] two_link: true mass of link 2, Table 1
    J1: float = 5.0  # [kg m²] two_link: motor 1 inertia, Table 1
    J2: float = 5.0  # [kg m²] two_link: motor 2 inertia, Table 1
    g: float = 9.8  # [m/s²] gravity (Table 1); URDF robots: along -z of the world
    m1_nominal: float = 0.4  # [kg] two_link: estimated mass of link 1 (m̂1), Table 1
    m2_nominal: float = 1.2  # [kg] two_link: estimated mass of link 2 (m̂2), Table 1
    urdf: str = ""  # urdf: path of the URDF file (relative: from the scenario file's folder)
    example: str = ""  # example: a robot of example-robot-data, e.g. "panda"
    lock_joints: tuple[str, ...] = ()  # urdf/example: joints held fixed at 0 (fingers)
    armature: tuple[float, ...] = ()  # [kg m²] urdf/example: rotor inertia per joint
    nominal: str = "scale"  # urdf/example: "scale", "random" (seeded factors) or "same"
    mass_scale_nominal: float = 0.8  # [-] nominal = "scale": every mass and inertia × this
    perturbation_low: float = 0.8  # [-] nominal = "random": lowest factor
    perturbation_high: float = 1.2  # [-] nominal = "random": highest factor
    perturbation_seed: int = 0  # nominal = "random": seed of the factors

    @property
    def n(self) -> int:
        """Degrees of freedom (loads a URDF robot once to count its joints)."""
        if self.kind == "two_link":
            return 2
        from robosmc.robots.build import load_true_robot

        return load_true_robot(self).n


TWO_LINK_FIELDS = ("model", "l1", "l2", "m1", "m2", "J1", "J2", "m1_nominal", "m2_nominal")
URDF_FIELDS = (
    "urdf",
    "example",
    "lock_joints",
    "armature",
    "nominal",
    "mass_scale_nominal",
    "perturbation_low",
    "perturbation_high",
    "perturbation_seed",
)
NOMINAL_KINDS = ("scale", "random", "same")


def robot_fields(kind: str) -> tuple[str, ...]:
    """The fields of :class:`RobotConfig` that describe a robot of ``kind``."""
    return ("kind", *(TWO_LINK_FIELDS if kind == "two_link" else URDF_FIELDS), "g")


@dataclass(frozen=True)
class ControllerConfig:
    """The control law by name and its gains (the paper's by default)."""

    name: str = "stismc"  # one of robosmc.control.LAW_NAMES
    gains: Gains = field(default_factory=lambda: gains_class("stismc")())


@dataclass(frozen=True)
class ReferenceConfig:
    """The desired trajectory (SPEC §2, eq. 19 by default); see robosmc.references."""

    kind: str = "exponential"  # "exponential" or "sinusoid"
    offset: tuple[float, ...] = (1.25, 1.25)  # [rad] constant part, size n
    terms: tuple = field(default_factory=_paper_ref_terms)  # (n, K, 3) table


@dataclass(frozen=True)
class DisturbanceConfig:
    """External torque, a sum of sinusoids per joint (SPEC §2, eq. 18 by default)."""

    terms: tuple = field(default_factory=lambda: _to_tuple(paper_disturbance_terms()))
    amplitude_scale: float = 1.0  # [-] multiplies every amplitude
    frequency_scale: float = 1.0  # [-] multiplies every angular frequency


@dataclass(frozen=True)
class NoiseConfig:
    """Zero-mean Gaussian measurement noise on q and dq (off by default)."""

    q_std: float = 0.0  # [rad] standard deviation on measured q
    dq_std: float = 0.0  # [rad/s] standard deviation on measured dq
    seed: int = 0  # seed of numpy.random.default_rng


@dataclass(frozen=True)
class InitialConfig:
    """Initial state of the plant (the paper's figures: q0 = (1.0, 1.5), dq0 = 0)."""

    q0: tuple[float, ...] = (1.0, 1.5)  # [rad]
    dq0: tuple[float, ...] = (0.0, 0.0)  # [rad/s]


@dataclass(frozen=True)
class SimConfig:
    """Sampled-data simulation settings (SPEC §4)."""

    t_final: float = 20.0  # [s] horizon T
    dt: float = 1e-4  # [s] plant step; N = round(T / dt)
    control_every: int = 1  # control period = control_every * dt
    tau_max: tuple[float, ...] | None = None  # [N m] per-joint torque limit (clip)
    tau_filter_tc: float | None = None  # [s] time constant of a low-pass on tau
    state_bound: float = 1e4  # |q|, |dq| beyond this stop the run as diverged

    @property
    def n_steps(self) -> int:
        return round(self.t_final / self.dt)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run, complete."""

    name: str = "scenario"
    robot: RobotConfig = field(default_factory=RobotConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        """A plain nested dict (TOML/JSON-ready) that :func:`scenario_from_dict` reads back."""
        return scenario_to_dict(self)

    def replace(self, **overrides: Any) -> Scenario:
        """A copy with dotted-path overrides, e.g. ``replace(**{"robot.m2": 1.8})``."""
        return with_overrides(self, overrides)


SECTIONS: dict[str, type] = {
    "robot": RobotConfig,
    "controller": ControllerConfig,
    "reference": ReferenceConfig,
    "disturbance": DisturbanceConfig,
    "noise": NoiseConfig,
    "initial": InitialConfig,
    "sim": SimConfig,
}


# --------------------------------------------------------------------------- validation


def _check_finite(path: str, value: Any) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(path, f"must be finite, got {value!r}")


def _positive(path: str, value: float, strict: bool = True) -> None:
    _check_finite(path, value)
    if (value <= 0.0) if strict else (value < 0.0):
        raise ConfigError(path, f"must be {'>' if strict else '>='} 0, got {value!r}")


def _shape(path: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(path, f"must be a numeric array of shape {_fmt(shape)}") from None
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
    """Check every domain rule of a scenario; raise :class:`ConfigError` naming the field."""
    n = validate_robot(s.robot)

    c = s.controller
    if c.name not in LAW_NAMES:
        raise ConfigError("controller.name", _choice_message(c.name, LAW_NAMES))
    if type(c.gains) is not gains_class(c.name):
        raise ConfigError(
            "controller", f"gains of type {type(c.gains).__name__} do not belong to {c.name!r}"
        )
    try:
        c.gains.to_array(n)
    except ValueError as exc:
        raise ConfigError("controller", str(exc)) from None

    ref = s.reference
    if ref.kind not in REFERENCE_KINDS:
        raise ConfigError("reference.kind", _choice_message(ref.kind, tuple(REFERENCE_KINDS)))
    _shape("reference.offset", ref.offset, (n,))
    _shape("reference.terms", ref.terms, (n, None, 3))

    d = s.disturbance
    _shape("disturbance.terms", d.terms, (n, None, 3))
    _positive("disturbance.amplitude_scale", d.amplitude_scale, strict=False)
    _positive("disturbance.frequency_scale", d.frequency_scale, strict=False)

    _positive("noise.q_std", s.noise.q_std, strict=False)
    _positive("noise.dq_std", s.noise.dq_std, strict=False)
    if not isinstance(s.noise.seed, int) or s.noise.seed < 0:
        raise ConfigError("noise.seed", f"must be an integer >= 0, got {s.noise.seed!r}")

    _shape("initial.q0", s.initial.q0, (n,))
    _shape("initial.dq0", s.initial.dq0, (n,))

    sim = s.sim
    _positive("sim.dt", sim.dt)
    _positive("sim.t_final", sim.t_final)
    if sim.t_final < sim.dt:
        raise ConfigError("sim.t_final", f"must be at least one step dt = {sim.dt}")
    if not isinstance(sim.control_every, int) or sim.control_every < 1:
        raise ConfigError(
            "sim.control_every", f"must be a whole number >= 1, got {sim.control_every!r}"
        )
    if sim.tau_max is not None:
        arr = _shape("sim.tau_max", sim.tau_max, (n,))
        if np.any(arr <= 0.0):
            raise ConfigError("sim.tau_max", f"must be > 0, got {sim.tau_max!r}")
    if sim.tau_filter_tc is not None:
        _positive("sim.tau_filter_tc", sim.tau_filter_tc)
    _positive("sim.state_bound", sim.state_bound)


def validate_robot(r: RobotConfig) -> int:
    """Check the robot section; return its degrees of freedom."""
    if r.kind not in ROBOT_KINDS:
        raise ConfigError("robot.kind", _choice_message(r.kind, ROBOT_KINDS))
    _positive("robot.g", r.g, strict=False)
    if r.kind == "two_link":
        if r.model not in VARIANTS:
            raise ConfigError("robot.model", _choice_message(r.model, VARIANTS))
        for name in ("l1", "l2", "m1", "m2", "m1_nominal", "m2_nominal"):
            _positive(f"robot.{name}", getattr(r, name))
        for name in ("J1", "J2"):
            _positive(f"robot.{name}", getattr(r, name), strict=False)
        return 2
    source, other = ("urdf", "example") if r.kind == "urdf" else ("example", "urdf")
    if not getattr(r, source):
        raise ConfigError(f"robot.{source}", f"is required for kind = {r.kind!r}")
    if getattr(r, other):
        raise ConfigError(f"robot.{other}", f"does not go with kind = {r.kind!r}")
    if r.nominal not in NOMINAL_KINDS:
        raise ConfigError("robot.nominal", _choice_message(r.nominal, NOMINAL_KINDS))
    _positive("robot.mass_scale_nominal", r.mass_scale_nominal)
    _positive("robot.perturbation_low", r.perturbation_low)
    _positive("robot.perturbation_high", r.perturbation_high)
    if r.perturbation_low > r.perturbation_high:
        raise ConfigError(
            "robot.perturbation_low",
            f"must be <= perturbation_high = {r.perturbation_high}, got {r.perturbation_low}",
        )
    if not isinstance(r.perturbation_seed, int) or r.perturbation_seed < 0:
        raise ConfigError(
            "robot.perturbation_seed", f"must be an integer >= 0, got {r.perturbation_seed!r}"
        )
    n = r.n  # loads the robot: a missing or malformed URDF fails here, naming the field
    if r.armature:
        arr = _shape("robot.armature", r.armature, (n,))
        if np.any(arr < 0.0):
            raise ConfigError("robot.armature", f"must be >= 0, got {r.armature!r}")
    return n


def _choice_message(value: Any, choices: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(str(value), choices, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown value {value!r}, expected one of {', '.join(choices)}{hint}"


# --------------------------------------------------------------------------- dict <-> dataclass


def _unknown_key(path: str, key: str, valid: list[str]) -> ConfigError:
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    where = f"{path}.{key}" if path else key
    return ConfigError(where, f"unknown key{hint} (valid: {', '.join(valid)})")


def _coerce(path: str, value: Any, annotation: str) -> Any:
    """Coerce a TOML value to the field's annotated type, or raise ConfigError."""
    optional = "None" in annotation
    if value is None:
        if optional:
            return None
        raise ConfigError(path, "is required")
    base = annotation.replace(" | None", "")
    if base == "str":
        if not isinstance(value, str):
            raise ConfigError(path, f"must be a string, got {value!r}")
        return value
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"must be an integer, got {value!r}")
        return value
    if base == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(path, f"must be finite, got {value!r}")
        return float(value)
    if base == "tuple[str, ...]":
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(path, f"must be a list of strings, got {value!r}")
        return tuple(value)
    if base.startswith("tuple"):
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, list | tuple):
            raise ConfigError(path, f"must be an array, got {value!r}")
        try:
            return _to_tuple(np.asarray(value, dtype=float).tolist())
        except (TypeError, ValueError):
            raise ConfigError(
                path, f"must be a numeric array (not ragged), got {value!r}"
            ) from None
    raise AssertionError(f"unhandled annotation {annotation}")  # pragma: no cover


def _section_from_dict(cls: type, data: Any, path: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(path, f"must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            raise _unknown_key(path, key, list(fields))
        kwargs[key] = _coerce(f"{path}.{key}", value, str(fields[key].type))
    return cls(**kwargs)


def _controller_from_dict(data: Any) -> ControllerConfig:
    if not isinstance(data, Mapping):
        raise ConfigError("controller", f"must be a table, got {data!r}")
    data = dict(data)
    name = data.pop("name", "stismc")
    if not isinstance(name, str) or name not in LAW_NAMES:
        raise ConfigError("controller.name", _choice_message(name, LAW_NAMES))
    cls = gains_class(name)
    valid = list(cls.names())
    kwargs = {}
    for key, value in data.items():
        if key not in valid:
            raise _unknown_key("controller", key, ["name", *valid])
        path = f"controller.{key}"
        if isinstance(value, list):
            kwargs[key] = _coerce(path, value, "tuple")
        else:
            kwargs[key] = _coerce(path, value, "float")
    try:
        gains = cls(**kwargs)
    except ValueError as exc:
        msg = str(exc)
        bad = next((k for k in valid if f"'{k}'" in msg), None)
        raise ConfigError(f"controller.{bad}" if bad else "controller", msg) from None
    return ControllerConfig(name=name, gains=gains)


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build a :class:`Scenario` from a nested dict (as TOML parses it)."""
    if not isinstance(data, Mapping):
        raise ConfigError("", "a scenario must be a table")
    valid = ["name", *SECTIONS]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in valid:
            raise _unknown_key("", key, valid)
        if key == "name":
            kwargs["name"] = _coerce("name", value, "str")
        elif key == "controller":
            kwargs["controller"] = _controller_from_dict(value)
        else:
            kwargs[key] = _section_from_dict(SECTIONS[key], value, key)
    return Scenario(**kwargs)


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The inverse of :func:`scenario_from_dict` (tuples become lists, None is dropped)."""

    def plain(x: Any) -> Any:
        if isinstance(x, tuple):
            return [plain(v) for v in x]
        return x

    out: dict[str, Any] = {"name": s.name}
    for key in SECTIONS:
        section = getattr(s, key)
        if key == "controller":
            table = {"name": section.name}
            table.update({k: plain(v) for k, v in section.gains.as_dict().items()})
        elif key == "robot":
            table = {f: plain(getattr(section, f)) for f in robot_fields(section.kind)}
        else:
            table = {
                f.name: plain(getattr(section, f.name))
                for f in dataclasses.fields(section)
                if getattr(section, f.name) is not None
            }
        out[key] = table
    return out


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or invalid file is a :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", f"{what} file not found: {path}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("", f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError("", f"{path}: not a UTF-8 text file") from None


def _read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    data = read_toml(path)
    robot = data.get("robot")
    if isinstance(robot, dict) and isinstance(robot.get("urdf"), str) and robot["urdf"]:
        urdf = Path(robot["urdf"]).expanduser()
        if not urdf.is_absolute():
            robot["urdf"] = str((path.parent / urdf).resolve())
    return data


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file (a relative ``robot.urdf`` is taken from its folder).

    Raises
    ------
    ConfigError
        For a missing file, TOML that does not parse, or any invalid field.
    """
    return scenario_from_dict(_read_toml(path))


@dataclass(frozen=True)
class RunFile:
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
        if not isinstance(gains, Mapping):
            raise ConfigError(f"compare.{law}", f"must be a table of gains, got {gains!r}")
        if "name" in gains:
            raise ConfigError(f"compare.{law}.name", "the law is the table's name")
        try:
            cfg = _controller_from_dict({"name": law, **dict(gains)})
        except ConfigError as exc:
            field_name = exc.field.replace("controller", f"compare.{law}", 1)
            raise ConfigError(field_name, str(exc).split(": ", 1)[-1]) from None
        compare[law] = cfg.gains
        with_controller(scenario, law, cfg.gains)  # validates the gains' sizes
    return RunFile(scenario, compare)


def with_controller(s: Scenario, name: str, gains: Gains) -> Scenario:
    """A copy of ``s`` run by law ``name`` with ``gains`` (validated)."""
    return dataclasses.replace(s, controller=ControllerConfig(name=name, gains=gains))


def with_overrides(s: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A copy of ``s`` with fields replaced by dotted path, e.g. ``{"robot.m2": 1.8}``.

    ``"controller.name"`` switches the law (its gains reset to the new law's defaults unless
    overridden in the same call).
    """
    data = scenario_to_dict(s)
    if "controller.name" in overrides and overrides["controller.name"] != s.controller.name:
        data["controller"] = {"name": overrides["controller.name"]}
    for path, value in overrides.items():
        parts = path.split(".")
        if len(parts) != 2 or parts[0] not in SECTIONS:
            if parts == ["name"]:
                data["name"] = value
                continue
            raise ConfigError(path, "not a parameter path (expected 'section.field')")
        section, key = parts
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        data[section][key] = value
    return scenario_from_dict(data)


def dump_toml(data: Mapping[str, Any]) -> str:
    """Write a scenario dict (nested tables of scalars and arrays) as TOML text."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return (
                repr(v)
                if math.isfinite(v)
                else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
            )
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} as TOML")

    def table(prefix: str, d: Mapping[str, Any]) -> list[str]:
        out = [f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, Mapping)]
        for k, v in d.items():
            if isinstance(v, Mapping):
                name = f"{prefix}.{k}" if prefix else k
                out += ["", f"[{name}]", *table(name, v)]
        return out

    return "\n".join(table("", data)) + "\n"

"""Closed-loop runs of Pinocchio robots: the one sampled-data loop, at Pinocchio's speed.

Two backends run :func:`robosmc.sim.loop.advance` with URDF robots
(:class:`~robosmc.robots.pinocchio_robot.PinocchioRobot`):

* ``backend="python"``: ``advance`` itself, as plain Python, the robots passed as objects
  whose ``*_into`` methods call ``rnea`` / ``aba`` (the readable path; slow, since the loop
  indexes arrays element by element in the interpreter);
* ``backend="fast"`` (default): the *same source*, compiled by numba as a generator. The
  compiled loop runs everything — reference, law, torque filter and limits, RK4 stages,
  metrics, records — and stops at each of the two doors of DESIGN.md: it writes the door's
  inputs into three buffers and yields which door it needs (``rnea`` of the nominal model or
  ``aba`` of the true one). The Python driver calls Pinocchio with those buffers; the result
  lands in Pinocchio's own ``data.tau`` / ``data.ddq``, which the compiled loop reads through
  views when it resumes. Per step that is one ``rnea`` and four ``aba`` calls, five resumes
  of the generator (≈ 0.05 µs each) and nothing else in the interpreter.

The generator is derived mechanically from ``advance``'s source (:func:`door_source`): each
statement ``robot_inverse_dynamics(robot, q, dq, ddq, out)`` or
``robot_forward_dynamics(robot, q, dq, tau, out)`` becomes "load the inputs; ``yield`` the
door; copy the result into ``out``", and ``return status, k`` becomes a write into an
``outcome`` buffer. Nothing of the loop is typed twice, so a change to the loop reaches both
backends, and ``tests/test_pinocchio.py`` holds them together to 1e-12. The derived source is
written once per loop version to a cache folder (``$ROBOSMC_CACHE_DIR``, default
``~/.cache/robosmc``) so that numba can cache its compiled code between processes.

Prototype scenario support (until :mod:`robosmc.config` knows URDF robots):
:class:`PinocchioRobotConfig` and :func:`robot_scenario` build a :class:`Scenario` for an
n-joint URDF robot; :func:`simulate_robot` runs it.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import hashlib
import importlib.util
import inspect
import math
import os
import sys
import textwrap
import time
import tomllib
import types
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from robosmc import config as _config
from robosmc._jit import jitable
from robosmc.config import RobotConfig, Scenario
from robosmc.control.laws import HAS_ESTIMATE, HAS_SLIDING_VARIABLE, law_id
from robosmc.errors import ConfigError, SimulationDiverged
from robosmc.metrics import ACC_WIDTH, N_METRICS, first_scored_index, metrics_finalize
from robosmc.metrics import table_to_dict
from robosmc.references import REFERENCE_KINDS
from robosmc.rng import rng_state
from robosmc.robots.base import Array
from robosmc.sim import loop as _loop
from robosmc.sim.result import SimResult
from robosmc.sim.simulate import (
    EMPTY_DIST_TABLE,
    EMPTY_TABLE,
    KernelInputs,
    LoopOutput,
    run_loop,
)

PinocchioBackend = Literal["fast", "python"]

# What the compiled loop asks for at a door (the value it yields).
DOOR_RNEA_NOM, DOOR_ABA_TRUE, DOOR_RNEA_TRUE, DOOR_ABA_NOM = 0, 1, 2, 3
_DOOR_CODES = {
    ("robot_inverse_dynamics", "robot_nom"): DOOR_RNEA_NOM,
    ("robot_forward_dynamics", "robot_true"): DOOR_ABA_TRUE,
    ("robot_inverse_dynamics", "robot_true"): DOOR_RNEA_TRUE,
    ("robot_forward_dynamics", "robot_nom"): DOOR_ABA_NOM,
}
# Where Pinocchio leaves each door's result: views of data.tau / data.ddq.
_DOOR_RESULTS = {
    DOOR_RNEA_NOM: "door_nom_tau",
    DOOR_ABA_TRUE: "door_true_ddq",
    DOOR_RNEA_TRUE: "door_true_tau",
    DOOR_ABA_NOM: "door_nom_ddq",
}
DOOR_ARGS = (
    "door_q",
    "door_v",
    "door_u",
    "door_nom_tau",
    "door_nom_ddq",
    "door_true_tau",
    "door_true_ddq",
    "outcome",
)
GENERATED_NAME = "advance_doors"


@jitable
def door_load(q, v, u, door_q, door_v, door_u):
    """Copy a door's inputs (size n each) into the buffers the driver hands to Pinocchio."""
    for i in range(q.shape[0]):
        door_q[i] = q[i]
        door_v[i] = v[i]
        door_u[i] = u[i]


@jitable
def door_take(result, out):
    """Copy a door's result (a view of Pinocchio's data, size n) into the loop's ``out``."""
    for i in range(out.shape[0]):
        out[i] = result[i]


# --------------------------------------------------------------------------- derivation


class _DoorsToYields(ast.NodeTransformer):
    """Rewrite ``advance``: dynamics calls become yields, ``return a, b`` an outcome write."""

    def __init__(self) -> None:
        self.doors = 0

    def visit_Expr(self, node: ast.Expr) -> Any:
        call = node.value
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)):
            return node
        door = call.func.id
        if door not in ("robot_inverse_dynamics", "robot_forward_dynamics"):
            return node
        if len(call.args) != 5 or call.keywords or not isinstance(call.args[0], ast.Name):
            raise RuntimeError(f"cannot derive the door loop: unexpected {ast.unparse(node)}")
        robot, x, y, u, out = (ast.unparse(a) for a in call.args)
        code = _DOOR_CODES[(door, robot)]
        self.doors += 1
        text = (
            f"door_load({x}, {y}, {u}, door_q, door_v, door_u)\n"
            f"yield {code}\n"
            f"door_take({_DOOR_RESULTS[code]}, {out})\n"
        )
        return ast.parse(text).body

    def visit_Return(self, node: ast.Return) -> Any:
        value = node.value
        if not (isinstance(value, ast.Tuple) and len(value.elts) == 2):
            raise RuntimeError(f"cannot derive the door loop: unexpected {ast.unparse(node)}")
        status, k = (ast.unparse(e) for e in value.elts)
        return ast.parse(f"outcome[0] = {status}\noutcome[1] = {k}\nreturn").body


def door_source(func: Any = None) -> str:
    """The source of the door-yielding generator derived from ``func`` (default: the loop).

    Raises
    ------
    RuntimeError
        If the loop calls a door in a form the derivation does not know, or calls a door
        through any other name, so that no dynamics call can slip through unconverted.
    """
    func = func if func is not None else _loop.advance
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    fn = tree.body[0]
    if not isinstance(fn, ast.FunctionDef):  # pragma: no cover
        raise RuntimeError("the loop must be a plain function")
    transformer = _DoorsToYields()
    fn = transformer.visit(fn)
    fn.name = GENERATED_NAME
    fn.decorator_list = []
    fn.args.args += [ast.arg(arg=a) for a in DOOR_ARGS]
    left = {
        n.id
        for n in ast.walk(fn)
        if isinstance(n, ast.Name) and n.id.startswith("robot_") and n.id.endswith("dynamics")
    }
    if left or transformer.doors == 0:
        raise RuntimeError(f"cannot derive the door loop: dynamics calls left: {left}")
    ast.fix_missing_locations(fn)

    module = sys.modules[func.__module__]
    local = {a.arg for a in fn.args.args} | {
        n.id for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
    }
    used = sorted(
        {n.id for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        - local
        - {"door_load", "door_take"}
    )
    header = [
        f'"""Derived by robosmc.sim.pinocchio_sim from {func.__module__}.{func.__name__};'
        ' do not edit."""',
        "",
    ]
    names = []
    for name in used:
        if not hasattr(module, name):  # a builtin (range, abs, ...)
            continue
        value = getattr(module, name)
        if isinstance(value, types.ModuleType):
            header.append(f"import {value.__name__} as {name}")
        else:
            names.append(name)
    if names:
        header.append(f"from {func.__module__} import {', '.join(names)}")
    header.append("from robosmc.sim.pinocchio_sim import door_load, door_take")
    return "\n".join(header) + "\n\n\n" + ast.unparse(fn) + "\n"


def _cache_dir() -> Path:
    env = os.environ.get("ROBOSMC_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "robosmc"


_GENERATOR: Any = None


def door_loop() -> Any:
    """The compiled door-yielding loop (derived, written and compiled on first use)."""
    global _GENERATOR
    if _GENERATOR is not None:
        return _GENERATOR
    import numba

    source = door_source()
    digest = hashlib.sha1(source.encode()).hexdigest()[:16]
    module_name = f"_robosmc_doors_{digest}"
    path = None
    for folder in (_cache_dir(), Path(os.path.realpath(os.environ.get("TMPDIR", "/tmp")))):
        candidate = folder / f"{module_name}.py"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if not candidate.is_file() or candidate.read_text() != source:
                tmp = candidate.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(source)
                os.replace(tmp, candidate)
            path = candidate
            break
        except OSError:
            continue
    if path is not None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
        func = getattr(module, GENERATED_NAME)
        _GENERATOR = numba.njit(cache=True, nogil=True)(func)
    else:  # pragma: no cover - no writable folder: compile without a cache
        namespace: dict[str, Any] = {}
        exec(compile(source, f"<{module_name}>", "exec"), namespace)
        _GENERATOR = numba.njit(nogil=True)(namespace[GENERATED_NAME])
    return _GENERATOR


# --------------------------------------------------------------------------- drivers


@dataclass
class DoorTimings:
    """Where the time of one fast run went (filled when ``timings=`` is given)."""

    loop_s: float = 0.0  # [s] the whole loop, Pinocchio calls included
    pinocchio_s: float = 0.0  # [s] inside the rnea / aba calls (perf_counter around each)
    n_rnea: int = 0
    n_aba: int = 0

    @property
    def ratio(self) -> float:
        """Whole loop over Pinocchio calls (1 = no overhead at all)."""
        return self.loop_s / self.pinocchio_s if self.pinocchio_s > 0 else math.inf


def _check_robots(inp: KernelInputs, robot_true: Any, robot_nom: Any) -> None:
    for name, robot in (("robot_true", robot_true), ("robot_nom", robot_nom)):
        if not hasattr(robot, "dynamics_views"):
            raise TypeError(f"{name} must be a PinocchioRobot, got {type(robot).__name__}")
        if robot.n != inp.n:
            raise ValueError(f"{name} has n = {robot.n} joints, the scenario has {inp.n}")


def run_loop_doors(
    inp: KernelInputs,
    robot_true: Any,
    robot_nom: Any,
    *,
    record_every: int = 1,
    timings: DoorTimings | None = None,
) -> LoopOutput:
    """Run the loop over a whole horizon with Pinocchio robots, compiled (``fast``).

    Parameters
    ----------
    inp : KernelInputs
        The packed run (its ``robot_true`` / ``robot_nom`` fields are ignored).
    robot_true, robot_nom : PinocchioRobot
        The plant (``aba``) and the controller's model (``rnea``); n joints each. They may
        be the same object.
    record_every : int
        Keep every ``record_every``-th sample (0: keep none, metrics only).
    timings : DoorTimings, optional
        If given, filled with the loop's wall time and the time inside Pinocchio calls.

    Returns
    -------
    LoopOutput
        As :func:`robosmc.sim.simulate.run_loop`.
    """
    import pinocchio as pin

    _check_robots(inp, robot_true, robot_nom)
    n, n_steps = inp.n, inp.n_steps
    n_rec = 0 if record_every == 0 else n_steps // record_every + 1
    rec = np.empty((_loop.N_RECORDED, n_rec, n))
    acc = np.zeros((n, ACC_WIDTH))
    work, aux, z = _loop.new_workspace(n)
    door_q, door_v, door_u = np.zeros(n), np.zeros(n), np.zeros(n)
    outcome = np.zeros(2, dtype=np.int64)
    m_true, d_true, true_tau, true_ddq = robot_true.dynamics_views()
    m_nom, d_nom, nom_tau, nom_ddq = robot_nom.dynamics_views()
    head = inp.head_args()
    gen = door_loop()(
        0,
        0,
        *head[2:],
        rng_state(inp.seed),
        *inp.tail_args(),
        0,
        n_steps + 1,
        EMPTY_TABLE,
        EMPTY_DIST_TABLE,
        max(record_every, 1),
        rec,
        acc,
        work,
        aux,
        z,
        door_q,
        door_v,
        door_u,
        nom_tau,
        nom_ddq,
        true_tau,
        true_ddq,
        outcome,
    )
    rnea, aba = pin.rnea, pin.aba
    if timings is None:
        for door in gen:
            if door == DOOR_ABA_TRUE:
                aba(m_true, d_true, door_q, door_v, door_u)
            elif door == DOOR_RNEA_NOM:
                rnea(m_nom, d_nom, door_q, door_v, door_u)
            elif door == DOOR_RNEA_TRUE:
                rnea(m_true, d_true, door_q, door_v, door_u)
            else:
                aba(m_nom, d_nom, door_q, door_v, door_u)
    else:
        perf = time.perf_counter
        t_pin = 0.0
        n_rnea = n_aba = 0
        tic = perf()
        for door in gen:
            t0 = perf()
            if door == DOOR_ABA_TRUE:
                aba(m_true, d_true, door_q, door_v, door_u)
                t_pin += perf() - t0
                n_aba += 1
            elif door == DOOR_RNEA_NOM:
                rnea(m_nom, d_nom, door_q, door_v, door_u)
                t_pin += perf() - t0
                n_rnea += 1
            elif door == DOOR_RNEA_TRUE:
                rnea(m_true, d_true, door_q, door_v, door_u)
                t_pin += perf() - t0
                n_rnea += 1
            else:
                aba(m_nom, d_nom, door_q, door_v, door_u)
                t_pin += perf() - t0
                n_aba += 1
        timings.loop_s += perf() - tic
        timings.pinocchio_s += t_pin
        timings.n_rnea += n_rnea
        timings.n_aba += n_aba
    return LoopOutput(int(outcome[0]), int(outcome[1]), rec, acc, work)


def robot_kernel_inputs(scenario: Scenario, n: int) -> KernelInputs:
    """Pack ``scenario`` for an n-joint robot (robots left as placeholders ``0``).

    The same packing as :func:`robosmc.sim.simulate.kernel_inputs`, with ``n`` given
    instead of taken from the two-link arm.
    """
    sim = scenario.sim
    dist = np.array(scenario.disturbance.terms, dtype=float).reshape(n, -1, 3)
    dist[:, :, 0] *= scenario.disturbance.amplitude_scale
    dist[:, :, 1] *= scenario.disturbance.frequency_scale
    ref = scenario.reference
    tau_max = np.full(n, np.inf) if sim.tau_max is None else np.array(sim.tau_max, dtype=float)
    t_control = sim.dt * sim.control_every
    alpha = 0.0 if sim.tau_filter_tc is None else math.exp(-t_control / sim.tau_filter_tc)
    return KernelInputs(
        robot_true=0,  # type: ignore[arg-type]
        robot_nom=0,  # type: ignore[arg-type]
        law=law_id(scenario.controller.name),
        P=scenario.controller.gains.to_array(n),
        ref_kind=REFERENCE_KINDS[ref.kind],
        ref_offset=np.array(ref.offset, dtype=float),
        ref_terms=np.array(ref.terms, dtype=float).reshape(n, -1, 3),
        dist_terms=np.ascontiguousarray(dist),
        q0=np.array(scenario.initial.q0, dtype=float),
        dq0=np.array(scenario.initial.dq0, dtype=float),
        dt=float(sim.dt),
        n_steps=int(sim.n_steps),
        control_every=int(sim.control_every),
        noise_std=np.array([scenario.noise.q_std, scenario.noise.dq_std], dtype=float),
        seed=int(scenario.noise.seed),
        tau_max=tau_max,
        filter_alpha=alpha,
        bound=float(sim.state_bound),
        first_scored=first_scored_index(sim.dt),
    )


def result_from_loop(scenario: Scenario, inp: KernelInputs, out: LoopOutput) -> SimResult:
    """The :class:`SimResult` of a finished loop, or :class:`SimulationDiverged`."""
    name = scenario.controller.name
    if out.status != _loop.STATUS_OK:
        reason = _loop.STATUS_REASONS[out.status]
        if out.status == _loop.STATUS_BOUND:
            reason += f" = {scenario.sim.state_bound:g}"
        raise SimulationDiverged(
            name, out.k_next * inp.dt, out.work[_loop.W_Q], out.work[_loop.W_DQ], reason
        )
    table = np.zeros((inp.n, N_METRICS))
    metrics_finalize(out.acc, inp.dt, table)
    q, dq, q_ref, dq_ref, ddq_ref, tau, w, s, d_hat, d = out.rec
    return SimResult(
        scenario=scenario,
        t=np.arange(inp.n_steps + 1) * inp.dt,
        q=q,
        dq=dq,
        q_ref=q_ref,
        dq_ref=dq_ref,
        ddq_ref=ddq_ref,
        tau=tau,
        w=w,
        s=s if HAS_SLIDING_VARIABLE[name] else None,
        d_hat=d_hat if HAS_ESTIMATE[name] else None,
        d=d,
        loop_metrics=table_to_dict(table, HAS_ESTIMATE[name]),
    )


def simulate_robot(
    scenario: Scenario,
    robot_true: Any = None,
    robot_nom: Any = None,
    *,
    backend: PinocchioBackend = "fast",
    timings: DoorTimings | None = None,
) -> SimResult:
    """Run ``scenario`` with Pinocchio robots and return its record.

    Parameters
    ----------
    scenario : Scenario
        Law, reference, disturbance, noise, initial state and timing, all of size n.
    robot_true, robot_nom : PinocchioRobot, optional
        The plant and the controller's model. Default: built from ``scenario.robot``, which
        must then be a :class:`PinocchioRobotConfig` (see :func:`build_pinocchio_robots`).
    backend : {"fast", "python"}
        ``"fast"``: the compiled loop, stopping at each Pinocchio call (default);
        ``"python"``: the same loop as plain Python (readable, ~50x slower).
    timings : DoorTimings, optional
        ``backend="fast"`` only: filled with the loop's and Pinocchio's time.

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationDiverged
        If the state becomes non-finite or leaves ``scenario.sim.state_bound``.
    """
    if robot_true is None or robot_nom is None:
        built_true, built_nom = build_pinocchio_robots(scenario.robot)
        robot_true = robot_true if robot_true is not None else built_true
        robot_nom = robot_nom if robot_nom is not None else built_nom
    inp = robot_kernel_inputs(scenario, robot_true.n)
    if backend == "fast":
        out = run_loop_doors(inp, robot_true, robot_nom, timings=timings)
    elif backend == "python":
        _check_robots(inp, robot_true, robot_nom)
        inp = dataclasses.replace(inp, robot_true=robot_true, robot_nom=robot_nom)
        out = run_loop(inp, backend="python")
    else:
        raise ValueError(f"backend must be 'fast' or 'python', got {backend!r}")
    return result_from_loop(scenario, inp, out)


# --------------------------------------------------------------------------- scenarios

NOMINAL_KINDS = ("scale", "random", "same")


@dataclass(frozen=True)
class PinocchioRobotConfig(RobotConfig):
    """A URDF robot and its nominal model (prototype of the ``[robot]`` section's fields).

    Exactly one of ``urdf`` and ``example`` names the robot. Inherited two-link fields are
    ignored except ``g``. ``kind`` stays ``"two_link"`` only because
    :data:`robosmc.config.ROBOT_KINDS` does not list URDF robots yet; the kind that matters
    is :attr:`source_kind`.
    """

    urdf: str = ""  # path of a URDF file
    example: str = ""  # a robot of example-robot-data, e.g. "panda"
    lock_joints: tuple[str, ...] = ()  # joints held fixed at 0 (e.g. the Panda's fingers)
    armature: tuple[float, ...] = ()  # [kg m²] rotor inertia per remaining joint; () = none
    g: float = 9.81  # [m/s²] gravity, along -z of the world frame
    nominal: str = "scale"  # "scale", "random" (seeded factors) or "same" (no uncertainty)
    mass_scale_nominal: float = 0.8  # [-] nominal = true, every body's mass and inertia × this
    perturbation_low: float = 0.8  # [-] nominal = "random": lowest factor
    perturbation_high: float = 1.2  # [-] nominal = "random": highest factor
    perturbation_seed: int = 0  # seed of the factors (nominal = "random")

    @property
    def source_kind(self) -> str:
        return "example" if self.example else "urdf"

    @property
    def n(self) -> int:
        return _true_robot(self).n


_ROBOT_CACHE: dict[tuple, Any] = {}


def _true_robot(cfg: PinocchioRobotConfig) -> Any:
    from robosmc.robots.pinocchio_robot import PinocchioRobot

    if bool(cfg.urdf) == bool(cfg.example):
        raise ConfigError("robot", "give exactly one of robot.urdf and robot.example")
    key = (cfg.urdf, cfg.example, cfg.lock_joints, cfg.armature, cfg.g)
    if key not in _ROBOT_CACHE:
        kwargs: dict[str, Any] = {
            "lock_joints": cfg.lock_joints,
            "gravity": (0.0, 0.0, -cfg.g),
            "armature": cfg.armature or None,
        }
        try:
            if cfg.example:
                robot = PinocchioRobot.from_example(cfg.example, **kwargs)
            else:
                robot = PinocchioRobot.from_urdf(cfg.urdf, **kwargs)
        except ConfigError as exc:
            raise ConfigError(f"robot.{exc.field}", str(exc).split(": ", 1)[-1]) from None
        _ROBOT_CACHE[key] = robot
    return _ROBOT_CACHE[key]


def build_pinocchio_robots(cfg: Any) -> tuple[Any, Any]:
    """The true plant and the controller's nominal model of a robot section.

    ``nominal = "scale"``: every body's mass and inertia × ``mass_scale_nominal``
    (:func:`~robosmc.robots.uncertainty.scale_inertia`); ``"random"``: one factor per body
    in ``[perturbation_low, perturbation_high]`` drawn with ``perturbation_seed``
    (:func:`~robosmc.robots.uncertainty.random_perturbation`); ``"same"``: no uncertainty.
    """
    from robosmc.robots.uncertainty import random_perturbation, scale_inertia

    if not isinstance(cfg, PinocchioRobotConfig):
        raise TypeError(f"not a URDF robot section: {type(cfg).__name__}")
    true = _true_robot(cfg)
    if cfg.nominal == "scale":
        nominal = scale_inertia(true, cfg.mass_scale_nominal)
    elif cfg.nominal == "random":
        nominal = random_perturbation(
            true, cfg.perturbation_low, cfg.perturbation_high, seed=cfg.perturbation_seed
        )
    else:
        nominal = true.__copy__()
    return true, nominal


def _validate_robot_section(cfg: PinocchioRobotConfig) -> int:
    if cfg.nominal not in NOMINAL_KINDS:
        raise ConfigError("robot.nominal", _config._choice_message(cfg.nominal, NOMINAL_KINDS))
    if not (math.isfinite(cfg.mass_scale_nominal) and cfg.mass_scale_nominal > 0.0):
        raise ConfigError("robot.mass_scale_nominal", f"must be > 0, got {cfg.mass_scale_nominal}")
    lo, hi = cfg.perturbation_low, cfg.perturbation_high
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
        raise ConfigError("robot.perturbation_low", f"need 0 < low <= high, got {lo}, {hi}")
    if not isinstance(cfg.perturbation_seed, int) or cfg.perturbation_seed < 0:
        raise ConfigError("robot.perturbation_seed", "must be an integer >= 0")
    if not (math.isfinite(cfg.g) and cfg.g >= 0.0):
        raise ConfigError("robot.g", f"must be finite and >= 0, got {cfg.g}")
    return cfg.n


def robot_scenario(robot: PinocchioRobotConfig, **sections: Any) -> Scenario:
    """A :class:`Scenario` for an n-joint URDF robot, validated for its n (prototype).

    :class:`Scenario` validates its sizes against the two-link arm; until the config knows
    URDF robots this builds it field by field and runs the same checks with the robot's n:
    every section shape, the gains and the timing.

    Parameters
    ----------
    robot : PinocchioRobotConfig
        The robot section.
    **sections
        ``name``, ``controller``, ``reference``, ``disturbance``, ``noise``, ``initial``,
        ``sim`` as in :class:`Scenario` (defaults: the paper's, which fit n = 2 only).
    """
    n = _validate_robot_section(robot)
    base = Scenario()
    values = {f.name: sections.get(f.name, getattr(base, f.name)) for f in dataclasses.fields(base)}
    unknown = set(sections) - set(values)
    if unknown:
        raise ConfigError(sorted(unknown)[0], "unknown scenario section")
    values["robot"] = robot
    scenario = object.__new__(Scenario)
    for key, value in values.items():
        object.__setattr__(scenario, key, value)
    _validate_with_n_copy(scenario, n)
    return scenario


class _RobotOfSize(RobotConfig):
    """A two-link section that reports another n, to reuse config.validate's checks."""

    _n: int = 2

    @property
    def n(self) -> int:
        return self._n


def _validate_with_n(scenario: Scenario, n: int) -> None:
    robot = _RobotOfSize()
    object.__setattr__(robot, "_n", n)
    object.__setattr__(scenario, "robot", robot)
    _config.validate(scenario)


def load_robot_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read a scenario TOML whose ``[robot]`` is a URDF robot (prototype).

    The ``[robot]`` table takes the fields of :class:`PinocchioRobotConfig`; a relative
    ``urdf`` path is taken from the file's folder. ``[compare]`` (optional) is read by
    :func:`robosmc.sim.pinocchio_sim.compare_controllers` callers, not here.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", f"scenario file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("", f"{path}: not valid TOML ({exc})") from None
    return robot_scenario_from_dict(data, base_dir=path.parent)


def robot_scenario_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None) -> Scenario:
    """:func:`load_robot_scenario` for an already parsed dict."""
    data = dict(data)
    robot_table = dict(data.pop("robot", {}))
    data.pop("compare", None)
    fields = {f.name: f for f in dataclasses.fields(PinocchioRobotConfig)}
    kwargs: dict[str, Any] = {}
    for key, value in robot_table.items():
        if key not in fields or key in ("model", "l1", "l2", "m1", "m2", "J1", "J2"):
            valid = [k for k in fields if k not in ("model", "l1", "l2", "m1", "m2", "J1", "J2")]
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"robot.{key}", f"unknown key{hint} (valid: {', '.join(valid)})")
        kwargs[key] = _coerce_robot_field(key, value)
    if kwargs.get("kind", "two_link") not in ("two_link", "urdf", "example"):
        raise ConfigError("robot.kind", "must be 'urdf' or 'example' for a URDF robot")
    kwargs.pop("kind", None)
    if kwargs.get("urdf") and base_dir is not None and not Path(kwargs["urdf"]).is_absolute():
        kwargs["urdf"] = str(base_dir / kwargs["urdf"])
    robot = PinocchioRobotConfig(**kwargs)
    sections: dict[str, Any] = {}
    for key, value in data.items():
        if key == "name":
            sections["name"] = _config._coerce("name", value, "str")
        elif key == "controller":
            sections["controller"] = _config._controller_from_dict(value)
        elif key in _config.SECTIONS and key != "robot":
            sections[key] = _config._section_from_dict(_config.SECTIONS[key], value, key)
        else:
            raise _config._unknown_key("", key, ["name", *_config.SECTIONS, "compare"])
    return robot_scenario(robot, **sections)


def _coerce_robot_field(key: str, value: Any) -> Any:
    path = f"robot.{key}"
    if key == "lock_joints":
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(path, f"must be a list of joint names, got {value!r}")
        return tuple(value)
    if key == "armature":
        return _config._coerce(path, value, "tuple[float, ...]")
    if key in ("kind", "urdf", "example", "nominal"):
        return _config._coerce(path, value, "str")
    if key == "perturbation_seed":
        return _config._coerce(path, value, "int")
    return _config._coerce(path, value, "float")


def compare_controllers(
    scenario: Scenario,
    gains: Mapping[str, Any],
    *,
    robots: tuple[Any, Any] | None = None,
    backend: PinocchioBackend = "fast",
) -> dict[str, SimResult]:
    """Run ``scenario`` under each law of ``gains`` (law name -> Gains); results by law."""
    true, nominal = robots if robots is not None else build_pinocchio_robots(scenario.robot)
    results = {}
    for name, g in gains.items():
        sc = _with_controller(scenario, name, g)
        results[name] = simulate_robot(sc, true, nominal, backend=backend)
    return results


def _with_controller(scenario: Scenario, name: str, gains: Any) -> Scenario:
    from robosmc.config import ControllerConfig

    out = object.__new__(Scenario)
    for f in dataclasses.fields(scenario):
        object.__setattr__(out, f.name, getattr(scenario, f.name))
    object.__setattr__(out, "controller", ControllerConfig(name=name, gains=gains))
    _validate_with_n_copy(out, scenario.robot.n)
    return out


def _validate_with_n_copy(scenario: Scenario, n: int) -> None:
    shim = object.__new__(Scenario)
    for f in dataclasses.fields(scenario):
        object.__setattr__(shim, f.name, getattr(scenario, f.name))
    _validate_with_n(shim, n)


__all__ = [
    "DoorTimings",
    "PinocchioRobotConfig",
    "build_pinocchio_robots",
    "compare_controllers",
    "door_loop",
    "door_source",
    "load_robot_scenario",
    "result_from_loop",
    "robot_kernel_inputs",
    "robot_scenario",
    "run_loop_doors",
    "simulate_robot",
]


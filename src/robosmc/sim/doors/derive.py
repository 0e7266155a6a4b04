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
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib.util
import inspect
import math
import os
import sys
import textwrap
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from robosmc._jit import jitable
from robosmc.config import Scenario
from robosmc.sim import loop as _loop
from robosmc.sim.result import SimResult
from robosmc.sim.simulate import (
    KernelInputs,
    LoopOutput,
    kernel_inputs,
    loop_args,
    result_from_loop,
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


class _InlineViews(ast.NodeTransformer):
    """Replace row-view aliases (``q = work[W_Q]``) by direct indexing (``work[W_Q, i]``).

    A numba generator saves every live array into its state at each ``yield``, reference
    counts included; with some fifty live views that costs about 0.5 µs per yield. Indexing
    the buffers directly leaves only the arguments live. Only aliases bound once, at the
    top level of the function, to ``arg[index]`` are inlined.
    """

    def __init__(self, aliases: dict[str, ast.Subscript]):
        self.aliases = aliases

    def visit_Subscript(self, node: ast.Subscript) -> Any:
        if isinstance(node.value, ast.Name) and node.value.id in self.aliases:
            base = self.aliases[node.value.id]
            inner = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            outer = base.slice.elts if isinstance(base.slice, ast.Tuple) else [base.slice]
            index = [self.visit(e) for e in inner]
            return ast.Subscript(
                value=base.value,
                slice=ast.Tuple(elts=[*outer, *index], ctx=ast.Load()),
                ctx=node.ctx,
            )
        self.generic_visit(node)
        return node

    def visit_Name(self, node: ast.Name) -> Any:
        if node.id in self.aliases and isinstance(node.ctx, ast.Load):
            base = self.aliases[node.id]
            return ast.Subscript(value=base.value, slice=base.slice, ctx=ast.Load())
        return node


def _inline_views(fn: ast.FunctionDef) -> None:
    args = {a.arg for a in fn.args.args}
    stores: dict[str, int] = {}
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            stores[node.id] = stores.get(node.id, 0) + 1
    aliases: dict[str, ast.Subscript] = {}
    body = []
    for stmt in fn.body:
        if (
            isinstance(stmt, ast.Assign)
            and len(stmt.targets) == 1
            and isinstance(stmt.targets[0], ast.Name)
            and stores.get(stmt.targets[0].id) == 1
            and isinstance(stmt.value, ast.Subscript)
            and isinstance(stmt.value.value, ast.Name)
            and stmt.value.value.id in args
            and isinstance(stmt.value.slice, ast.Name | ast.Constant)
        ):
            aliases[stmt.targets[0].id] = stmt.value
            continue
        body.append(stmt)
    fn.body = body
    _InlineViews(aliases).visit(fn)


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
    _inline_views(fn)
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
    digest = hashlib.sha1(source.encode())
    # numba's cache does not see changes in the functions the loop calls: key the derived
    # file on their sources too (laws, references, disturbances, metrics, noise, loop).
    root = Path(_loop.__file__).resolve().parent.parent
    for dep in sorted([*root.glob("control/*.py"), *root.glob("*.py"), *root.glob("sim/loop.py")]):
        digest.update(dep.read_bytes())
    digest = digest.hexdigest()[:16]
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
        _GENERATOR = numba.njit(cache=True, nogil=True, _nrt=False)(func)
    else:  # pragma: no cover - no writable folder: compile without a cache
        namespace: dict[str, Any] = {}
        exec(compile(source, f"<{module_name}>", "exec"), namespace)
        _GENERATOR = numba.njit(nogil=True, _nrt=False)(namespace[GENERATED_NAME])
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
    n = inp.n
    door_q, door_v, door_u = np.zeros(n), np.zeros(n), np.zeros(n)
    outcome = np.zeros(2, dtype=np.int64)
    m_true, d_true, true_tau, true_ddq = robot_true.dynamics_views()
    m_nom, d_nom, nom_tau, nom_ddq = robot_nom.dynamics_views()
    # Compiled without numba's runtime, the generator holds no references: ``args`` keeps
    # every buffer alive until the loop is done.
    args, (rec, acc, work) = loop_args(inp, record_every=record_every, robots=(0, 0))
    args = (
        *args,
        door_q,
        door_v,
        door_u,
        nom_tau,
        nom_ddq,
        true_tau,
        true_ddq,
        outcome,
    )
    gen = door_loop()(*args)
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
    del gen, args
    return LoopOutput(int(outcome[0]), int(outcome[1]), rec, acc, work)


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
        The plant and the controller's model. Default: built from ``scenario.robot``
        (:func:`robosmc.robots.build.build_robots`).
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
    inp = kernel_inputs(scenario)
    robot_true = inp.robot_true if robot_true is None else robot_true
    robot_nom = inp.robot_nom if robot_nom is None else robot_nom
    _check_robots(inp, robot_true, robot_nom)
    if backend == "fast":
        out = run_loop_doors(inp, robot_true, robot_nom, timings=timings)
    elif backend == "python":
        inp = dataclasses.replace(inp, robot_true=robot_true, robot_nom=robot_nom)
        out = run_loop(inp, backend="python")
    else:
        raise ValueError(f"backend must be 'fast' or 'python', got {backend!r}")
    return result_from_loop(scenario, inp, out)


__all__ = [
    "DoorTimings",
    "door_loop",
    "door_source",
    "run_loop_doors",
    "simulate_robot",
]

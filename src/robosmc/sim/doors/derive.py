"""The door loop: the one sampled-data loop, derived as a generator that pauses at each door.

URDF robots run :func:`robosmc.sim.loop.advance` compiled by numba as a generator: the
compiled loop runs everything — reference, law, torque filter and limits, RK4 stages,
metrics, records — and stops at each of the two doors (the nominal model's inverse dynamics
for the controller, the true model's forward dynamics for the plant): it writes the door's
inputs into three buffers and yields which door it needs (``rnea`` of the nominal model or
``aba`` of the true one). The Python driver (:mod:`robosmc.sim.doors.single`,
:mod:`robosmc.sim.doors.batch`) calls Pinocchio with those buffers; the result lands in
Pinocchio's own ``data.tau`` / ``data.ddq``, which the compiled loop reads through views
when it resumes. Per step that is one ``rnea`` and four ``aba`` calls, five resumes of the
generator and nothing else in the interpreter.

The generator is derived mechanically from ``advance``'s source (:func:`door_source`): each
statement ``robot_inverse_dynamics(robot, q, dq, ddq, out)`` or
``robot_forward_dynamics(robot, q, dq, tau, out)`` becomes "load the inputs; ``yield`` the
door; copy the result into ``out``", and ``return status, k`` becomes a write into an
``outcome`` buffer. A statement calling one of the helpers of :data:`INLINED` (the nominal
terms of a torque-level law, :func:`robosmc.robots.dispatch.nominal_terms`) is replaced by
the helper's body first, so that its dynamics calls become doors too. Nothing of the loop
is typed twice, so a change to the loop reaches both paths, and the tests hold them together
to 1e-12. The derived source is written once per loop version to a cache folder
(``$ROBOSMC_CACHE_DIR``, default ``~/.cache/robosmc``) so that numba can cache its compiled
code between processes.
"""

from __future__ import annotations

import ast
import copy
import hashlib
import importlib.util
import inspect
import os
import sys
import textwrap
import types
from pathlib import Path
from typing import Any

from robosmc._jit import compile_kernel, jitable
from robosmc.control.laws import law_kernel
from robosmc.robots.dispatch import nominal_terms
from robosmc.sim import loop as _loop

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
# Helpers whose calls in the loop are replaced by their bodies (their dynamics calls are
# doors): plain functions of positional arguments that return nothing.
INLINED = {"nominal_terms": nominal_terms}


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
        if door in INLINED:
            body: list[ast.stmt] = []
            for stmt in _inlined_body(INLINED[door], call):
                out = self.visit(stmt)
                body.extend(out if isinstance(out, list) else [out])
            return body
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


class _Rename(ast.NodeTransformer):
    def __init__(self, names: dict[str, ast.expr]):
        self.names = names

    def visit_Name(self, node: ast.Name) -> Any:
        new = self.names.get(node.id)
        if new is None:
            return node
        if isinstance(new, ast.Name):
            return ast.Name(id=new.id, ctx=node.ctx)
        return copy.deepcopy(new)


def _inlined_body(func: Any, call: ast.Call) -> list[ast.stmt]:
    """The body of ``func`` for the statement ``call``: its parameters replaced by the
    call's arguments, its local names prefixed (``_<func>_<name>``), its docstring left."""
    fn = ast.parse(textwrap.dedent(inspect.getsource(func))).body[0]
    assert isinstance(fn, ast.FunctionDef)
    params = [a.arg for a in fn.args.args]
    if len(call.args) != len(params) or call.keywords:
        raise RuntimeError(f"cannot derive the door loop: unexpected {ast.unparse(call)}")
    names: dict[str, ast.expr] = dict(zip(params, call.args, strict=True))
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.setdefault(node.id, ast.Name(id=f"_{fn.name}_{node.id}", ctx=ast.Store()))
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    return [_Rename(names).visit(copy.deepcopy(stmt)) for stmt in body]


class _InlineViews(ast.NodeTransformer):
    """Replace aliases (``work = state.work``, ``q = work[W_Q]``) by what they stand for.

    A numba generator saves every live array into its state at each ``yield``; with some
    fifty live views that costs about 0.5 µs per yield. Indexing the arguments directly
    (``state.work[W_Q, i]``) leaves only the arguments live. Only names bound once, at the
    top level of the function, to an attribute or a constant index of an argument (or of
    such a name) are inlined.
    """

    def __init__(self, aliases: dict[str, ast.expr]):
        self.aliases = aliases

    def visit_Subscript(self, node: ast.Subscript) -> Any:
        if isinstance(node.value, ast.Name) and node.value.id in self.aliases:
            base = copy.deepcopy(self.aliases[node.value.id])
            index = [
                self.visit(e)
                for e in (node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice])
            ]
            if isinstance(base, ast.Subscript):  # a[i][j] -> a[i, j]
                outer = base.slice.elts if isinstance(base.slice, ast.Tuple) else [base.slice]
                return ast.Subscript(
                    value=base.value,
                    slice=ast.Tuple(elts=[*outer, *index], ctx=ast.Load()),
                    ctx=node.ctx,
                )
            slice_ = index[0] if len(index) == 1 else ast.Tuple(elts=index, ctx=ast.Load())
            return ast.Subscript(value=base, slice=slice_, ctx=node.ctx)
        self.generic_visit(node)
        return node

    def visit_Name(self, node: ast.Name) -> Any:
        if node.id in self.aliases and isinstance(node.ctx, ast.Load):
            return copy.deepcopy(self.aliases[node.id])
        return node


def _root(expr: ast.expr) -> str | None:
    while isinstance(expr, ast.Attribute | ast.Subscript):
        if isinstance(expr, ast.Subscript) and not isinstance(expr.slice, ast.Name | ast.Constant):
            return None
        expr = expr.value
    return expr.id if isinstance(expr, ast.Name) else None


def _inline_views(fn: ast.FunctionDef) -> None:
    args = {a.arg for a in fn.args.args}
    stores: dict[str, int] = {}
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            stores[node.id] = stores.get(node.id, 0) + 1
    aliases: dict[str, ast.expr] = {}
    body = []
    for stmt in fn.body:
        if (
            isinstance(stmt, ast.Assign)
            and len(stmt.targets) == 1
            and isinstance(stmt.targets[0], ast.Name)
            and stores.get(stmt.targets[0].id) == 1
            and isinstance(stmt.value, ast.Attribute | ast.Subscript)
        ):
            value = _InlineViews(aliases).visit(copy.deepcopy(stmt.value))
            if _root(value) in args:
                aliases[stmt.targets[0].id] = value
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
        f'"""Derived by robosmc.sim.doors.derive from {func.__module__}.{func.__name__};'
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
    header.append("from robosmc.sim.doors.derive import door_load, door_take")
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
    # The file is named by its source; the compiled code's cache is keyed on the whole
    # package as well (robosmc._jit.compile_kernel), so no edit can leave it stale.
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
        # A law's id is argument 0: a plugin law gets its own loop (LawKernel).
        _GENERATOR = law_kernel(compile_kernel(func), 0)
    else:  # pragma: no cover - no writable folder: compile without a cache
        namespace: dict[str, Any] = {}
        exec(compile(source, f"<{module_name}>", "exec"), namespace)
        _GENERATOR = numba.njit(nogil=True, _nrt=False)(namespace[GENERATED_NAME])
    return _GENERATOR

"""The registry of control laws and the one dispatch every driver calls (docs/laws.md).

Every law is a pair of pure kernels, robot-free (DESIGN.md). At the acceleration level
(the paper's four laws), on the tracking error::

    init(P, e, de, z)                        # state z at the first sample
    step(P, z, e, de, dt, w, z_next, aux)    # w, z_next and aux = [s, d_hat]

and the torque follows from the nominal inverse dynamics,
``tau = M0 (ddq_ref + w) + C0 dq + G0`` (docs/model.md §3.1). At the torque level, on the
measurement, the reference ``ref`` (3, n) = [q_ref, dq_ref, ddq_ref] and the nominal
model's terms at the measurement (:func:`robosmc.robots.dispatch.nominal_terms`)::

    init(P, t, q, dq, ref, z)
    step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux)   # c0 = C0 dq, g0 = G0

``P`` is the packed gain array (n, P) of the law's :class:`~robosmc.control.gains.Gains`,
``z`` its state (n, STATE_WIDTH).

The paper's four laws and a user's law are registered the same way,
:func:`register_law`, directly or through the entry-point group ``robosmc.laws``
(loaded once, at the first look-up of a name not yet registered). A law's id, which the
compiled drivers dispatch on, follows from its name (the paper's laws: 0-3; any other: a
hash of its name and of the code of the modules its functions are defined in), so every
process, a Dask worker included, gives a law the same id, and an edit to a law's code
gives it a new id, hence a new compiled kernel rather than a stale cached one.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import marshal
import re
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit, typeof, types
from numba.extending import overload

from robosmc._jit import _source_facts, compile_kernel, jitable, jitable_literal, kernel_codegen
from robosmc.control.ctc import CTCGains, ctc_init, ctc_step
from robosmc.control.gains import Gains
from robosmc.control.ntsmc import NTSMCGains, ntsmc_init, ntsmc_step
from robosmc.control.smc import SMCGains, smc_init, smc_step
from robosmc.control.stismc import Z_DE0, STISMCGains, stismc_init, stismc_step
from robosmc.errors import RobosmcError

LAW_CTC, LAW_SMC, LAW_NTSMC, LAW_STISMC = 0, 1, 2, 3
AUX_S, AUX_D_HAT = 0, 1


FIRST_PLUGIN_ID = 4  # ids 0-3 are the paper's laws
ACCELERATION, TORQUE = "acceleration", "torque"
LEVELS = (ACCELERATION, TORQUE)  # what a law returns: w (then inverse dynamics), or tau
# Positional arguments of (init, step) at each level (docs/laws.md).
ARITY = {ACCELERATION: (4, 8), TORQUE: (6, 13)}
STATE_WIDTH: int = 3  # columns of the per-joint state z every driver allocates
AUX_WIDTH = 2  # columns of aux: s, d_hat
_PLUGIN_ID_BITS = 48  # an id and the Controller's tag (1.0 + id) stay exact in a float64
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class LawError(RobosmcError, ValueError):
    """A control law that cannot be registered or used; the message names it."""


@dataclass(frozen=True)
class Law:
    """Everything the package knows about one control law, in one place (docs/laws.md).

    Attributes
    ----------
    name : str
        The name in scenario files and on the command line, e.g. ``"stismc"``.
    label : str
        The short name in tables and figures, e.g. ``"ST-ISMC"``.
    description : str
        What the law is, in words.
    id : int
        The kernel id :func:`law_init` and :func:`law_step` dispatch on.
    gains_class : type of Gains
        Its gain dataclass; the defaults are the paper's gains.
    has_sliding_variable : bool
        Whether it records a sliding variable ``s``.
    has_estimate : bool
        Whether it records a disturbance estimate ``d_hat``.
    state_width : int
        Columns of the per-joint state ``z`` it uses (0 for a static law).
    proposed : bool
        Whether it is the paper's proposed law.
    init, step : callable
        Its two pure functions (see the module's docstring), compiled into every driver.
    paper : bool
        Whether it is one of the paper's four laws (ids 0-3).
    level : str
        ``"acceleration"`` (it returns the virtual input ``w``; the drivers form the torque
        through the nominal inverse dynamics) or ``"torque"`` (it returns the torque).
    """

    name: str
    label: str
    description: str
    id: int
    gains_class: type[Gains]
    has_sliding_variable: bool
    has_estimate: bool
    state_width: int
    proposed: bool = False
    init: Callable[..., None] | None = None
    step: Callable[..., None] | None = None
    paper: bool = False
    level: str = ACCELERATION

    @property
    def display_label(self) -> str:
        """The label of the figures' legends, e.g. ``"ST-ISMC (proposed)"``."""
        return f"{self.label} (proposed)" if self.proposed else self.label


# The registry: live dicts, filled by register_law (the paper's laws below, then plugins).
LAWS: dict[str, Law] = {}
HAS_SLIDING_VARIABLE: dict[str, bool] = {}
HAS_ESTIMATE: dict[str, bool] = {}
_BY_ID: dict[int, Law] = {}
_LISTENERS: list[Callable[[], None]] = []
_ENTRY_POINTS_LOADED = False
ENTRY_POINT_GROUP = "robosmc.laws"


def _check_function(name: str, role: str, func: Any, arity: int) -> None:
    if not callable(func) or not inspect.isfunction(func):
        raise LawError(f"law {name!r}: {role} must be a plain Python function, got {func!r}")
    params = inspect.signature(func).parameters.values()
    if len(params) != arity or any(p.kind not in (p.POSITIONAL_OR_KEYWORD,) for p in params):
        raise LawError(
            f"law {name!r}: {role} {func.__qualname__} must take {arity} positional arguments"
        )


def _module_sources(funcs: tuple[Callable, ...]) -> list[Path]:
    """The source files of the modules ``funcs`` are defined in and of the modules of the
    same top-level packages (and robosmc) that they import, transitively."""
    roots = {(f.__module__ or "").split(".")[0] for f in funcs} | {"robosmc"}
    found: dict[str, Path] = {}
    todo = [f.__module__ for f in funcs]
    while todo:
        mod = todo.pop()
        if mod in found or mod.split(".")[0] not in roots:
            continue
        module = sys.modules.get(mod)
        file = getattr(module, "__file__", None)
        if file is None:
            try:
                spec = importlib.util.find_spec(mod)
            except (ImportError, ValueError):
                spec = None
            file = getattr(spec, "origin", None)
        if not file or not str(file).endswith(".py") or not Path(file).is_file():
            continue
        path = Path(file).resolve()
        found[mod] = path
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        tree = ast.parse(path.read_bytes())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                todo.extend(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    head = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*head, *([node.module] if node.module else [])])
                todo.append(base)
                todo.extend(f"{base}.{a.name}" for a in node.names)
    return [found[k] for k in sorted(found)]


def law_code_digest(funcs: tuple[Callable, ...]) -> str:
    """A sha256 of the code a law compiles in: the files of the modules that define
    ``funcs`` and of the modules of their packages (and robosmc) those import, without
    docstrings or comments (as :func:`robosmc._jit.kernel_stamp` hashes them); for a
    function with no source file, its byte code."""
    digest = hashlib.sha256()
    for path in _module_sources(funcs):
        digest.update(f"\0{path.name}\0{_source_facts(path, '')[0]}".encode())
    for f in funcs:
        if (
            not getattr(f, "__module__", None)
            or f.__module__ not in sys.modules
            or not (getattr(sys.modules[f.__module__], "__file__", None))
        ):
            digest.update(marshal.dumps(f.__code__))
    return digest.hexdigest()


def _plugin_id(name: str, digest: str) -> int:
    h = hashlib.sha256(f"{name}\0{digest}".encode()).digest()
    return FIRST_PLUGIN_ID + int.from_bytes(h[:6], "big") % (1 << _PLUGIN_ID_BITS)


def register_law(
    name: str,
    *,
    gains: type[Gains],
    init: Callable[..., None] | None = None,
    step: Callable[..., None] | None = None,
    label: str | None = None,
    description: str = "",
    state_width: int = 0,
    has_sliding_variable: bool = False,
    has_estimate: bool = False,
    proposed: bool = False,
    level: str = ACCELERATION,
) -> Any:
    """Register a control law under ``name`` (docs/laws.md).

    Called with ``init`` and ``step`` it registers them and returns the :class:`Law`;
    called without, it returns a class decorator that takes them from the class's
    ``init`` and ``step`` attributes (static methods) and returns the class.

    Parameters
    ----------
    name : str
        The law's name in scenario files (``[controller] name = "..."``), on the command
        line and in studies: lower case letters, digits and underscores.
    gains : type
        Its gains: a frozen dataclass subclass of :class:`~robosmc.control.gains.Gains`,
        every field a gain with a default, in the column order of the packed ``P``.
    init : callable
        ``init(P, e, de, z)``: the state ``z`` (n, STATE_WIDTH) at the first sample; at the
        torque level ``init(P, t, q, dq, ref, z)``.
    step : callable
        ``step(P, z, e, de, dt, w, z_next, aux)``: one control sample, writes the virtual
        input ``w`` (n,), the next state ``z_next`` and ``aux`` (n, 2) = ``[s, d_hat]``; at
        the torque level ``step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux)``
        writes the torque ``tau`` (n,) instead of ``w``, from the measurement ``q``,
        ``dq``, the reference ``ref`` (3, n) and the nominal model's ``M0`` (n, n),
        ``c0 = C0 dq`` and ``g0 = G0`` at the measurement.
        Both in numba's nopython subset; they may call functions marked with
        :func:`robosmc.control.jitable`.
    label, description : str, optional
        Its name in tables and figures (default: ``name`` upper-cased) and in words.
    state_width : int, optional
        Columns of ``z`` it uses, at most ``STATE_WIDTH``.
    has_sliding_variable, has_estimate : bool, optional
        Whether ``aux[:, 0]`` is a sliding variable and ``aux[:, 1]`` a disturbance
        estimate worth recording.
    proposed : bool, optional
        Whether it is the paper's proposed law (the paper's ST-ISMC only).
    level : {"acceleration", "torque"}, optional
        What ``step`` returns: the virtual input ``w`` (default) or the torque.

    Returns
    -------
    Law or decorator
        The record, or the class decorator.

    Raises
    ------
    LawError
        A bad name, gains class, function or width, or a name already registered by
        other functions; one line naming the law.
    """
    if init is None and step is None:

        def decorate(cls: type) -> type:
            register_law(
                name,
                gains=gains,
                init=getattr(cls, "init", None),
                step=getattr(cls, "step", None),
                label=label,
                description=description or (inspect.getdoc(cls) or "").split("\n")[0],
                state_width=state_width,
                has_sliding_variable=has_sliding_variable,
                has_estimate=has_estimate,
                proposed=proposed,
                level=level,
            )
            return cls

        return decorate
    if not isinstance(name, str) or not _NAME.match(name):
        raise LawError(f"law name {name!r} must be lower case letters, digits and underscores")
    if not (
        isinstance(gains, type) and issubclass(gains, Gains) and dataclasses.is_dataclass(gains)
    ):
        raise LawError(f"law {name!r}: gains must be a dataclass subclass of Gains")
    try:
        gains()
    except (TypeError, ValueError) as exc:
        msg = f"law {name!r}: the defaults of {gains.__name__} are refused: {exc}"
        raise LawError(msg) from None
    if level not in LEVELS:
        raise LawError(f"law {name!r}: level must be one of {list(LEVELS)}, got {level!r}")
    _check_function(name, "init", init, ARITY[level][0])
    _check_function(name, "step", step, ARITY[level][1])
    if not isinstance(state_width, int) or not 0 <= state_width <= STATE_WIDTH:
        raise LawError(f"law {name!r}: state_width must be an integer in [0, {STATE_WIDTH}]")
    paper = _PAPER_FUNCTIONS.get(name) == (init, step)  # robosmc's own functions
    law_id_ = _PAPER_IDS[name] if paper else _plugin_id(name, law_code_digest((init, step)))
    old = LAWS.get(name)
    if old is not None and (old.paper or (old.init, old.step) != (init, step)):
        same_place = not old.paper and (
            old.init.__module__,
            old.init.__qualname__,
            old.step.__qualname__,
        ) == (init.__module__, init.__qualname__, step.__qualname__)
        if not same_place:  # a module imported again may register its law again
            raise LawError(f"law {name!r} is already registered ({old.init.__module__})")
    for func in (init, step):
        if not getattr(func, "__robosmc_jitable__", False):
            jitable(func)
    record = Law(
        name,
        label or name.upper(),
        description,
        law_id_,
        gains,
        bool(has_sliding_variable),
        bool(has_estimate),
        state_width,
        proposed=proposed,
        init=init,
        step=step,
        paper=paper,
        level=level,
    )
    clash = _BY_ID.get(law_id_)
    if clash is not None and clash.name != name:
        raise LawError(f"law {name!r}: its id collides with law {clash.name!r}; rename it")
    if old is not None:
        _BY_ID.pop(old.id, None)
    LAWS[name] = record
    _BY_ID[law_id_] = record
    HAS_SLIDING_VARIABLE[name] = record.has_sliding_variable
    HAS_ESTIMATE[name] = record.has_estimate
    for listener in _LISTENERS:
        listener()
    return record


def on_register(listener: Callable[[], None]) -> None:
    """Call ``listener()`` after every registration (the scenario file's schema does)."""
    _LISTENERS.append(listener)


def load_entry_points() -> None:
    """Import the laws of the entry-point group ``robosmc.laws``, once per process.

    Each entry point names a module that registers its laws when imported (or a
    :class:`Law` it returns). A plugin that fails to load is skipped with a warning that
    names it.
    """
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # a broken plugin must not stop robosmc
            warnings.warn(
                f"robosmc.laws entry point {ep.name!r} ({ep.value}) failed to load: {exc}",
                stacklevel=2,
            )


# The paper's four laws: ids 0-3 (a run-time value in the compiled loop), for these
# functions under these names; registered below through the public register_law.
_PAPER_IDS = {"ctc": LAW_CTC, "smc": LAW_SMC, "ntsmc": LAW_NTSMC, "stismc": LAW_STISMC}
_PAPER_FUNCTIONS = {
    "ctc": (ctc_init, ctc_step),
    "smc": (smc_init, smc_step),
    "ntsmc": (ntsmc_init, ntsmc_step),
    "stismc": (stismc_init, stismc_step),
}
for _name, _label, _text, _gains, _s, _d, _w in (
    ("ctc", "CTC", "computed torque control", CTCGains, False, False, 0),
    ("smc", "SMC", "boundary-layer sliding mode control", SMCGains, True, False, 0),
    ("ntsmc", "NTSMC", "nonsingular terminal sliding mode control", NTSMCGains, True, False,
     0),
    ("stismc", "ST-ISMC", "super-twisting integral sliding mode control (proposed)",
     STISMCGains, True, True, Z_DE0 + 1),
):  # fmt: skip
    register_law(
        _name,
        gains=_gains,
        init=_PAPER_FUNCTIONS[_name][0],
        step=_PAPER_FUNCTIONS[_name][1],
        label=_label,
        description=_text,
        state_width=_w,
        has_sliding_variable=_s,
        has_estimate=_d,
        proposed=_name == "stismc",
    )

LAW_RECORDS: tuple[Law, ...] = tuple(LAWS.values())  # the paper's four laws
# The paper's laws, in the paper's order (plugins: law_names()).
LAW_NAMES: tuple[str, ...] = tuple(LAWS)
PROPOSED_LAW: str = next(law.name for law in LAW_RECORDS if law.proposed)


def law_names() -> tuple[str, ...]:
    """The names of every registered law: the paper's four, then the plugins'."""
    load_entry_points()
    return tuple(LAWS)


def law(name: str) -> Law:
    """The record of the law called ``name`` (KeyError for an unknown name)."""
    if name not in LAWS:
        load_entry_points()
    return LAWS[name]


law_record = law  # the same, under a name that does not shadow a variable ``law``


def law_by_id(law_id_: int) -> Law:
    """The record of the law with kernel id ``law_id_`` (KeyError for an unknown id)."""
    if law_id_ not in _BY_ID:
        load_entry_points()
    return _BY_ID[law_id_]


def law_id(name: str) -> int:
    """The kernel id of the law called ``name``; a plugin law is checked first
    (:func:`check_law`)."""
    record = law(name)
    if not record.paper:
        check_law(record)
    return record.id


def gains_class(name: str) -> type[Gains]:
    """The gain dataclass of the law called ``name``."""
    return law(name).gains_class


def default_gains(name: str) -> Gains:
    """The paper's gains for ``name``."""
    return law(name).gains_class()


def label_of(name: str) -> str:
    """The short label of a law in tables (e.g. ``"ST-ISMC"``); an unknown name as is."""
    try:
        return law(name).label
    except KeyError:
        return name


def law_init(law, P, e, de, z):
    """Initialise the state ``z`` of law ``law`` from the first measured error."""
    _BY_ID[law].init(P, e, de, z)


def law_step(law, P, z, e, de, dt, w, z_next, aux):
    """One control sample of law ``law``: the outer command ``w`` and the next state."""
    _BY_ID[law].step(P, z, e, de, dt, w, z_next, aux)


@jitable
def _paper_law_init(law, P, e, de, z):
    """:func:`law_init` compiled for a law id known only at run time: the paper's laws."""
    if law == LAW_CTC:
        ctc_init(P, e, de, z)
    elif law == LAW_SMC:
        smc_init(P, e, de, z)
    elif law == LAW_NTSMC:
        ntsmc_init(P, e, de, z)
    else:
        stismc_init(P, e, de, z)


@jitable
def _paper_law_step(law, P, z, e, de, dt, w, z_next, aux):
    """:func:`law_step` compiled for a law id known only at run time: the paper's laws.

    A plugin's id is always a compile-time literal (:func:`law_kernel`); were one to reach
    this dispatch, ``w`` would be NaN and the run would stop as non-finite.
    """
    if law == LAW_CTC:
        ctc_step(P, z, e, de, dt, w, z_next, aux)
    elif law == LAW_SMC:
        smc_step(P, z, e, de, dt, w, z_next, aux)
    elif law == LAW_NTSMC:
        ntsmc_step(P, z, e, de, dt, w, z_next, aux)
    elif law == LAW_STISMC:
        stismc_step(P, z, e, de, dt, w, z_next, aux)
    else:
        for i in range(w.shape[0]):
            w[i] = np.nan


def _literal_record(law: Any, level: str) -> Law | None:
    """The record of a literal law id of ``level`` in a kernel's typing, else None."""
    if isinstance(law, types.IntegerLiteral):
        record = _BY_ID[law.literal_value]
        return record if record.level == level else None
    return None


@jitable
def _nan_into(x):
    """What a dispatch writes for a law it cannot run (a branch a kernel never takes)."""
    for i in range(x.shape[0]):
        x[i] = np.nan


@overload(law_init, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _law_init_typed(law, P, e, de, z):
    """In a kernel: the law's own ``init`` for a literal id, else the paper's dispatch."""
    if _literal_record(law, TORQUE) is not None:  # the torque-level branch runs it

        def nothing(law, P, e, de, z):
            pass

        return nothing
    if isinstance(law, types.IntegerLiteral):
        init = _BY_ID[law.literal_value].init

        def impl(law, P, e, de, z):
            init(P, e, de, z)

        return impl
    return _paper_law_init


@overload(law_step, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _law_step_typed(law, P, z, e, de, dt, w, z_next, aux):
    """In a kernel: the law's own ``step`` for a literal id, else the paper's dispatch."""
    if _literal_record(law, TORQUE) is not None:  # the torque-level branch runs it

        def nan(law, P, z, e, de, dt, w, z_next, aux):
            _nan_into(w)

        return nan
    if isinstance(law, types.IntegerLiteral):
        step = _BY_ID[law.literal_value].step

        def impl(law, P, z, e, de, dt, w, z_next, aux):
            step(P, z, e, de, dt, w, z_next, aux)

        return impl
    return _paper_law_step


def literal_is_torque(law: Any) -> bool:
    """In a kernel's typing: whether the type ``law`` is the literal id of a torque-level
    law (an id known only at run time is one of the paper's laws: False)."""
    return _literal_record(law, TORQUE) is not None


def law_is_torque(law):
    """Whether the law with id ``law`` returns the torque (a torque-level law); in a kernel
    a constant (False for an id known only at run time: the paper's laws)."""
    return _BY_ID[law].level == TORQUE


@overload(law_is_torque, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _law_is_torque_typed(law):
    if _literal_record(law, TORQUE) is not None:

        def yes(law):
            return True

        return yes

    def no(law):
        return False

    return no


def law_torque_init(law, P, t, q, dq, ref, z):
    """Initialise the state ``z`` of the torque-level law ``law`` at the first sample."""
    _BY_ID[law].init(P, t, q, dq, ref, z)


def law_torque_step(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
    """One control sample of the torque-level law ``law``: the torque and the next state."""
    _BY_ID[law].step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux)


@overload(law_torque_init, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _law_torque_init_typed(law, P, t, q, dq, ref, z):
    """In a kernel: a literal torque-level law's ``init``; else nothing (never taken)."""
    record = _literal_record(law, TORQUE)
    if record is not None:
        init = record.init

        def impl(law, P, t, q, dq, ref, z):
            init(P, t, q, dq, ref, z)

        return impl

    def nothing(law, P, t, q, dq, ref, z):
        pass

    return nothing


@overload(law_torque_step, prefer_literal=True, strict=False, jit_options={"forceinline": True})
def _law_torque_step_typed(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
    """In a kernel: a literal torque-level law's ``step``; else NaN (never taken: the
    branch of :func:`law_is_torque`)."""
    record = _literal_record(law, TORQUE)
    if record is not None:
        step = record.step

        def impl(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
            step(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux)

        return impl

    def nan(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
        _nan_into(tau)

    return nan


# --------------------------------------------------------------------------- compiled calls


def type_key(value: Any) -> Any:
    """What numba's type of ``value`` depends on, for arrays, records of them and scalars:
    cheaper to compute than the type itself (``numba.typeof``, a quarter of a millisecond
    for a single run's arguments)."""
    if isinstance(value, np.ndarray):
        f = value.flags
        return (
            value.dtype.str,
            value.ndim,
            f.c_contiguous,
            f.f_contiguous,
            f.writeable,
            f.aligned,
        )
    if isinstance(value, tuple):
        return (type(value), tuple(type_key(v) for v in value))
    return type(value)


class LawKernel:
    """A compiled driver whose argument ``law_arg`` is a law id (docs/laws.md).

    Called with a paper law's id it is the kernel as compiled (the id a run-time value,
    one kernel for the four laws); with a plugin's id, the kernel compiled (and cached on
    disk) for that id as a literal, the law's functions inlined in it. The arguments at
    ``literal_args`` (a feature set, say) are compiled as literals for every law. Any other
    attribute is the numba dispatcher's.
    """

    def __init__(self, dispatcher: Any, law_arg: int, literal_args: tuple[int, ...] = ()):
        self.dispatcher = dispatcher
        self.law_arg = law_arg
        self.literal_args = literal_args
        self._entries: dict[tuple, Any] = {}

    def __getattr__(self, attr: str) -> Any:
        return getattr(self.dispatcher, attr)

    def entry(self, args: tuple) -> Any:
        """What to call with ``args``: the dispatcher, or the compiled entry for the law (a
        plugin's id) and the literal arguments.

        Compiled (or loaded from the cache) for the literals directly: called with plain
        integers, numba would first try, and count as a cache miss, a compilation without
        them. Kept per law, literal values and :func:`type_key` of the arguments.
        """
        law_ = int(args[self.law_arg])
        plugin = law_ >= FIRST_PLUGIN_ID
        if not plugin and not self.literal_args:
            return self.dispatcher
        literals = tuple(int(args[i]) for i in self.literal_args)
        key = (law_ if plugin else -1, literals, type_key(args))
        entry = self._entries.get(key)
        if entry is None:
            sig = [typeof(a) for a in args]
            for i, value in zip(self.literal_args, literals, strict=True):
                sig[i] = types.literal(value)
            if plugin:
                sig[self.law_arg] = types.literal(law_)
            try:
                entry = self.dispatcher.compile(tuple(sig))
            except Exception as exc:
                if not plugin:
                    raise
                error = LawError(
                    f"law {law_by_id(law_).name!r} does not compile into "
                    f"{self.dispatcher.py_func.__name__}: {_first_line(exc)}"
                )
                error.detail = _first_line(exc)
                raise error from None
            self._entries[key] = entry
        return entry

    def __call__(self, *args: Any) -> Any:
        return self.entry(args)(*args)


def law_kernel(dispatcher: Any, law_arg: int, literal_args: tuple[int, ...] = ()) -> LawKernel:
    """Wrap a compiled driver (:func:`robosmc._jit.compile_kernel`) whose argument
    ``law_arg`` is the law's id, so that it runs every registered law (:class:`LawKernel`);
    ``literal_args``: arguments compiled as literals."""
    return LawKernel(dispatcher, law_arg, literal_args)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("During:", "File ", "^", "Failed in ")):
            return re.sub(r"\x1b\[[0-9;]*m", "", line)
    return type(exc).__name__


def _probe_init(law, P, e, de, z):
    law_init(law, P, e, de, z)


def _probe_step(law, P, z, e, de, dt, w, z_next, aux):
    law_step(law, P, z, e, de, dt, w, z_next, aux)


def _probe_torque_init(law, P, t, q, dq, ref, z):
    law_torque_init(law, P, t, q, dq, ref, z)


def _probe_torque_step(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
    law_torque_step(law, P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux)


_probe_init_jit = law_kernel(compile_kernel(_probe_init), 0)
_probe_step_jit = law_kernel(compile_kernel(_probe_step), 0)
_probe_torque_init_jit = law_kernel(compile_kernel(_probe_torque_init), 0)
_probe_torque_step_jit = law_kernel(compile_kernel(_probe_torque_step), 0)
_CHECKED: set[int] = set()


def check_law(record: Law) -> None:
    """Compile a plugin law's ``init`` and ``step`` and run them once on a two-joint
    error with the default gains (at the torque level: a measurement, a reference and the
    nominal terms of a two-link arm); a law that fails to compile or writes non-finite
    values is refused (:class:`LawError`, one line naming the law and the function).
    Once per law and process."""
    if record.id in _CHECKED or record.paper:
        return
    n = 2
    P = record.gains_class().to_array(n)
    e = np.array([0.05, -0.02])
    de = np.array([0.1, -0.3])
    z = np.zeros((n, STATE_WIDTH))
    z_next = np.zeros((n, STATE_WIDTH))
    w = np.zeros(n)
    aux = np.zeros((n, AUX_WIDTH))
    if record.level == TORQUE:
        ref = np.array([[1.0, 1.5], [0.2, -0.1], [-0.5, 0.3]])
        q, dq = ref[0] + e, ref[1] + de
        M0 = np.array([[3.1, 1.2], [1.2, 0.9]])
        c0, g0 = np.array([0.4, -0.2]), np.array([25.0, 8.0])
        probes = (
            ("init", _probe_torque_init_jit, (record.id, P, 0.0, q, dq, ref, z)),
            (
                "step",
                _probe_torque_step_jit,
                (record.id, P, z, 0.0, q, dq, ref, M0, c0, g0, 1e-3, w, z_next, aux),
            ),
        )
        w_name = "tau"
    else:
        probes = (
            ("init", _probe_init_jit, (record.id, P, e, de, z)),
            ("step", _probe_step_jit, (record.id, P, z, e, de, 1e-3, w, z_next, aux)),
        )
        w_name = "w"
    with kernel_codegen():
        for role, kernel, args in probes:
            func = getattr(record, role)
            try:
                kernel(*args)
            except LawError as exc:
                raise LawError(
                    f"law {record.name!r}: {role} ({func.__qualname__}) does not compile: "
                    f"{getattr(exc, 'detail', exc)}"
                ) from None
            for label, arr in (("z", z), (w_name, w), ("z_next", z_next), ("aux", aux)):
                if not np.all(np.isfinite(arr)):
                    _refuse_uncompiled(record, role, args[1:])
                    raise LawError(
                        f"law {record.name!r}: {role} ({func.__qualname__}) wrote non-finite "
                        f"{label} on a finite error with the default gains"
                    )
    _CHECKED.add(record.id)


def _refuse_uncompiled(record: Law, role: str, args: tuple) -> None:
    """Raise :class:`LawError` if the law's function ``role`` does not compile by itself.

    A literal id whose law does not compile falls back, in numba's typing, to the paper's
    dispatch, which writes NaN (:func:`_paper_law_step`): a non-finite probe may be a
    compilation error, which this tells apart, with numba's reason.
    """
    func = getattr(record, role)
    try:
        njit(_nrt=False, error_model="numpy")(func).compile(tuple(typeof(a) for a in args))
    except Exception as exc:
        raise LawError(
            f"law {record.name!r}: {role} ({func.__qualname__}) does not compile: "
            f"{_first_line(exc)}"
        ) from None


@jitable_literal
def law_sample(
    law,
    P,
    first,
    t_control,
    qm,
    dqm,
    q_ref,
    dq_ref,
    ddq_ref,
    e,
    de,
    w,
    z_now,
    z_next,
    aux,
    ddq_cmd,
):
    """The law's part of one control sample (docs/model.md §3.1, §4), for every driver.

    From the measurement ``qm``, ``dqm`` and the reference: the errors ``e = qm - q_ref``,
    ``de = dqm - dq_ref``; the law's state started by :func:`law_init` at the ``first``
    sample; one :func:`law_step` over the control period ``t_control``, its next state
    copied into ``z_now``; the acceleration command ``ddq_cmd = ddq_ref + w``, which the
    nominal inverse dynamics then turns into torque. Called by the simulator's loop
    (:func:`robosmc.sim.loop.advance`) and by :class:`robosmc.Controller`.
    """
    for i in range(e.shape[0]):
        e[i] = qm[i] - q_ref[i]
        de[i] = dqm[i] - dq_ref[i]
    if first:
        law_init(law, P, e, de, z_now)
    law_step(law, P, z_now, e, de, t_control, w, z_next, aux)
    for i in range(e.shape[0]):
        for c in range(z_now.shape[1]):
            z_now[i, c] = z_next[i, c]
        ddq_cmd[i] = ddq_ref[i] + w[i]


@jitable_literal
def law_torque_sample(
    law, P, first, t, t_control, qm, dqm, ref, e, de, w, M0, c0, g0, z_now, z_next, aux, tau
):  # fmt: skip
    """The law's part of one control sample for a torque-level law (docs/laws.md).

    The errors ``e = qm - q_ref``, ``de = dqm - dq_ref`` (recorded as for any law; ``w``
    is zero); the law's state started by :func:`law_torque_init` at the ``first``
    sample; one :func:`law_torque_step` over the control period ``t_control`` from the
    measurement, the reference ``ref`` (3, n) and the nominal terms ``M0``, ``c0 = C0 dq``,
    ``g0 = G0`` at the measurement; the torque into ``tau``, the next state copied into
    ``z_now``. Called by the simulator's loop and by :class:`robosmc.Controller`.
    """
    for i in range(e.shape[0]):
        e[i] = qm[i] - ref[0, i]
        de[i] = dqm[i] - ref[1, i]
        w[i] = 0.0
    if first:
        law_torque_init(law, P, t, qm, dqm, ref, z_now)
    law_torque_step(law, P, z_now, t, qm, dqm, ref, M0, c0, g0, t_control, tau, z_next, aux)
    for i in range(e.shape[0]):
        for c in range(z_now.shape[1]):
            z_now[i, c] = z_next[i, c]

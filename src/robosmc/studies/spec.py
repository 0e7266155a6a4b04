"""Study files: TOML mapped onto frozen, validated dataclasses, and the rows they expand to.

A study is a set of *rows*, one closed-loop run each::

    rows = controllers × grid points × random samples

ordered controller-major (row ``i`` is controller ``i // (G R)``, grid point
``(i // R) % G``, random sample ``i % R``). Every controller sees the same grid points and
the same random samples (common random numbers), so that their distributions compare
sample by sample.

Study file
----------
.. code-block:: toml

    [study]
    name = "mc-paper"
    base = "paper"                 # "paper" (the shipped paper.toml) or a scenario file,
                                   # relative to this file; default "paper"
    controllers = ["smc", "stismc"]  # default: the base scenario's controller
    seed = 2024                    # entropy of numpy.random.SeedSequence
    chunk_size = 250               # rows per Dask task (default: from the worker count)

    [base]                         # optional overrides of the base scenario, by section
    sim.t_final = 20.0

    [gains.smc]                    # optional gains per controller (default: the paper's)
    k1 = 4.3

    [grid]                         # full factorial over dotted parameter paths
    "controller.k1" = [1.0, 2.1, 4.0]
    robot.m2 = [1.2, 1.5, 1.8]     # a TOML dotted key means the same

    [random]
    samples = 1000                 # random samples per grid point
    mass_scale = { low = 0.8, high = 1.2 }          # true m1, m2 times one factor
    "disturbance.amplitude_scale" = { low = 0.5, high = 2.0 }
    "disturbance.frequency_scale" = { low = 0.8, high = 1.25, log = true }
    "noise.q_std" = { low = 0.0, high = 1e-4 }
    q0_offset = { std = 0.1 }      # initial q0 plus N(0, 0.1²) per joint

    [summary]
    metrics = ["rms", "iae", "tau_rms", "chattering"]
    primary = "rms"                # ranks samples; the worst case is replayed and plotted

The file's sections are frozen msgspec Structs (:class:`StudyFile`; unknown keys are refused
and errors read as in :mod:`robosmc.config`); ``robosmc schema study`` prints their JSON
Schema (:func:`study_json_schema`).

A random entry is a *distribution*: ``{low, high}`` uniform (``log = true``: log-uniform),
``{mean, std}`` normal (``mean`` defaults to 0), or ``{values = [...]}`` a uniform choice;
``low``, ``high``, ``mean``, ``std`` may be arrays (one value per entry of a vector field
such as ``initial.q0``). Besides dotted paths two named factors exist: ``mass_scale``
multiplies the *true* link masses ``robot.m1`` and ``robot.m2`` (the controller's nominal
model stays; ``per_link = true`` draws one factor per link), and ``q0_offset`` is added to
``initial.q0``. Named factors act on the grid point's value where the grid sets the field.

Seeds
-----
Random sample ``r`` draws from ``numpy.random.SeedSequence(seed, spawn_key=(r,))`` — the
``r``-th child of ``SeedSequence(seed).spawn(N)``, whatever ``N`` is. Its child ``(r, 0)``
draws the parameters (in the order of the file), its child ``(r, 1)`` gives the run's
``noise.seed``. Every stored row carries ``seed``, ``spawn_key`` and ``noise.seed`` besides
its parameters, so any sample can be rerun alone (:meth:`StudySpec.sample_scenario`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import msgspec
import numpy as np

from robosmc.config import (
    DEFAULT_TAGS,
    Scenario,
    _dotted,
    _Table,
    choice_message,
    convert,
    did_you_mean,
    field_paths,
    field_type,
    json_schema,
    load_scenario,
    read_toml,
    scenario_from_dict,
    scenario_to_dict,
    with_overrides,
)
from robosmc.control.gains import GainValue
from robosmc.control.laws import HAS_ESTIMATE, gains_class, law_names
from robosmc.errors import ConfigError
from robosmc.limits import (
    MAX_ROWS,
    MAX_STUDY_STEPS,
    check_count,
    check_data,
    check_int,
    check_memory,
    check_name,
    count_text,
)
from robosmc.metrics import ALL_METRICS
from robosmc.robots.build import robot_dof

FORMAT_VERSION = 1
# Fields every scenario of one batch must share: a grid over them splits chunks where they
# change (StudySpec.groups); they cannot be random.
SHARED_PREFIXES = (
    "sim.dt",
    "sim.t_final",
    "sim.control_every",
    "reference.",
    "robot.kind",
    "robot.urdf",
    "robot.example",
    "robot.lock_joints",
)
NAMED_FACTORS = ("mass_scale", "q0_offset")
DERIVED_FROM = {"robot.m1": "mass_scale", "robot.m2": "mass_scale", "initial.q0": "q0_offset"}
DIST_KINDS = ("uniform", "normal", "choice")
DEFAULT_SUMMARY_METRICS = ("rms", "iae", "tau_rms", "chattering")
STATISTICS = ("mean", "p95", "max")
MAX_SEED = 2**63 - 1
FULL_GRID_CHECK = 256  # grids up to this many points are checked point by point
NORMAL_MISS = 1e-6  # a normal factor's checked range holds every draw but with this probability
ROW_BYTES = 4096  # memory of one row while a study runs: its task description and table row

LawName = str  # a registered law's name (law_names(), plugins included): checked on load
MetricName = Literal[ALL_METRICS]
Param = float | tuple[float, ...]  # a distribution's parameter: one value or one per entry


def _is_shared(path: str) -> bool:
    return any(path == p or (p.endswith(".") and path.startswith(p)) for p in SHARED_PREFIXES)


def _unknown(where: str, key: str, valid: Sequence[str]) -> ConfigError:
    return ConfigError(_dotted(where, [key]), f"unknown key{did_you_mean(key, valid)}")


def _rewrap(prefix: str, exc: ConfigError) -> ConfigError:
    """The same error with its field under ``prefix`` (``base.robot.m2``)."""
    msg = str(exc)
    if exc.field and msg.startswith(exc.field + ": "):
        msg = msg[len(exc.field) + 2 :]
    return ConfigError(f"{prefix}.{exc.field}" if exc.field else prefix, msg)


def _plain(value: Any) -> Any:
    """TOML-ready Python values (tuples → lists, numpy scalars → Python)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


# --------------------------------------------------------------------------- distributions


@dataclass(frozen=True)
class Distribution:
    """A distribution of one random factor.

    Attributes
    ----------
    kind : {"uniform", "normal", "choice"}
        Uniform on ``[low, high]`` (log-uniform when ``log``), normal ``N(mean, std²)``, or a
        uniform choice among ``values``.
    low, high, mean, std : tuple of float
        Parameters, one entry per component (length 1 for a scalar field).
    values : tuple
        The choices of ``"choice"``.
    log : bool
        Log-uniform (``low > 0``).
    size : int or None
        Components drawn per sample; None for a scalar.
    """

    kind: str
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    mean: tuple[float, ...] = ()
    std: tuple[float, ...] = ()
    values: tuple[Any, ...] = ()
    log: bool = False
    size: int | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw (a float, a tuple of ``size`` floats, or one of ``values``)."""
        shape = () if self.size is None else (self.size,)
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        if self.kind == "uniform":
            low = np.broadcast_to(np.asarray(self.low), shape or (1,))
            high = np.broadcast_to(np.asarray(self.high), shape or (1,))
            if self.log:
                x = np.exp(rng.uniform(np.log(low), np.log(high)))
            else:
                x = rng.uniform(low, high)
        else:
            mean = np.broadcast_to(np.asarray(self.mean), shape or (1,))
            std = np.broadcast_to(np.asarray(self.std), shape or (1,))
            x = rng.normal(mean, std)
        return float(x[0]) if self.size is None else tuple(float(v) for v in x)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dist": self.kind}
        for key in ("low", "high", "mean", "std", "values"):
            if getattr(self, key):
                out[key] = _plain(getattr(self, key))
        if self.log:
            out["log"] = True
        return out


class DistributionTable(_Table, frozen=True, kw_only=True):
    """A random entry as written: ``{low, high}``, ``{mean, std}`` or ``{values}``."""

    dist: Literal[DIST_KINDS] | None = None  # default: from the parameters given
    low: Param | None = None
    high: Param | None = None
    mean: Param | None = None  # default 0
    std: Param | None = None
    values: tuple[Any, ...] | None = None
    log: bool = False  # uniform only: log-uniform (low > 0)
    per_link: bool = False  # mass_scale only: one factor per link


def _vector(where: str, value: Param) -> tuple[float, ...]:
    out = (value,) if isinstance(value, float) else value
    if not out:
        raise ConfigError(where, "must not be empty")
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(where, f"must be finite, got {value!r}")
    return tuple(out)


def _distribution(
    where: str, table: DistributionTable, size: int | None, base: Scenario
) -> Distribution:
    given = {k for k in ("low", "high", "mean", "std", "values") if getattr(table, k) is not None}
    kind = table.dist
    if kind is None:
        if "values" in given:
            kind = "choice"
        elif given & {"mean", "std"}:
            kind = "normal"
        else:
            kind = "uniform"
    allowed = {"uniform": {"low", "high"}, "normal": {"mean", "std"}, "choice": {"values"}}[kind]
    extra = given - allowed
    if extra:
        raise ConfigError(
            f"{where}.{sorted(extra)[0]}", f"not a parameter of a {kind} distribution"
        )
    if table.log and kind != "uniform":
        raise ConfigError(f"{where}.log", "only a low/high distribution is log-uniform")
    if kind == "choice":
        if not table.values:
            raise ConfigError(f"{where}.values", "must be a non-empty array")
        path = where.removeprefix("random.")
        values = tuple(_normalize(base, path, v) for v in table.values)
        if path in NAMED_FACTORS:  # a factor, or one per entry
            values = tuple(convert(v, Param, f"{where}.values") for v in values)
        return Distribution("choice", values=values, size=size)
    params = {}
    for key in sorted(allowed):
        value = getattr(table, key)
        if value is None:
            if key == "mean":
                params[key] = (0.0,)
                continue
            raise ConfigError(f"{where}.{key}", f"is required for a {kind} distribution")
        params[key] = _vector(f"{where}.{key}", value)
    lengths = {len(v) for v in params.values()} - {1}
    if len(lengths) > 1:
        raise ConfigError(where, f"parameters of different lengths {sorted(lengths)}")
    if lengths:
        length = lengths.pop()
        if size is not None and length != size:
            raise ConfigError(where, f"parameters must have {size} entries, got {length}")
        size = length if size is None else size
    if kind == "uniform":
        low, high = np.asarray(params["low"]), np.asarray(params["high"])
        if np.any(low > high):
            raise ConfigError(where, f"bad bounds: low {params['low']} > high {params['high']}")
        if table.log and np.any(low <= 0.0):
            raise ConfigError(f"{where}.low", "must be > 0 for a log-uniform distribution")
        return Distribution(
            "uniform", low=params["low"], high=params["high"], log=table.log, size=size
        )
    if np.any(np.asarray(params["std"]) < 0.0):
        raise ConfigError(f"{where}.std", f"must be >= 0, got {params['std']}")
    return Distribution("normal", mean=params["mean"], std=params["std"], size=size)


@dataclass(frozen=True)
class RandomFactor:
    """One random input: a dotted scenario path or a named factor, and its distribution."""

    name: str  # dotted path ("disturbance.amplitude_scale") or "mass_scale" / "q0_offset"
    dist: Distribution
    per_link: bool = False  # mass_scale only: one factor per link

    def to_dict(self) -> dict[str, Any]:
        out = self.dist.to_dict()
        if self.per_link:
            out["per_link"] = True
        return out


# --------------------------------------------------------------------------- the study


class SummarySpec(_Table, frozen=True, kw_only=True):
    """What the summary shows (``[summary]``): its metrics and the metric that ranks samples."""

    metrics: tuple[MetricName, ...] = DEFAULT_SUMMARY_METRICS
    primary: MetricName = "rms"


class CostTable(_Table, frozen=True, kw_only=True):
    """``[tune.cost]``: the cost of a gain set over the Monte Carlo population."""

    tracking: float = 1.0  # weight of the tracking term
    effort: float = 0.0  # weight of the effort term
    tracking_metric: MetricName = "rms"
    effort_metric: MetricName = "tau_rms"
    statistic: Literal[STATISTICS] = "mean"
    diverged_cost: float = 1e6  # the cost of a diverged sample


class TuneTable(_Table, frozen=True, kw_only=True):
    """``[tune]`` as written; :class:`TuneSpec` is its validated form."""

    controller: LawName | None = None  # default: the study's first controller
    # gain -> [low, high] searched
    gains: dict[str, tuple[float, float]] = msgspec.field(default_factory=dict)
    generations: int = 20
    population: int | None = None  # CMA-ES population (default 4 + 3 ln d)
    sigma: float = 0.3  # initial step, in log-gain units (or fractions of the box)
    log: bool = True  # search log-gains
    held_out: int = 64  # held-out random samples (after the tuning samples)
    cost: CostTable = CostTable()


@dataclass(frozen=True)
class TuneSpec:
    """CMA-ES over one controller's gains (``[tune]``); see :mod:`robosmc.studies.tune`.

    The cost of a gain set is ``tracking * stat(sum_j tracking_metric_j) + effort *
    stat(sum_j effort_metric_j)`` over the Monte Carlo population, ``stat`` being
    ``statistic`` (mean, p95 or max); a diverged sample costs ``diverged_cost``. The
    fields and their defaults are those of :class:`TuneTable` and :class:`CostTable`.
    """

    controller: str
    bounds: tuple[tuple[str, float, float], ...]  # (gain, low, high) searched
    start: tuple[float, ...]  # the start (the base's or the paper's gains)
    generations: int
    population: int | None
    sigma: float
    log: bool
    held_out: int
    tracking: float
    effort: float
    tracking_metric: str
    effort_metric: str
    statistic: str
    diverged_cost: float


@dataclass(frozen=True)
class StudySpec:
    """A validated study: what to run and how its rows are generated.

    Attributes
    ----------
    name : str
        The study's name.
    base : Scenario
        The base scenario (``[study] base`` with ``[base]`` applied).
    controllers : tuple of str
        The controllers; one batch per controller.
    gains : tuple of (str, tuple of (str, value))
        Gain overrides per controller.
    grid : tuple of (str, tuple)
        Dotted path and its values, in file order (full factorial, last fastest).
    samples : int
        Random samples per grid point (0: none).
    random : tuple of RandomFactor
        The random factors, in file order.
    seed : int
        Entropy of the samples' ``SeedSequence``.
    chunk_size : int or None
        Rows per Dask task (None: chosen from the worker count).
    summary : SummarySpec
    tune : TuneSpec or None
    source : Path or None
        The study file.
    """

    name: str
    base: Scenario
    controllers: tuple[str, ...]
    gains: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    samples: int = 0
    random: tuple[RandomFactor, ...] = ()
    seed: int = 0
    chunk_size: int | None = None
    summary: SummarySpec = field(default_factory=SummarySpec)
    tune: TuneSpec | None = None
    source: Path | None = None

    # ------------------------------------------------------------------ sizes

    @property
    def n_grid(self) -> int:
        """Grid points G (1 without a grid)."""
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def n_samples(self) -> int:
        """Random samples R per grid point (1 without random sampling)."""
        return max(self.samples, 1)

    @property
    def rows_per_controller(self) -> int:
        return self.n_grid * self.n_samples

    @property
    def n_rows(self) -> int:
        return len(self.controllers) * self.rows_per_controller

    @property
    def grid_paths(self) -> tuple[str, ...]:
        return tuple(p for p, _ in self.grid)

    def locate(self, row: int) -> tuple[int, int, int]:
        """``(controller index, grid point, random sample)`` of ``row``."""
        if not 0 <= row < self.n_rows:
            raise ConfigError("row", f"must be in [0, {self.n_rows}), got {row}")
        c, rest = divmod(row, self.rows_per_controller)
        g, r = divmod(rest, self.n_samples)
        return c, g, r

    def groups(self) -> list[tuple[int, int]]:
        """Row ranges ``[start, stop)`` that one batch may run together.

        A controller's rows, split where a field every scenario of a batch must share
        (:data:`SHARED_PREFIXES`) may change. Grid points vary the last path fastest: each
        block of consecutive points that spans the paths after the last shared one holds
        every shared path at one value. A grid of control rates × encoders × delays runs one
        batch per controller and rate, not one per grid point.
        """
        shared = [i for i, path in enumerate(self.grid_paths) if _is_shared(path)]
        step = self.rows_per_controller
        if shared:
            step = math.prod(len(v) for _, v in self.grid[shared[-1] + 1 :]) * self.n_samples
        return [(s, s + step) for s in range(0, self.n_rows, step)]

    # ------------------------------------------------------------------ scenarios

    def controller_base(self, controller: str) -> Scenario:
        """The base scenario with ``controller`` and its study gains."""
        over: dict[str, Any] = {"controller.name": controller}
        for name, items in self.gains:
            if name == controller:
                over.update({f"controller.{k}": v for k, v in items})
        over["name"] = f"{self.name}-{controller}"
        return with_overrides(self.base, over)

    def grid_point(self, g: int) -> dict[str, Any]:
        """The overrides of grid point ``g`` (last path varies fastest)."""
        out = {}
        for path, values in reversed(self.grid):
            g, i = divmod(g, len(values))
            out[path] = values[i]
        return dict(reversed(list(out.items())))

    def sample_seed(self, r: int) -> np.random.SeedSequence:
        """The seed of random sample ``r``: the ``r``-th child of ``SeedSequence(seed)``."""
        return np.random.SeedSequence(self.seed, spawn_key=(r,))

    def draw(self, r: int) -> dict[str, Any]:
        """The factors of random sample ``r``: ``{factor: value, "noise.seed": int}``."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(r, 0)))
        out: dict[str, Any] = {}
        for factor in self.random:
            out[factor.name] = factor.dist.sample(rng)
        noise = np.random.SeedSequence(self.seed, spawn_key=(r, 1))
        out["noise.seed"] = int(noise.generate_state(1, np.uint64)[0] >> np.uint64(1))
        return out

    def overrides(self, g: int, draw: Mapping[str, Any] | None) -> dict[str, Any]:
        """The dotted-path overrides of grid point ``g`` with the factors ``draw``."""
        return self.point_overrides(self.grid_point(g), draw)

    def point_overrides(
        self, point: Mapping[str, Any], draw: Mapping[str, Any] | None
    ) -> dict[str, Any]:
        """The overrides of a grid point given by its values (``point``) with ``draw``."""
        over = dict(point)
        if draw is None:
            return over
        base = self.base
        for name, value in draw.items():
            if name == "mass_scale":
                scale = value if isinstance(value, tuple) else (value, value)
                for i, key in enumerate(("robot.m1", "robot.m2")):
                    over[key] = float(over.get(key, getattr(base.robot, key[6:])) * scale[i])
            elif name == "q0_offset":
                q0 = over.get("initial.q0", base.initial.q0)
                off = np.broadcast_to(np.asarray(value, dtype=float), (len(q0),))
                over["initial.q0"] = tuple(float(a + b) for a, b in zip(q0, off, strict=True))
            else:
                over[name] = value
        return over

    def row_info(self, row: int) -> dict[str, Any]:
        """Everything stored about ``row`` besides its results.

        Returns
        -------
        dict
            ``row``, ``controller``, ``grid``, ``sample``, ``seed``, ``spawn_key`` (the
            sample's ``SeedSequence`` is ``SeedSequence(seed, spawn_key=(spawn_key,))``,
            -1 without random sampling), the named factors, and ``overrides`` (dotted
            path → value, including ``noise.seed``).
        """
        c, g, r = self.locate(row)
        draw = self.draw(r) if self.samples else None
        info = {
            "row": row,
            "controller": self.controllers[c],
            "grid": g,
            "sample": r,
            "seed": self.seed,
            "spawn_key": r if self.samples else -1,
            "factors": {k: v for k, v in (draw or {}).items() if k in NAMED_FACTORS},
            "overrides": self.overrides(g, draw),
        }
        return info

    def sample_scenario(self, row: int) -> Scenario:
        """The complete scenario of ``row``, for ``robosmc run`` to rerun it alone."""
        info = self.row_info(row)
        over = dict(info["overrides"])
        over["name"] = f"{self.name}-row{row}"
        return with_overrides(self.controller_base(info["controller"]), over)

    # ------------------------------------------------------------------ identity

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :attr:`fingerprint` hashes what decides the results."""
        return {
            "format": FORMAT_VERSION,
            "name": self.name,
            "controllers": {
                c: scenario_to_dict(self.controller_base(c)) for c in self.controllers
            },
            "grid": [[p, _plain(v)] for p, v in self.grid],
            "samples": self.samples,
            "random": [[f.name, f.to_dict()] for f in self.random],
            "seed": self.seed,
            "inputs": self.input_digests,
        }

    @functools.cached_property
    def input_digests(self) -> dict[str, str]:
        """SHA-256 of every file the rows read, by path (:func:`input_digests`)."""
        return input_digests(self)

    @functools.cached_property
    def fingerprint(self) -> str:
        """SHA-256 of :meth:`to_dict` minus the name: equal studies give equal rows.

        Everything that decides what row ``k`` is enters in order: the controllers' order
        (their rows' place), the grid's paths and values, the random factors, the seed, and
        the contents of every file the robot is read from (:attr:`input_digests`: the
        URDF, the MJCF with its includes and assets, their meshes), so that a study on an
        edited robot file is another study.
        """
        data = self.to_dict()
        data.pop("name")
        for scen in data["controllers"].values():
            scen.pop("name", None)
        data["controller_order"] = list(self.controllers)  # the keys above get sorted
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def metric_names(self) -> tuple[str, ...]:
        """Every metric the rows carry (NaN where a law has none, e.g. d_hat_error_rms)."""
        return ALL_METRICS

    def with_changes(self, **changes: Any) -> StudySpec:
        """A copy with fields replaced (re-validated)."""
        return validate_study(dataclasses.replace(self, **changes))


# --------------------------------------------------------------------------- input files

ROBOT_FILE_FIELDS = ("robot.urdf", "robot.mjcf", "robot.nominal_urdf")
MAX_INPUT_FILES = 10_000  # files one study's robots may read (meshes included)
_MJCF_FILE_ATTRS = ("file", "fileright", "fileleft", "fileup", "filedown", "filefront")
_MJCF_FILE_ATTRS += ("fileback",)
_MJCF_DIRS = ("meshdir", "texturedir", "assetdir")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _referenced(path: Path, root: Path, dirs: dict[str, str]) -> tuple[list[Path], list[str]]:
    """The files an MJCF or URDF file names (includes, meshes, textures, height fields),
    resolved as MuJoCo resolves them; and the names that resolve to no file."""
    import xml.etree.ElementTree as ET

    try:
        tree = ET.parse(path).getroot()
    except (ET.ParseError, OSError, RecursionError):
        return [], []  # the loader said why, or will
    for compiler in tree.iter("compiler"):
        dirs.update({k: compiler.get(k) for k in _MJCF_DIRS if compiler.get(k)})
    found: list[Path] = []
    missing: list[str] = []
    for element in tree.iter():
        names = [element.get(a) for a in ("filename", *_MJCF_FILE_ATTRS)]
        for name in (n for n in names if n):
            rest = name.removeprefix("file://")
            if rest.startswith("package://"):  # a ROS package: look in the folders above
                below = rest.removeprefix("package://").partition("/")[2]
                bases = [folder for folder in path.parents]
                rest = below
            else:
                bases = [root / dirs[d] for d in _MJCF_DIRS if d in dirs]
                bases += [root, path.parent]
            candidates = [Path(rest)] if Path(rest).is_absolute() else [b / rest for b in bases]
            hit = next((c for c in candidates if c.is_file()), None)
            if hit is None:
                missing.append(name)
            else:
                found.append(hit.resolve())
    return found, missing


def robot_files(robot: Any) -> list[Path]:
    """The files a robot section is read from: its URDF or MJCF and what they include."""
    from robosmc.robots.pinocchio_robot import example_urdf_path

    paths = [getattr(robot, k[6:], "") for k in ROBOT_FILE_FIELDS]
    files = [Path(p) for p in paths if p]
    if getattr(robot, "example", ""):
        files.append(example_urdf_path(robot.example))
    return files


def input_digests(spec: StudySpec) -> dict[str, str]:
    """SHA-256 of every file the rows of ``spec`` read, by absolute path.

    The robot files of each controller's base and of each grid value of
    :data:`ROBOT_FILE_FIELDS` or ``robot.example``, then, transitively, what they name:
    an MJCF's ``<include>`` files and assets (meshes, textures, height fields, skins, under
    its ``<compiler>`` folders), a URDF's meshes (``package://`` looked up in the folders
    above it). A name that resolves to no file enters as ``"missing"``. The shipped
    files (the paper's arm) are part of the package and do not enter.

    Raises
    ------
    ConfigError
        Naming ``robot``, for a study whose robots read more than :data:`MAX_INPUT_FILES`
        files.
    """
    starts: list[Path] = []
    for c in spec.controllers:
        starts += robot_files(spec.controller_base(c).robot)
    for path, values in spec.grid:
        if path in (*ROBOT_FILE_FIELDS, "robot.example"):
            for v in values:
                if v:
                    starts += robot_files(with_overrides(spec.base, {path: v}).robot)
    out: dict[str, str] = {}
    for start in starts:
        start = start.resolve()
        root, dirs = start.parent, {}
        queue = [start]
        while queue:
            file = queue.pop()
            if str(file) in out:
                continue
            if len(out) >= MAX_INPUT_FILES:
                raise ConfigError(
                    "robot", f"the robot files name more than {MAX_INPUT_FILES} files"
                )
            try:
                out[str(file)] = _sha256(file)
            except OSError:
                out[str(file)] = "missing"
                continue
            if file.suffix.lower() in (".xml", ".mjcf", ".urdf", ".xacro"):
                found, missing = _referenced(file, root, dirs)
                queue += found
                for name in missing:
                    out.setdefault(f"{file}: {name}", "missing")
    return dict(sorted(out.items()))


# --------------------------------------------------------------------------- parsing


class StudyTable(_Table, frozen=True, kw_only=True):
    """``[study]``: the study's name, base scenario, controllers and seed."""

    name: str = "study"
    base: str = "paper"  # "paper" (the shipped paper.toml) or a scenario file
    controllers: LawName | tuple[LawName, ...] | None = None  # default: the base's law
    seed: int = 0  # entropy of numpy.random.SeedSequence
    chunk_size: int | None = None  # rows per Dask task (default: from the worker count)


class StudyFile(_Table, frozen=True, kw_only=True):
    """A study file as it is written (see the module docstring)."""

    study: StudyTable = StudyTable()
    # overrides of the base scenario, by section
    base: dict[str, Any] = msgspec.field(default_factory=dict)
    # gains per controller
    gains: dict[str, dict[str, GainValue]] = msgspec.field(default_factory=dict)
    grid: dict[str, Any] = msgspec.field(default_factory=dict)  # dotted path -> array of values
    # samples, and dotted path or named factor -> distribution
    random: dict[str, Any] = msgspec.field(default_factory=dict)
    summary: SummarySpec = SummarySpec()
    tune: TuneTable | None = None


def study_json_schema() -> dict[str, Any]:
    """The JSON Schema of a study file (what ``robosmc schema study`` prints).

    It accepts every file ``robosmc sweep``, ``robosmc tune`` (a ``[tune]`` table) and
    ``robosmc hardware`` read; the loader's rules beyond types (paths that exist, sizes)
    are :func:`validate_study`'s.
    """
    schema = json_schema(
        StudyFile,
        title="robosmc study file",
        description="A study TOML file of robosmc (robosmc sweep, tune, hardware).",
    )
    (dist,), defs = msgspec.json.schema_components([DistributionTable])
    schema["$defs"].update(defs)
    names = list(law_names())
    for table, key in (("StudyTable", "controllers"), ("TuneTable", "controller")):
        prop = schema["$defs"][table]["properties"]
        prop[key] = _law_enum(prop[key], names)
    schema["$defs"]["StudyFile"]["properties"]["random"] = {
        "type": "object",
        "properties": {"samples": {"type": "integer", "minimum": 0}},
        "additionalProperties": {"anyOf": [dist, {"type": "object"}]},
    }
    return schema


def _law_enum(node: Any, names: list[str]) -> Any:
    """``node`` of a schema with every ``{"type": "string"}`` an enum of law names."""
    if isinstance(node, dict):
        if node.get("type") == "string":
            return {"enum": names}
        return {k: _law_enum(v, names) for k, v in node.items()}
    if isinstance(node, list):
        return [_law_enum(v, names) for v in node]
    return node


def _flatten(where: str, data: Mapping[str, Any], leaf) -> list[tuple[str, Any]]:
    """(dotted path, value) pairs of nested tables; ``leaf(value)`` says where to stop."""
    out = []
    for key, value in data.items():
        path = _dotted(where, [key])  # "", a newline: quoted
        if isinstance(value, Mapping) and not leaf(value):
            out += _flatten(path, value, leaf)
        else:
            out.append((path, value))
    return out


def _valid_paths(base: Scenario, controllers: Sequence[str]) -> list[str]:
    names: list[str] = []
    for c in controllers:
        names += [n for n in gains_class(c).names() if n not in names]
    return field_paths(base) + [f"controller.{n}" for n in names]


def _check_path(where: str, path: str, valid: Sequence[str], controllers: Sequence[str]) -> None:
    if path == "controller.name":
        raise ConfigError(
            f"{where}.{path}", "the controllers are set by [study] controllers, not here"
        )
    if path in valid:
        if path.startswith("controller."):
            lacking = [c for c in controllers if path[11:] not in gains_class(c).names()]
            if lacking:
                raise ConfigError(
                    f"{where}.{path}", f"controller {lacking[0]!r} has no gain {path[11:]!r}"
                )
        return
    raise ConfigError(f"{where}.{path}", f"unknown parameter path{did_you_mean(path, valid)}")


def _table(where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(where, f"must be a table, got {value!r}")
    return value


def _base_scenario(ref: str, base_table: Mapping[str, Any], root: Path | None) -> Scenario:
    if ref == "paper":
        # The shipped paper.toml's run of the proposed law: every default of a Scenario is
        # the paper's (tests/test_config.py holds Scenario() equal to that file's run).
        base = Scenario()
    else:
        path = Path(ref)
        if not path.is_absolute() and root is not None:
            path = root / path
        try:
            base = load_scenario(path)
        except ConfigError as exc:
            raise _rewrap("study.base", exc) from None
    if not base_table:
        return base
    data = scenario_to_dict(base)
    for section, table in base_table.items():
        if section == "name":
            data["name"] = table
            continue
        if section not in data:
            raise _unknown("base", section, list(data))
        table = _table(f"base.{section}", table)
        tag = DEFAULT_TAGS.get(section, ("",))[0]
        if tag and tag in table and table[tag] != data[section][tag]:  # a new law or robot kind
            data[section] = {}
        data[section].update(table)
    try:
        return scenario_from_dict(data)
    except ConfigError as exc:
        raise _rewrap("base", exc) from None


def _int(where: str, value: int, low: int = 0) -> int:
    if value < low:
        raise ConfigError(where, f"must be an integer >= {low}, got {value!r}")
    check_int(where, value, low)
    return value


def _number(where: str, value: float, low: float = -math.inf, strict: bool = False) -> float:
    if not math.isfinite(value):
        raise ConfigError(where, f"must be a finite number, got {value!r}")
    if value < low or (strict and value == low):
        raise ConfigError(where, f"must be {'>' if strict else '>='} {low}, got {value!r}")
    return float(value)


def _field_size(base: Scenario, path: str) -> int | None:
    section, key = path.split(".", 1)
    if section == "controller":
        value = base.controller.gains.as_dict().get(key)
    else:
        value = getattr(getattr(base, section), key, None)
    return len(value) if isinstance(value, tuple) else None


def _real_valued(typ: Any) -> bool:
    """Whether a field of type ``typ`` holds real numbers (a float, or an array of them)."""
    info = msgspec.inspect.type_info(typ)
    members = info.types if isinstance(info, msgspec.inspect.UnionType) else (info,)
    return all(
        isinstance(m, msgspec.inspect.FloatType | msgspec.inspect.NoneType)
        or isinstance(getattr(m, "item_type", None), msgspec.inspect.FloatType)
        for m in members
    )


def _parse_random(data: Mapping[str, Any], base: Scenario, valid, controllers):
    data = dict(data)
    samples = convert(data.pop("samples", 0), int, "random.samples")
    samples = _int("random.samples", samples)
    factors = []
    keys = DistributionTable.__struct_fields__

    def is_dist(table: Mapping[str, Any]) -> bool:  # a table of values, not of tables
        return any(k in table for k in keys) or not any(
            isinstance(v, Mapping) for v in table.values()
        )

    for path, value in _flatten("", data, is_dist):
        where = f"random.{path}"
        if not isinstance(value, Mapping):
            example = "{ low = 0.8, high = 1.2 }"
            raise ConfigError(where, f"must be a distribution table like {example}, got {value!r}")
        table = convert(value, DistributionTable, where)
        if path == "mass_scale" and base.robot.kind != "two_link":
            raise ConfigError(where, "scales the two-link arm's masses; this robot has none")
        if path in NAMED_FACTORS:
            size = 2 if (path == "mass_scale" and table.per_link) else None
            if path == "q0_offset":
                size = robot_dof(base.robot)
        else:
            _check_path("random", path, valid, controllers)
            if _is_shared(path):
                raise ConfigError(
                    where, "is shared by every scenario of a batch and cannot be random; grid it"
                )
            if not _real_valued(field_type(base, path)):
                raise ConfigError(where, "is not a real-valued field and cannot be random")
            size = _field_size(base, path)
        if table.per_link and path != "mass_scale":
            raise ConfigError(f"{where}.per_link", "only mass_scale takes per_link = true/false")
        dist = _distribution(where, table, size, base)
        factors.append(RandomFactor(path, dist, table.per_link))
    names = [f.name for f in factors]
    for a, b in (
        ("mass_scale", "robot.m1"),
        ("mass_scale", "robot.m2"),
        ("q0_offset", "initial.q0"),
    ):
        if a in names and b in names:
            raise ConfigError(f"random.{b}", f"is already set by random.{a}")
    if factors and samples == 0:
        raise ConfigError("random.samples", "must be >= 1 when random factors are given")
    return samples, tuple(factors)


def _normalize(base: Scenario, path: str, value: Any) -> Any:
    """One stable type per field (so every chunk's columns agree): the field's own type
    (ints of float fields become floats, arrays tuples), or ``value`` as it is when it does
    not fit (the scenario's check then names it)."""
    typ = field_type(base, path)
    if typ is None:
        return value
    try:
        return msgspec.convert(value, typ)
    except msgspec.ValidationError:
        return value


def _parse_grid(data: Mapping[str, Any], base: Scenario, valid, controllers) -> tuple:
    grid = []
    for path, values in _flatten("", data, lambda v: False):
        where = f"grid.{path}"
        _check_path("grid", path, valid, controllers)
        if not isinstance(values, list):
            raise ConfigError(where, f"must be an array of values, got {values!r}")
        if not values:
            raise ConfigError(where, "empty grid: give at least one value")
        grid.append((path, tuple(_normalize(base, path, v) for v in values)))
    return tuple(grid)


def _check_summary(summary: SummarySpec, controllers) -> SummarySpec:
    if not summary.metrics:
        raise ConfigError("summary.metrics", "must be a non-empty array of metric names")
    if summary.primary == "d_hat_error_rms" and not all(HAS_ESTIMATE[c] for c in controllers):
        raise ConfigError("summary.primary", "d_hat_error_rms exists for stismc only")
    return summary


def _parse_tune(t: TuneTable, base: Scenario, controllers: Sequence[str]) -> TuneSpec:
    controller = t.controller or controllers[0]
    if controller not in law_names():
        raise ConfigError("tune.controller", choice_message(controller, law_names()))
    cls = gains_class(controller)
    start_gains = (
        base.controller.gains if base.controller.name == controller else cls()
    ).as_dict()
    if not t.gains:
        raise ConfigError("tune.gains", "name at least one gain and its bounds, k1 = [0.5, 10]")
    bounds, start = [], []
    for name, (low, high) in t.gains.items():
        where = f"tune.gains.{name}"
        if name not in cls.names():
            raise _unknown("tune.gains", name, cls.names())
        low, high = _number(where, low), _number(where, high)
        if not low < high:
            raise ConfigError(where, f"bad bounds: low {low} must be < high {high}")
        if t.log and low <= 0.0:
            raise ConfigError(where, "bounds must be > 0 for a log-gain search (or log = false)")
        x0 = start_gains[name]
        if isinstance(x0, tuple):
            raise ConfigError(where, "the start gain is per joint; tune scalar gains only")
        if not low <= x0 <= high:
            raise ConfigError(where, f"the start gain {x0} lies outside [{low}, {high}]")
        for v in (low, high):
            try:
                cls(**{**start_gains, name: v})
            except ValueError as exc:
                raise ConfigError(where, str(exc)) from None
        bounds.append((name, low, high))
        start.append(float(x0))
    cost = t.cost
    tracking = _number("tune.cost.tracking", cost.tracking, 0.0)
    effort = _number("tune.cost.effort", cost.effort, 0.0)
    if tracking == 0.0 and effort == 0.0:
        raise ConfigError("tune.cost", "tracking and effort weights are both 0")
    population = t.population
    if population is not None:
        population = _int("tune.population", population, 2)
    return TuneSpec(
        controller=controller,
        bounds=tuple(bounds),
        start=tuple(start),
        generations=_int("tune.generations", t.generations, 1),
        population=population,
        sigma=_number("tune.sigma", t.sigma, 0.0, strict=True),
        log=t.log,
        held_out=_int("tune.held_out", t.held_out, 1),
        tracking=tracking,
        effort=effort,
        tracking_metric=cost.tracking_metric,
        effort_metric=cost.effort_metric,
        statistic=cost.statistic,
        diverged_cost=_number("tune.cost.diverged_cost", cost.diverged_cost, 0.0),
    )


def study_from_dict(data: Mapping[str, Any], root: str | Path | None = None) -> StudySpec:
    """Build and validate a :class:`StudySpec` from a parsed study file.

    Parameters
    ----------
    data : mapping
        The study file as :mod:`tomllib` parses it.
    root : str or Path, optional
        Folder that relative paths (``[study] base``) are relative to.

    Raises
    ------
    ConfigError
        Naming the field (dotted path) for anything invalid: an unknown key or parameter
        path (with the closest valid one), an empty grid, bad bounds, a grid value or a
        sampled range the scenario rejects.
    """
    check_data(_table("", data))
    f = convert(data, StudyFile)
    study = f.study
    check_name("study.name", study.name)
    root = Path(root) if root is not None else None
    base = _base_scenario(study.base, f.base, root)
    if not study.name:
        raise ConfigError("study.name", f"must be a non-empty string, got {study.name!r}")

    controllers = study.controllers or (base.controller.name,)
    if isinstance(controllers, str):
        controllers = (controllers,)
    if study.controllers == ():
        raise ConfigError("study.controllers", "must be a non-empty array of controller names")
    if len(set(controllers)) != len(controllers):
        raise ConfigError("study.controllers", "names a controller twice")
    for c in controllers:
        if c not in law_names():
            raise ConfigError("study.controllers", choice_message(c, law_names()))

    gains = []
    for c, table in f.gains.items():
        if c not in controllers:
            raise ConfigError(
                _dotted("gains", [c]), f"{c!r} is not one of the study's controllers"
            )
        gains.append((c, tuple((k, _plain(v)) for k, v in table.items())))

    valid = _valid_paths(base, controllers)
    grid = _parse_grid(f.grid, base, valid, controllers)
    samples, factors = _parse_random(f.random, base, valid, controllers)
    seed = _int("study.seed", study.seed)
    if seed > MAX_SEED:
        raise ConfigError("study.seed", f"must be < 2**63, got {seed}")
    chunk = study.chunk_size
    if chunk is not None:
        chunk = _int("study.chunk_size", chunk, 1)
    summary = _check_summary(f.summary, controllers)
    tune = None
    if f.tune is not None:
        if grid:
            raise ConfigError("grid", "a tune study has no [grid]: its population is [random]")
        tune = _parse_tune(f.tune, base, controllers)
        controllers = (tune.controller,)
    spec = StudySpec(
        name=study.name,
        base=base,
        controllers=tuple(controllers),
        gains=tuple(gains),
        grid=grid,
        samples=samples,
        random=factors,
        seed=seed,
        chunk_size=chunk,
        summary=summary,
        tune=tune,
        source=None,
    )
    return validate_study(spec)


def _rejection(
    bases: Mapping[str, Scenario], over: Mapping[str, Any]
) -> tuple[str, ConfigError] | None:
    """The first controller whose base refuses ``over``, and why (None: every one takes it)."""
    for c, base in bases.items():
        try:
            with_overrides(base, over)
        except ConfigError as exc:
            return c, exc
    return None


def _reason(exc: ConfigError) -> str:
    return str(exc).removeprefix(f"{exc.field}: ")


def _axis_points(spec: StudySpec) -> list[dict[str, Any]]:
    """Every grid point when there are at most :data:`FULL_GRID_CHECK`, else the axes: grid
    point 0 and, for each path, each of its values with the other paths at their first."""
    if spec.n_grid <= FULL_GRID_CHECK:
        return [spec.grid_point(g) for g in range(spec.n_grid)]
    first = spec.grid_point(0)
    points = [first]
    for path, values in spec.grid:
        points += [{**first, path: v} for v in values[1:]]
    return points


def normal_reach(n_draws: int) -> float:
    """The ``z`` such that ``n_draws`` normal draws all lie within ``mean ± z std`` but with
    probability :data:`NORMAL_MISS` (a union bound over the draws)."""
    return -statistics.NormalDist().inv_cdf(NORMAL_MISS / (2 * max(n_draws, 1)))


def _extremes(dist: Distribution, z: float) -> list[Any]:
    """The values that bound every draw of ``dist`` (componentwise; see :func:`normal_reach`)."""
    if dist.kind == "choice":
        return list(dict.fromkeys(dist.values))
    if dist.kind == "uniform":
        low, high = np.asarray(dist.low), np.asarray(dist.high)
    else:
        mean, std = np.asarray(dist.mean), np.asarray(dist.std)
        low, high = mean - z * std, mean + z * std
    shape = (1,) if dist.size is None else (dist.size,)
    out = []
    for v in (low, high):
        v = np.broadcast_to(v, shape)
        out.append(float(v[0]) if dist.size is None else tuple(float(x) for x in v))
    return out


def _max_steps(spec: StudySpec) -> int:
    """The most plant steps of one row (the grid may vary ``sim.t_final`` and ``sim.dt``)."""
    grid = dict(spec.grid)
    t_final = max(grid.get("sim.t_final", (spec.base.sim.t_final,)))
    dt = min(grid.get("sim.dt", (spec.base.sim.dt,)))
    return max(1, round(t_final / dt))


def check_size(spec: StudySpec) -> None:
    """Refuse a study beyond the limits of :mod:`robosmc.limits`, in O(parameters).

    The rows (:data:`~robosmc.limits.MAX_ROWS`), the plant steps of the whole study
    (:data:`~robosmc.limits.MAX_STUDY_STEPS`) and the memory of the rows' descriptions and
    table (:data:`ROW_BYTES` each) while it runs; a tune study counts its runs per
    generation and over every generation.

    Raises
    ------
    ConfigError
        Naming the field that makes the study large and the estimate.
    """
    steps = _max_steps(spec)
    n_c, G, R = len(spec.controllers), spec.n_grid, spec.n_samples
    if spec.tune is None:
        field = "random.samples" if R >= G else "grid"
        rows = spec.n_rows
        laws = f"{n_c} controller{'s' if n_c > 1 else ''}"
        what = f"{laws} × {count_text(G)} grid points × {count_text(R)} samples"
        check_count(field, rows, MAX_ROWS, f"{what} = {count_text(rows)} rows")
        check_count(
            field,
            rows * steps,
            MAX_STUDY_STEPS,
            f"{count_text(rows)} rows × {count_text(steps)} steps = "
            f"{count_text(rows * steps)} plant steps in the study",
        )
        check_memory(field, rows * ROW_BYTES, f"a study of {count_text(rows)} rows")
        return
    t = spec.tune
    population = t.population or default_population(len(t.bounds))
    per_gen = population * spec.samples
    field = "tune.population" if population > spec.samples else "random.samples"
    what = f"tune.population {count_text(population)} × {count_text(spec.samples)} samples"
    check_count(field, per_gen, MAX_ROWS, f"{what} = {count_text(per_gen)} runs per generation")
    check_count("tune.held_out", t.held_out, MAX_ROWS, f"{count_text(t.held_out)} held-out runs")
    runs = t.generations * per_gen + spec.samples + 2 * t.held_out
    field = "tune.generations" if t.generations > max(population, spec.samples) else field
    check_count(
        field,
        runs * steps,
        MAX_STUDY_STEPS,
        f"{count_text(runs)} runs × {count_text(steps)} steps = "
        f"{count_text(runs * steps)} plant steps in the study",
    )
    check_memory(
        field, max(per_gen, t.held_out) * ROW_BYTES, f"{count_text(per_gen)} runs per generation"
    )


def default_population(dim: int) -> int:
    """CMA-ES's default population for ``dim`` gains, ``4 + floor(3 ln dim)`` (cmaes')."""
    return 4 + math.floor(3 * math.log(max(dim, 1)))


def validate_study(spec: StudySpec) -> StudySpec:
    """Check, before any work, that the study fits the limits and its rows are valid scenarios.

    In O(parameters), whatever the number of rows: each controller's base; every grid point
    (or, beyond :data:`FULL_GRID_CHECK` points, each value of each grid path with the other
    paths at their first value); the size (:func:`check_size`); and the values that bound
    every sample's draw of each random factor, passed through
    :func:`~robosmc.config.with_overrides` — the low and high of a uniform, each choice,
    ``mean ± z std`` of a normal (``z`` from :func:`normal_reach` for the study's draws) —
    where a named factor acts on every grid value of its field. The scenario's own checks
    apply (masses > 0, noise std >= 0, gamma in (1, 2), ...). Returns ``spec``.
    """
    if spec.n_rows == 0:  # pragma: no cover - every size is >= 1
        raise ConfigError("study", "expands to no rows")
    bases = {}
    for c in spec.controllers:
        try:
            bases[c] = spec.controller_base(c)
        except ConfigError as exc:
            raise _rewrap(f"gains.{c}", exc) from None
    for point in _axis_points(spec):
        if bad := _rejection(bases, point):
            c, exc = bad
            raise ConfigError(
                f"grid.{exc.field}" if exc.field else "grid",
                f"value {point.get(exc.field)!r} rejected for {c}: {_reason(exc)}",
            )
    check_size(spec)
    if not spec.samples:
        return spec
    n_draws = spec.samples + (spec.tune.held_out if spec.tune else 0)
    z = normal_reach(n_draws)
    first = spec.grid_point(0)
    grid = dict(spec.grid)
    cases: list[list[tuple[dict[str, Any], str]]] = []  # per factor: (overrides, note)
    for factor in spec.random:
        derived = [p for p, origin in DERIVED_FROM.items() if origin == factor.name]
        points = [first] + [{**first, p: v} for p in derived for v in grid.get(p, ())]
        note = f" (mean ± {z:.3g} std, the reach of {n_draws} draws)"
        note = note if factor.dist.kind == "normal" else ""
        cases.append(
            [
                ({path: over[path]}, note)
                for value in _extremes(factor.dist, z)
                for point in points
                for over in (spec.point_overrides(point, {factor.name: value}),)
                for path in derived or [factor.name]
            ]
        )
    # Every factor at its i-th bounding value at once: one check per value for them all.
    width = max((len(c) for c in cases), default=0)
    merged = [
        {k: v for c in cases for k, v in c[min(i, len(c) - 1)][0].items()} for i in range(width)
    ]
    if all(_rejection(bases, over) is None for over in merged):
        return spec
    for factor, factor_cases in zip(spec.random, cases, strict=True):  # which one, then?
        for over, note in factor_cases:
            if bad := _rejection(bases, over):
                c, exc = bad
                ((path, value),) = over.items()
                raise ConfigError(
                    f"random.{factor.name}",
                    f"gives {path} = {value!r}{note}, rejected for {c}: {_reason(exc)}",
                )
    return spec


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study TOML file (see the module docstring for its format).

    Raises
    ------
    ConfigError
        For a missing file, TOML that does not parse, or anything invalid — before any
        work starts.
    """
    path = Path(path)
    data = read_toml(path, "study")
    spec = study_from_dict(data, root=path.parent)
    return dataclasses.replace(spec, source=path)

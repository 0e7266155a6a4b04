"""The loop's inputs, defined once: typed records, packed from a scenario, used by every driver.

:func:`robosmc.sim.loop.advance` takes its inputs as a handful of records (numba compiles
``NamedTuple`` records as plain structs, so grouping costs nothing at run time):

==============  ==========================================================================
``law``, ``P``  the law's id (a compile-time constant in batches) and its packed gains (n, P)
:class:`Plant`  the true and the nominal robot, the initial state, the divergence bound
:class:`Signals` the reference and the external torque (and their per-block tables)
:class:`Grid`   the time grid and the control period
:class:`Sensing` what the controller measures (noise on q and dq)
:class:`Actuation` what happens to the commanded torque (low-pass filter, saturation)
:class:`State`  the per-run state carried from sample to sample (and scratch)
:class:`Record` the decimated trace buffer
==============  ==========================================================================

:func:`pack` turns a :class:`~robosmc.config.Scenario` into :class:`RunInputs` (the
run-constant records); :func:`new_state` and :func:`new_record` allocate the buffers. The
single-run drivers, the batched engine and the Pinocchio door loop all build their calls
here. Adding an input to the loop means adding a field to one record here, filling it in
:func:`pack`, and reading it in the kernel; the batched engine carries each record field
through :func:`stack_inputs`.

The conventions of the time grid and the sampling are those of ``docs/model.md`` §4.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from robosmc.config import DQ_ESTIMATORS, Scenario, per_joint
from robosmc.control.laws import STATE_WIDTH, law_id
from robosmc.metrics import ACC_WIDTH, chatter_pole, first_scored_index
from robosmc.references import REFERENCE_KINDS
from robosmc.rng import RNG_STATE_SIZE, rng_state
from robosmc.robots.base import Array
from robosmc.robots.build import build_robots
from robosmc.robots.two_link import TwoLinkArm
from robosmc.sim.loop import HINT_NONE, N_RECORDED, work_rows
from robosmc.sim.stages import FRICTION_ROWS, SLOTS, levant_gains, lowpass_gain

NO_JOINTS = np.zeros(0)  # a per-joint field of a stage that is off
NO_FRICTION = np.zeros((FRICTION_ROWS, 0))
NO_LEVANT = np.ones(3)
DQ_EXACT_WEIGHTS = np.eye(len(DQ_ESTIMATORS))[0]


class Plant(NamedTuple):
    """The robots of a run, where it starts, and the plant's joint friction.

    ``robot_true`` / ``robot_nom`` are the analytic arm's packed parameters in compiled
    code, or (readable path, door loop) robot objects or placeholders. ``friction`` is the
    table (5, n) of :func:`robosmc.sim.stages.friction_torque` (docs/model.md §7).
    """

    robot_true: Any
    robot_nom: Any
    q0: Array  # (n,) [rad]
    dq0: Array  # (n,) [rad/s]
    bound: float  # |q| or |dq| beyond this stop the run
    friction: Array = NO_FRICTION  # (5, n): b, f_c, f_s, 1/v_s, 1/v_eps (robosmc.sim.stages)
    has_friction: bool = False  # False: friction is not evaluated (the table may be empty)


class Signals(NamedTuple):
    """The reference (``robosmc.references``) and the external torque table (n, K, 3).

    ``ref_tab`` (3, n, rows) and ``dist_tab`` (2, n, rows) hold precomputed values for the
    samples of one block, sample last so that the loops filling them vectorize (no rows:
    evaluate inline).
    """

    ref_kind: int
    ref_offset: Array
    ref_terms: Array
    dist_terms: Array
    ref_tab: Array
    dist_tab: Array


class Grid(NamedTuple):
    """``t_k = k dt``, ``k = 0 … n_steps``; the law runs every ``control_every`` samples."""

    dt: float
    n_steps: int
    control_every: int
    first_scored: int  # first sample whose estimate error counts in the metrics
    chatter_pole: float = 0.0  # the chatter_hf high-pass pole (robosmc.metrics.chatter_pole)


class Sensing(NamedTuple):
    """What the controller measures (:func:`robosmc.sim.stages.measure`, docs/model.md §7).

    q and dq plus Gaussian noise of these std; with ``on``, an encoder, a delay and a dq
    estimator after it.
    """

    noise_std: Array  # [q_std, dq_std]
    on: bool = False  # False: the measurement is q, dq plus noise (the fields below unused)
    resolution: Array = NO_JOINTS  # (n,) [rad] encoder step 2 pi / counts, 0: ideal
    delay: int = 0  # [control samples]
    dq_weights: Array = DQ_EXACT_WEIGHTS  # (4,) one-hot: the dq estimator (DQ_ESTIMATORS)
    lowpass: float = 0.0  # the "filtered" estimator's low-pass gain a
    levant: Array = NO_LEVANT  # (3,) Levant's gains (robosmc.sim.stages.levant_gains)
    rows: int = SLOTS  # the delay lines' rows in use, > delay (robosmc.sim.stages)
    # True: draw the noise even where its std is 0 (and add nothing): the batched engine's
    # lanes, whose draws are then the same in every lane, not stores under a mask.
    draw_always: bool = False


class Actuation(NamedTuple):
    """What becomes of the commanded torque (:func:`robosmc.sim.stages.actuate`): transport
    delay, motor lag, rate limit, saturation (docs/model.md §7)."""

    tau_max: Array  # (n,) [N m], inf for none
    filter_alpha: float  # the motor lag's pole per control period, exp(-T_c / T_m) (0: none)
    on: bool = False  # False: no delay and no rate limit (the fields below unused)
    delay: int = 0  # [control samples]
    rate_step: Array = NO_JOINTS  # (n,) [N m] largest change per control sample, rho T_c
    rows: int = SLOTS  # the delay line's rows in use, > delay (robosmc.sim.stages)


class State(NamedTuple):
    """Per-run state carried from sample to sample, and the loop's scratch.

    ``rng`` the noise generator (:mod:`robosmc.rng`), ``acc`` (n, ACC_WIDTH) the metrics'
    running sums, ``work`` (work_rows(n), n) the loop's rows (:mod:`robosmc.sim.loop`), ``aux``
    (n, 2) the law's [s, d_hat], ``z`` (2, n, 3) the law's state and its next value.
    """

    rng: Array
    acc: Array
    work: Array
    aux: Array
    z: Array


class Record(NamedTuple):
    """Every ``every``-th sample of :data:`~robosmc.sim.loop.RECORDED` into ``rec``.

    ``rec`` is (R, N_RECORDED, n): one sample's signals are contiguous; R = 0 keeps none.
    """

    every: int
    rec: Array


EMPTY_REF_TABLE = np.zeros((3, 1, 0))
EMPTY_DIST_TABLE = np.zeros((2, 1, 0))


@dataclass(frozen=True)
class RunInputs:
    """The run-constant inputs of :func:`~robosmc.sim.loop.advance`, packed from a scenario."""

    law: int
    P: Array
    plant: Plant
    signals: Signals
    grid: Grid
    sensing: Sensing
    actuation: Actuation
    seed: int

    @property
    def n(self) -> int:
        """Degrees of freedom."""
        return int(self.plant.q0.shape[0])

    def replace(self, **fields: Any) -> RunInputs:
        """A copy with record fields replaced by name (``tau_max=…``, ``robot_true=…``)."""
        records: dict[str, Any] = {}
        top: dict[str, Any] = {}
        for name, value in fields.items():
            for rec_name in ("plant", "signals", "grid", "sensing", "actuation"):
                rec = getattr(self, rec_name)
                if name in rec._fields:
                    records.setdefault(rec_name, {})[name] = value
                    break
            else:
                if name not in ("law", "P", "seed"):
                    raise TypeError(f"RunInputs has no field {name!r}")
                top[name] = value
        new = {k: getattr(self, k)._replace(**v) for k, v in records.items()}
        return RunInputs(**{**self.__dict__, **new, **top})


def pack(scenario: Scenario, robots: tuple[Any, Any] | None = None) -> RunInputs:
    """Pack ``scenario`` into the records of :func:`~robosmc.sim.loop.advance`.

    Parameters
    ----------
    scenario : Scenario
        The run.
    robots : (true, nominal), optional
        The robots, if already built (default: built from ``scenario.robot``). The analytic
        arm enters as its packed parameter vector (what the compiled loop takes); any other
        robot as the object itself (what the readable loop and the door loop take).
    """
    true, nominal = build_robots(scenario.robot) if robots is None else robots
    n = true.n
    packed = isinstance(true, TwoLinkArm)
    sim = scenario.sim
    dist = np.array(scenario.disturbance.terms, dtype=float).reshape(n, -1, 3)
    dist[:, :, 0] *= scenario.disturbance.amplitude_scale
    dist[:, :, 1] *= scenario.disturbance.frequency_scale
    ref = scenario.reference
    tau_max = np.full(n, np.inf) if sim.tau_max is None else np.array(sim.tau_max, dtype=float)
    t_control = sim.dt * sim.control_every
    motor_tc = scenario.actuation.motor_tc
    motor_tc = sim.tau_filter_tc if motor_tc is None else motor_tc
    alpha = 0.0 if motor_tc is None else math.exp(-t_control / motor_tc)
    return RunInputs(
        law=law_id(scenario.controller.name),
        P=scenario.controller.gains.to_array(n),
        plant=Plant(
            robot_true=true.packed.copy() if packed else true,
            robot_nom=nominal.packed.copy() if packed else nominal,
            q0=np.array(scenario.initial.q0, dtype=float),
            dq0=np.array(scenario.initial.dq0, dtype=float),
            bound=float(sim.state_bound),
            **_friction(scenario, n),
        ),
        signals=Signals(
            ref_kind=REFERENCE_KINDS[ref.kind],
            ref_offset=np.array(ref.offset, dtype=float),
            ref_terms=np.array(ref.terms, dtype=float).reshape(n, -1, 3),
            dist_terms=np.ascontiguousarray(dist),
            ref_tab=EMPTY_REF_TABLE,
            dist_tab=EMPTY_DIST_TABLE,
        ),
        grid=Grid(
            dt=float(sim.dt),
            n_steps=int(sim.n_steps),
            control_every=int(sim.control_every),
            first_scored=first_scored_index(sim.dt),
            chatter_pole=chatter_pole(sim.chatter_cutoff, sim.dt),
        ),
        sensing=_sensing(scenario, n, t_control),
        actuation=_actuation(scenario, n, t_control, tau_max, alpha),
        seed=int(scenario.noise.seed),
    )


def _friction(scenario: Scenario, n: int) -> dict[str, Any]:
    """The plant's friction table (5, n) of docs/model.md §7 and whether it is on."""
    f = scenario.friction
    coulomb = per_joint(f.coulomb, n) * f.scale
    breakaway = coulomb if f.breakaway is None else per_joint(f.breakaway, n) * f.scale
    table = np.stack(
        [
            per_joint(f.viscous, n) * f.scale,
            coulomb,
            breakaway,
            1.0 / per_joint(f.stribeck_velocity, n),
            1.0 / per_joint(f.smoothing_velocity, n),
        ]
    )
    return {"friction": table, "has_friction": bool(np.any(table[:3] != 0.0))}


def _sensing(scenario: Scenario, n: int, t_control: float) -> Sensing:
    m = scenario.sensing
    counts = per_joint(m.encoder_counts, n)
    resolution = np.where(counts > 0, 2.0 * np.pi / np.where(counts > 0, counts, 1.0), 0.0)
    estimator = DQ_ESTIMATORS.index(m.dq_estimator)
    return Sensing(
        noise_std=np.array([scenario.noise.q_std, scenario.noise.dq_std], dtype=float),
        on=bool(np.any(resolution > 0.0) or m.delay > 0 or estimator != 0),
        resolution=resolution,
        delay=int(m.delay),
        dq_weights=np.eye(len(DQ_ESTIMATORS))[estimator],
        lowpass=lowpass_gain(t_control, m.dq_cutoff),
        levant=levant_gains(m.levant_lipschitz),
    )


def _actuation(
    scenario: Scenario, n: int, t_control: float, tau_max: Array, alpha: float
) -> Actuation:
    a = scenario.actuation
    rate = np.full(n, np.inf) if a.rate_limit is None else per_joint(a.rate_limit, n)
    return Actuation(
        tau_max=tau_max,
        filter_alpha=alpha,
        on=bool(a.delay > 0 or a.rate_limit is not None),
        delay=int(a.delay),
        rate_step=rate * t_control,
    )


def new_state(n: int, seed: int = 0, batch: tuple[int, ...] = ()) -> State:
    """Zeroed per-run state for ``n`` joints (leading ``batch`` axes), the generator seeded.

    With ``batch``, ``seed`` is ignored: the batched engine fills ``rng`` per scenario.
    """
    rng = np.zeros((*batch, RNG_STATE_SIZE), dtype=np.int64)
    if not batch:
        rng[:] = rng_state(seed)
    return State(
        rng=rng,
        acc=np.zeros((*batch, n, ACC_WIDTH)),
        work=np.zeros((*batch, work_rows(n), n)),
        aux=np.zeros((*batch, n, 2)),
        z=np.zeros((*batch, 2, n, STATE_WIDTH)),
    )


def n_records(n_steps: int, every: int) -> int:
    """Samples kept by a record of every ``every``-th sample (0: none)."""
    return 0 if every == 0 else n_steps // every + 1


def new_record(n: int, n_steps: int, every: int, batch: tuple[int, ...] = ()) -> Record:
    """A trace buffer keeping every ``every``-th sample (0: none) of a run of ``n_steps``."""
    rec = np.empty((*batch, n_records(n_steps, every), N_RECORDED, n))
    return Record(every=max(every, 1), rec=rec)


def loop_args(inp: RunInputs, state: State, record: Record, k_start: int, k_stop: int) -> tuple:
    """The arguments of :func:`~robosmc.sim.loop.advance` for samples ``k_start … k_stop-1``."""
    return (
        inp.law,
        inp.P,
        inp.plant,
        inp.signals,
        inp.grid,
        inp.sensing,
        inp.actuation,
        state,
        record,
        k_start,
        k_stop,
        HINT_NONE,
    )


def whole_run_args(inp: RunInputs, record_every: int = 1) -> tuple[tuple, State, Record]:
    """``(args, state, record)`` of one call of ``advance`` over the whole horizon of ``inp``."""
    state = new_state(inp.n, inp.seed)
    record = new_record(inp.n, inp.grid.n_steps, record_every)
    return loop_args(inp, state, record, 0, inp.grid.n_steps + 1), state, record


# What every scenario of a batch shares: the time grid always (a batch runs in lock step),
# the law where the batch compiles one loop for it.
GRID_FIELDS: dict[str, Any] = {
    "sim.dt": lambda s: s.sim.dt,
    "sim.t_final": lambda s: s.sim.n_steps,
    "sim.control_every": lambda s: s.sim.control_every,
    "sim.chatter_cutoff": lambda s: s.sim.chatter_cutoff,
}
BATCH_FIELDS: dict[str, Any] = {"controller.name": lambda s: s.controller.name, **GRID_FIELDS}


def check_shared(scenarios: Sequence[Scenario], fields: dict[str, Any] = BATCH_FIELDS) -> None:
    """Refuse, naming ``scenarios[b].<field>``, a scenario that differs from the first in
    one of ``fields`` (dotted path → value of a scenario)."""
    from robosmc.errors import ConfigError

    first = scenarios[0]
    for b, s in enumerate(scenarios):
        for name, value in fields.items():
            if value(s) != value(first):
                raise ConfigError(
                    f"scenarios[{b}].{name}", "must be the same for every scenario of a batch"
                )


# --------------------------------------------------------------------------- batches


@dataclass(frozen=True)
class StackedInputs:
    """The inputs of B scenarios, each per-scenario field with a leading axis of size B.

    Shared by construction (checked by :func:`stack_inputs`): the law, the reference and
    the time grid. ``dist_terms`` is padded to the largest number of terms with
    zero-amplitude terms; ``shared_dist`` says whether every scenario has the same table.
    """

    law: int
    P: Array  # (B, n, P)
    plant: Plant  # fields (B, ...)
    signals: Signals  # ref_* shared, dist_terms (B, n, K, 3)
    grid: Grid
    sensing: Sensing  # fields (B, ...)
    actuation: Actuation  # fields (B, ...)
    seeds: tuple[int, ...]
    shared_dist: bool

    @property
    def size(self) -> int:
        return int(self.P.shape[0])

    @property
    def n(self) -> int:
        return int(self.P.shape[1])

    def rng(self) -> Array:
        """(B, RNG_STATE_SIZE) fresh generator states."""
        return np.stack([rng_state(s) for s in self.seeds])


def stack_inputs(inputs: list[RunInputs], what: list[str] | None = None) -> StackedInputs:
    """Stack per-scenario inputs for the batched engine.

    Raises
    ------
    ValueError
        Naming the first field (``what[b]`` prefixes it) that must be shared but is not.
    """
    from robosmc.errors import ConfigError

    first = inputs[0]
    for b, inp in enumerate(inputs):
        checks = {
            "controller.name": inp.law == first.law,
            "sim.dt": inp.grid.dt == first.grid.dt,
            "sim.t_final": inp.grid.n_steps == first.grid.n_steps,
            "sim.control_every": inp.grid.control_every == first.grid.control_every,
            "sim.chatter_cutoff": inp.grid.chatter_pole == first.grid.chatter_pole,
            "reference": (
                inp.signals.ref_kind == first.signals.ref_kind
                and np.array_equal(inp.signals.ref_offset, first.signals.ref_offset)
                and np.array_equal(inp.signals.ref_terms, first.signals.ref_terms)
            ),
            "robot": inp.n == first.n and inp.P.shape == first.P.shape,
        }
        for name, ok in checks.items():
            if not ok:
                where = what[b] if what else f"scenarios[{b}]"
                raise ConfigError(
                    f"{where}.{name}", "must be the same for every scenario of a batch"
                )

    def stack(records: list[Any]) -> Any:
        cls = type(records[0])
        return cls(*(np.ascontiguousarray(np.stack(f)) for f in zip(*records, strict=True)))

    k_max = max(inp.signals.dist_terms.shape[1] for inp in inputs)
    dist = np.zeros((len(inputs), first.n, k_max, 3))
    for b, inp in enumerate(inputs):
        dist[b, :, : inp.signals.dist_terms.shape[1]] = inp.signals.dist_terms
    shared_dist = all(np.array_equal(d, dist[0]) for d in dist[1:])
    return StackedInputs(
        law=first.law,
        P=np.ascontiguousarray(np.stack([inp.P for inp in inputs])),
        plant=stack([inp.plant for inp in inputs]),
        signals=first.signals._replace(dist_terms=dist),
        grid=first.grid,
        sensing=stack([inp.sensing for inp in inputs]),
        actuation=stack([inp.actuation for inp in inputs]),
        seeds=tuple(inp.seed for inp in inputs),
        shared_dist=shared_dist,
    )

"""The front door: :func:`simulate` runs one scenario, :func:`simulate_batch` many.

Both take every robot kind and dispatch inside: the analytic arm runs the compiled loop
(:mod:`robosmc.sim.drive`) and, in batches, the batched engine (:mod:`robosmc.sim.batch`);
URDF robots run the door loop with Pinocchio (:mod:`robosmc.sim.doors`); MuJoCo robots
the MuJoCo loop (:mod:`robosmc.sim.mujoco_loop`), whose one path ``backend`` leaves alone.
One vocabulary for all of them: ``backend`` is ``"jit"`` (compiled) or ``"python"`` (the
same loop source, readable), ``threads`` the worker threads, and a run that stops early is
a value on the result (``status``, ``t_stop``, ``divergence``), raised on request
(``on_divergence="raise"``). The sampled-data loop itself is described in docs/model.md §4.
"""

from __future__ import annotations

import numbers
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robosmc.config import Scenario, with_overrides
from robosmc.errors import ConfigError
from robosmc.limits import MAX_INT
from robosmc.sim.batch import DEFAULT_BLOCK, BatchResult, run_two_link_batch
from robosmc.sim.drive import (
    BACKENDS,
    ON_DIVERGENCE,
    Backend,
    OnDivergence,
    check_choice,
    result_from_loop,
    run_loop,
)
from robosmc.sim.kernel_io import check_shared, pack
from robosmc.sim.loop import RECORDED
from robosmc.sim.result import SimResult

# Which engine runs a batch of each robot kind (the rest: URDF robots' door loops).
_ENGINES = {"two_link": "two_link", "mujoco": "mujoco"}


def _check_scenario(name: str, value: Any) -> Scenario:
    if not isinstance(value, Scenario):
        raise TypeError(f"{name} must be a robosmc.Scenario, got {type(value).__name__}")
    return value


def check_int(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]``; numpy integers pass, bools and floats do not."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    value = int(value)
    if value < low or (high is not None and value > high):
        bounds = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {bounds}, got {value}")
    return value


def check_flag(name: str, value: Any, optional: bool = False) -> bool | None:
    """``value`` as a bool (numpy's too; None where ``optional``); anything else a TypeError."""
    if optional and value is None:
        return None
    if not isinstance(value, bool | np.bool_):
        allowed = "True, False or None" if optional else "True or False"
        raise TypeError(f"{name} must be {allowed}, got {type(value).__name__} {value!r}")
    return bool(value)


def simulate(
    scenario: Scenario,
    *,
    backend: Backend = "jit",
    on_divergence: OnDivergence = "return",
) -> SimResult:
    """Run ``scenario`` and return its immutable record.

    Parameters
    ----------
    scenario : Scenario
        The run (robot, law, reference, disturbance, noise, initial state, timing).
    backend : {"jit", "python"}
        ``"jit"`` runs the numba-compiled loop; ``"python"`` runs the very same loop source
        as plain Python (the readable reference path; ~100x slower).
    on_divergence : {"return", "raise"}
        A run whose state becomes non-finite or exceeds ``scenario.sim.state_bound``:
        returned with ``result.diverged`` set (traces up to the last sample reached, NaN
        metrics, ``result.divergence`` says why), or raised as
        :class:`~robosmc.errors.SimulationDiverged`.

    Returns
    -------
    SimResult

    Examples
    --------
    >>> import robosmc
    >>> sc = robosmc.paper_scenario(controller="ctc").replace(**{"sim.t_final": 0.01})
    >>> res = robosmc.simulate(sc)
    >>> res.q.shape, res.diverged
    ((101, 2), False)
    """
    _check_scenario("scenario", scenario)
    check_choice("backend", backend, BACKENDS)
    check_choice("on_divergence", on_divergence, ON_DIVERGENCE)
    if scenario.robot.kind == "mujoco":
        from robosmc.sim.mujoco_loop import simulate_mujoco

        return simulate_mujoco(scenario, on_divergence=on_divergence)
    if scenario.robot.kind != "two_link":
        from robosmc.sim.doors.single import simulate_robot

        return simulate_robot(scenario, backend=backend, on_divergence=on_divergence)
    inp = pack(scenario)
    return result_from_loop(
        scenario, inp, run_loop(inp, backend=backend), on_divergence=on_divergence
    )


def expand(base: Scenario, overrides: Mapping[str, Any]) -> list[Scenario]:
    """The compact form: ``base`` with per-scenario overrides by dotted path.

    Each value is an array (or sequence) whose first axis has length B; a vector field such
    as ``initial.q0`` takes a (B, n) array.
    """
    if not isinstance(overrides, Mapping):
        raise ConfigError(
            "overrides",
            "must be a mapping of dotted paths to arrays of one value per scenario, got "
            f"{type(overrides).__name__}",
        )
    if not overrides:
        return [base]
    for path, values in overrides.items():
        if (
            isinstance(values, str | bytes | Mapping)
            or not hasattr(values, "__len__")
            or (isinstance(values, np.ndarray) and values.ndim == 0)
        ):
            raise ConfigError(
                f"overrides[{path!r}]",
                f"must be an array of one value per scenario (length B), got "
                f"{type(values).__name__} {values!r:.80}; a value for every scenario goes in "
                "the base scenario (base.replace(...))",
            )
    lengths = {path: len(values) for path, values in overrides.items()}
    if len(set(lengths.values())) != 1:
        raise ConfigError("overrides", f"every override needs the same length, got {lengths}")
    size = next(iter(lengths.values()))
    return [
        with_overrides(base, {path: values[b] for path, values in overrides.items()})
        for b in range(size)
    ]


def simulate_batch(
    scenarios: Sequence[Scenario] | Scenario,
    overrides: Mapping[str, Any] | None = None,
    *,
    threads: int | None = None,
    record_every: int = 0,
    block: int = DEFAULT_BLOCK,
    progress: bool = False,
    lanes: bool | None = None,
    on_divergence: OnDivergence = "return",
    specialize: bool = True,
) -> BatchResult:
    """Run B closed-loop scenarios of one controller in parallel, for any robot kind.

    The analytic arm runs in the batched engine (:mod:`robosmc.sim.batch`): every scenario
    through the loop of a single run, compiled once per law. URDF robots run their door
    loops in lock step, one group per distinct robot, each door served for the whole group
    by one parallel Pinocchio call (:mod:`robosmc.sim.doors.batch`). Either way a scenario's
    numbers equal its own :func:`simulate` run (tested).

    Parameters
    ----------
    scenarios : sequence of Scenario, or Scenario
        The scenarios; or a base scenario, with ``overrides``. They share the controller,
        the reference and the time grid (``dt``, ``t_final``, ``control_every``).
    overrides : mapping of str to array, optional
        The compact form, ``{"robot.m2": array (B,), "initial.q0": array (B, n), ...}``.
    threads : int, optional
        Worker threads: the batched engine's for the analytic arm (default: numba's thread
        count, every core), Pinocchio's OpenMP threads for URDF robots. Results do not
        depend on it.
    record_every : int
        Keep every ``record_every``-th sample of every signal (0: metrics only).
    block : int
        Analytic arm: samples per block of the shared reference/disturbance tables.
    progress : bool
        Print the fraction done to stderr.
    lanes : bool, optional
        Analytic arm: run groups of :data:`~robosmc.sim.lanes.LANES` scenarios in SIMD
        lanes (:mod:`robosmc.sim.lanes`); default: whenever no traces are recorded.
        Results are the same bit for bit either way.
    on_divergence : {"return", "raise"}
        A scenario that stops early is marked with its time and reason and the rest
        complete; or the first is raised after the batch.
    specialize : bool
        Analytic arm: compile the loop with only the hardware stages the batch uses (the
        sensing and actuation stages, the joint friction: docs/hardware.md, "Speed"); or
        (False) with all of them wherever one is used, one kernel for any mix, which saves
        compilations where many small batches mix the stages (a study's chunks). Results
        are the same bit for bit either way.

    Returns
    -------
    BatchResult

    Examples
    --------
    >>> import numpy as np, robosmc
    >>> base = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.1})
    >>> res = robosmc.simulate_batch(base, {"robot.m2": np.array([1.2, 1.5, 1.8])})
    >>> res.metrics["rms"].shape
    (3, 2)
    """
    import numba

    if isinstance(scenarios, Scenario):
        scenarios = expand(scenarios, overrides or {})
    elif overrides:
        raise ValueError("overrides go with a single base scenario")
    elif isinstance(scenarios, str | bytes) or not isinstance(scenarios, Sequence):
        raise TypeError(
            f"scenarios must be a Scenario or a sequence of them, got {type(scenarios).__name__}"
        )
    scenarios = tuple(scenarios)
    if not scenarios:
        raise ValueError("simulate_batch needs at least one scenario")
    for b, s in enumerate(scenarios):
        _check_scenario(f"scenarios[{b}]", s)
    if threads is not None:
        threads = check_int("threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
    record_every = check_int("record_every", record_every, 0, MAX_INT)
    block = check_int("block", block, 1, MAX_INT)
    progress = check_flag("progress", progress)
    check_choice("on_divergence", on_divergence, ON_DIVERGENCE)
    lanes = check_flag("lanes", lanes, optional=True)
    specialize = check_flag("specialize", specialize)
    kinds = {_ENGINES.get(s.robot.kind, "urdf") for s in scenarios}
    if len(kinds) > 1:
        raise ConfigError(
            "scenarios", "a batch runs one robot kind: analytic, URDF or MuJoCo, not a mix"
        )
    if kinds == {"mujoco"}:
        if lanes:
            raise ValueError("lanes=True runs the analytic arm only")
        res = _mujoco_batch(scenarios, record_every=record_every)
    elif kinds == {"two_link"}:
        res = run_two_link_batch(
            scenarios,
            threads=threads,
            record_every=record_every,
            block=block,
            progress=progress,
            lanes=lanes,
            specialize=specialize,
        )
    else:
        if lanes:
            raise ValueError("lanes=True runs the analytic arm only")
        res = _urdf_batch(scenarios, threads=threads, record_every=record_every)
    return res.raise_if_diverged() if on_divergence == "raise" else res


def _mujoco_batch(scenarios: tuple[Scenario, ...], *, record_every: int) -> BatchResult:
    """MuJoCo scenarios: one MuJoCo loop after another (:mod:`robosmc.sim.mujoco_loop`)."""
    from robosmc.sim.mujoco_loop import simulate_mujoco

    check_shared(scenarios)
    tic = time.perf_counter()
    results = [simulate_mujoco(s, record_every=record_every) for s in scenarios]
    wall = time.perf_counter() - tic
    return batch_from_results(scenarios, results, record_every, wall, None)


def _urdf_batch(scenarios: tuple[Scenario, ...], *, threads: int | None, record_every: int):
    """URDF scenarios: door loops in lock step, one group per distinct robot section."""
    from robosmc.robots.build import build_robots
    from robosmc.sim.doors.batch import simulate_lock_step

    check_shared(scenarios)
    groups: dict[Any, list[int]] = {}
    for b, s in enumerate(scenarios):
        groups.setdefault(s.robot, []).append(b)
    results: list[SimResult | None] = [None] * len(scenarios)
    tic = time.perf_counter()
    for robot_cfg, members in groups.items():
        true, nominal = build_robots(robot_cfg)
        runs = simulate_lock_step(
            [scenarios[b] for b in members],
            true,
            nominal,
            threads=threads,
            record_every=record_every,
        )
        for b, r in zip(members, runs, strict=True):
            results[b] = r
    wall = time.perf_counter() - tic
    return batch_from_results(tuple(scenarios), results, record_every, wall, threads)


def batch_from_results(
    scenarios: tuple[Scenario, ...],
    results: Sequence[SimResult | None],
    record_every: int,
    wall: float,
    threads: int | None,
) -> BatchResult:
    """A :class:`BatchResult` assembled from single results (traces NaN-padded)."""
    runs = [r for r in results if r is not None]
    assert len(runs) == len(scenarios)
    B, n = len(runs), runs[0].q.shape[1]
    names = list(runs[0].loop_metrics or {})
    metrics = {m: np.stack([r.loop_metrics[m] for r in runs]) for m in names}  # type: ignore[index]
    status = np.array([r.status for r in runs], dtype=np.int64)
    t_stop = np.array([r.t_stop for r in runs])
    t = traces = None
    if record_every:
        n_steps = scenarios[0].sim.n_steps
        n_rec = n_steps // record_every + 1
        t = np.arange(0, n_steps + 1, record_every) * scenarios[0].sim.dt
        traces = {}
        for sig in RECORDED:
            out = np.full((B, n_rec, n), np.nan)
            for b, r in enumerate(runs):
                x = getattr(r, sig)
                if x is not None:
                    out[b, : x.shape[0]] = x
            traces[sig] = out
    steps = B * scenarios[0].sim.n_steps
    info = {
        "wall_s": wall,
        "threads": threads,
        "scenario_steps_per_s": steps / wall if wall > 0 else float("inf"),
        "lanes": 1,
    }
    return BatchResult(
        scenarios, metrics, status, t_stop, tuple(r.divergence for r in runs), t, traces, info
    )

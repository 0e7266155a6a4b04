"""``robosmc bench``: speed figures, each beside a baseline measured in the same run.

* Single runs: the warm wall time of one paper run per controller through the compiled
  loop, beside the very same loop run as plain Python (``simulate(..., backend="python")``);
  and one ``robosmc.Controller.step`` called from Python, beside the compiled run's cost per
  sample.
* ``--batch B``: scenario-steps per second of the batched engine on B paper runs of the
  proposed law (true masses ±20 %), beside the same work as single compiled runs in a loop
  and beside a numpy-vectorized implementation (:mod:`robosmc.bench_numpy`); plus the peak
  resident memory of the process and the single-run times.
* ``--batch B --hardware``: the same B runs ideal and with the hardware non-idealities of
  docs/model.md §7 all on (:data:`HARDWARE`: noise, encoder, Levant's differentiator,
  measurement and actuation delay, friction), timed alternately in one process, their
  throughputs and the ratio; with ``--parts``, each part of the stages
  (:data:`HARDWARE_PARTS`) beside them.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from typing import Any

from robosmc.control.laws import LAW_NAMES, PROPOSED_LAW
from robosmc.errors import ConfigError
from robosmc.experiments.paper import paper_scenario
from robosmc.sim.simulate import simulate

MAX_REPEAT = 10**6  # timed repetitions at most


def _best_of(fn, repeat: int) -> float:
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise ConfigError("repeat", f"must be an integer >= 1, got {repeat!r}")
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_single(
    t_final: float = 20.0,
    *,
    repeat: int = 5,
    reference_t_final: float | None = None,
    progress: bool = True,
    python: bool = True,
) -> dict[str, Any]:
    """Time one paper run per controller: compiled loop vs the same loop in plain Python.

    Parameters
    ----------
    t_final : float
        Horizon of each run [s] (paper: 20 s at dt = 1e-4, i.e. 200 001 samples).
    repeat : int
        Timed repetitions of the compiled run; the best is reported.
    reference_t_final : float, optional
        Horizon of the plain-Python reference run (default ``t_final``). When shorter, its
        time is scaled to ``t_final`` by the step count, and the output says so.
    python : bool
        Run the plain-Python reference at all.

    Returns
    -------
    dict
        ``{"single_run_ms": {law: ms}, "python_reference_ms": {law: ms}, ...}``.
    """
    ref_t = t_final if reference_t_final is None else reference_t_final
    out: dict[str, Any] = {
        "t_final": t_final,
        "dt": 1e-4,
        "single_run_ms": {},
        "python_reference_ms": {},
        "python_reference_t_final": ref_t,
        "speedup": {},
    }
    for name in LAW_NAMES:
        sc = paper_scenario(name).replace(**{"sim.t_final": t_final})
        simulate(sc)  # compile or load the cache
        jit_s = _best_of(lambda sc=sc: simulate(sc), repeat)
        out["single_run_ms"][name] = 1e3 * jit_s
        if not python:
            continue
        sc_ref = sc.replace(**{"sim.t_final": ref_t})
        t0 = time.perf_counter()
        simulate(sc_ref, backend="python")
        py_s = (time.perf_counter() - t0) * (sc.sim.n_steps / sc_ref.sim.n_steps)
        out["python_reference_ms"][name] = 1e3 * py_s
        out["speedup"][name] = py_s / jit_s
        if progress:
            print(f"  {name}: compiled {1e3 * jit_s:.1f} ms, python {py_s:.2f} s", file=sys.stderr)
    if python:
        out["controller_step_us"] = controller_step_us(paper_scenario(PROPOSED_LAW), repeat=repeat)
    return out


def controller_step_us(scenario: Any, *, steps: int = 20_000, repeat: int = 3) -> float:
    """µs per call of ``robosmc.Controller.step`` from a Python loop (best of ``repeat``)."""
    import numpy as np

    from robosmc.controller import Controller

    ctrl = Controller.from_scenario(scenario)
    q, dq = np.array(scenario.initial.q0, dtype=float), np.array(scenario.initial.dq0, float)
    times = [k * ctrl.control_period for k in range(steps)]
    step = ctrl.step

    def run() -> None:
        ctrl.reset(0.0, q, dq)
        for t in times:
            step(t, q, dq)

    return 1e6 * _best_of(run, repeat) / steps


def format_single(res: dict[str, Any]) -> str:
    """A plain-text table of :func:`bench_single`'s result."""
    scaled = res["python_reference_t_final"] != res["t_final"]
    note = f" (measured over {res['python_reference_t_final']:g} s, scaled)" if scaled else ""
    lines = [
        f"One {res['t_final']:g} s paper run at dt = {res['dt']:g} s "
        f"({round(res['t_final'] / res['dt']) + 1} samples), warm:",
        f"{'controller':<10} {'compiled [ms]':>14} {'plain Python [ms]':>18} {'ratio':>8}",
    ]
    for name, ms in res["single_run_ms"].items():
        lines.append(
            f"{name:<10} {ms:>14.1f} {res['python_reference_ms'][name]:>18.0f} "
            f"{res['speedup'][name]:>7.0f}x"
        )
    lines.append(f"plain Python = the same loop source without numba{note}")
    if "controller_step_us" in res:
        samples = round(res["t_final"] / res["dt"]) + 1
        per_sample = 1e3 * res["single_run_ms"][PROPOSED_LAW] / samples
        lines.append(
            f"robosmc.Controller.step ({PROPOSED_LAW}, from Python): "
            f"{res['controller_step_us']:.2f} µs "
            f"per call; the compiled run: {per_sample:.3f} µs per sample"
        )
    return "\n".join(lines)


def _mc_scenarios(b: int, t_final: float, seed: int = 0) -> list:
    """B paper runs of the proposed law with true masses drawn within ±20 %."""
    import numpy as np

    from robosmc.sim.simulate import expand

    rng = np.random.default_rng(seed)
    base = paper_scenario("stismc").replace(**{"sim.t_final": t_final})
    m1, m2 = base.robot.m1, base.robot.m2
    factors = rng.uniform(0.8, 1.2, (2, b))
    return expand(base, {"robot.m1": m1 * factors[0], "robot.m2": m2 * factors[1]})


# Every hardware stage on at once (docs/model.md §7), at levels the proposed law tracks with.
HARDWARE: dict[str, Any] = {
    "noise.q_std": 1e-4,  # [rad]
    "noise.dq_std": 1e-3,  # [rad/s]
    "sensing.encoder_counts": 65536,  # [counts/rev]
    "sensing.dq_estimator": "levant",
    "sensing.delay": 1,  # [control samples]
    "actuation.delay": 1,  # [control samples]
    "friction.viscous": 0.05,  # [N m s/rad]
    "friction.coulomb": 0.2,  # [N m]
    "friction.breakaway": 0.3,  # [N m] a Stribeck peak of 1.5 f_c
}


# The parts of the hardware stages that `robosmc bench --hardware --parts` times on their own,
# by the prefixes of their fields in :data:`HARDWARE` (docs/hardware.md, Speed).
HARDWARE_PARTS: dict[str, tuple[str, ...]] = {
    "all but friction": ("noise.", "sensing.", "actuation."),
    "sensing and actuation": ("sensing.", "actuation."),
    "friction": ("friction.",),
    "noise": ("noise.",),
}


def bench_hardware(
    b: int = 1024,
    *,
    t_final: float = 20.0,
    threads: int | None = None,
    repeat: int = 2,
    progress: bool = False,
    hardware: dict[str, Any] | None = None,
    parts: bool = False,
) -> dict[str, Any]:
    """Scenario-steps per second of the batched engine, ideal runs vs :data:`HARDWARE` on.

    The B runs of ``robosmc bench --batch`` (the proposed law, masses ±20 %), once as they
    are and once with every hardware stage on; the batches are timed alternately,
    ``repeat`` times each, and the best of each kept, so that all see the same machine.
    ``hardware`` replaces :data:`HARDWARE` (scenario fields by dotted path). With ``parts``,
    each part of :data:`HARDWARE_PARTS` (those of the fields it names) is timed too.

    Returns
    -------
    dict
        ``ideal_scenario_steps_per_s``, ``hardware_scenario_steps_per_s``, their ``ratio``
        (hardware / ideal), ``diverged`` per batch, ``threads``, ``hardware`` (the fields);
        with ``parts``, ``parts``: per part, its ``fields``, ``scenario_steps_per_s`` and
        ``ratio`` to the ideal batch.
    """
    import numba

    from robosmc.sim.simulate import simulate_batch

    fields = HARDWARE if hardware is None else hardware
    ideal = _mc_scenarios(b, t_final)
    batches = {"ideal": ideal, "hardware": [s.replace(**fields) for s in ideal]}
    part_fields = {
        name: {k: v for k, v in fields.items() if k.startswith(prefixes)}
        for name, prefixes in (HARDWARE_PARTS.items() if parts else ())
    }
    for name, sub in part_fields.items():
        batches[name] = [s.replace(**sub) for s in ideal]
    n_steps = ideal[0].sim.n_steps
    for scenarios in batches.values():
        simulate_batch(scenarios[:2], threads=threads)  # compile or load the cache
    best = dict.fromkeys(batches, float("inf"))
    diverged = {}
    for _ in range(repeat):
        for name, scenarios in batches.items():
            t0 = time.perf_counter()
            res = simulate_batch(scenarios, threads=threads, progress=progress)
            best[name] = min(best[name], time.perf_counter() - t0)
            diverged[name] = int(res.diverged.sum())
    rates = {name: b * n_steps / wall for name, wall in best.items()}
    res = {
        "batch": b,
        "t_final": t_final,
        "threads": threads if threads is not None else numba.get_num_threads(),
        "ideal_scenario_steps_per_s": rates["ideal"],
        "hardware_scenario_steps_per_s": rates["hardware"],
        "ratio": rates["hardware"] / rates["ideal"],
        "diverged": diverged,
        "hardware": dict(fields),
        "peak_rss_mb": peak_rss_mb(),
    }
    if parts:
        res["parts"] = {
            name: {
                "fields": sub,
                "scenario_steps_per_s": rates[name],
                "ratio": rates[name] / rates["ideal"],
            }
            for name, sub in part_fields.items()
        }
    return res


def format_hardware(res: dict[str, Any]) -> str:
    """A plain-text table of :func:`bench_hardware`'s result."""
    fields = ", ".join(f"{k} = {v}" for k, v in res["hardware"].items())
    lines = [
        f"Batch of {res['batch']} paper runs of the proposed law (masses ±20 %), "
        f"T = {res['t_final']:g} s, dt = 1e-4 s, metrics only, {res['threads']} thread(s):",
        f"{'batch':<10} {'scenario-steps/s':>17} {'diverged':>9}",
        f"{'ideal':<10} {res['ideal_scenario_steps_per_s']:>17.3e} {res['diverged']['ideal']:>9}",
        f"{'hardware':<10} {res['hardware_scenario_steps_per_s']:>17.3e} "
        f"{res['diverged']['hardware']:>9}",
        f"hardware / ideal: {res['ratio']:.2f}",
        f"hardware: {fields}",
    ]
    stopped = {name: n for name, n in res["diverged"].items() if n}
    if stopped:
        runs = ", ".join(f"{n} of the {name} batch" for name, n in stopped.items())
        lines.append(
            f"warning: runs diverged ({runs}); a stopped run is held at rest, so its "
            "batch's figure does not measure the stages: shorten --t-final or change them"
        )
    if "parts" in res:
        lines.append("the stages by part, each against the ideal batch above:")
        lines.append(f"{'part':<22} {'scenario-steps/s':>17} {'/ ideal':>8} {'diverged':>9}")
        for name, part in res["parts"].items():
            lines.append(
                f"{name:<22} {part['scenario_steps_per_s']:>17.3e} {part['ratio']:>8.2f} "
                f"{res['diverged'][name]:>9}"
            )
    return "\n".join(lines)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MiB].

    On Linux, ``VmHWM`` of ``/proc/self/status``: ``getrusage``'s ``ru_maxrss`` survives
    ``exec``, so in a process started by a larger one (a test run's subprocess, say) it
    reports the parent's size at the fork. Elsewhere, ``ru_maxrss``.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_batch(
    b: int = 1024,
    *,
    t_final: float = 20.0,
    threads: int | None = None,
    numpy_t_final: float = 0.5,
    single_subset: int = 32,
    progress: bool = False,
) -> dict[str, Any]:
    """Scenario-steps per second: batched engine vs single runs in a loop vs numpy.

    Parameters
    ----------
    b : int
        Batch size (e.g. 1024).
    t_final : float
        Horizon of every run [s] (paper: 20 s, dt = 1e-4).
    threads : int, optional
        Threads of the batched engine (default: all cores).
    numpy_t_final : float
        Horizon of the numpy-vectorized baseline, which is slow; its rate is per step.
    single_subset : int
        How many of the B scenarios the single-run loop runs (its rate is per step).

    Returns
    -------
    dict
        With ``batch_scenario_steps_per_s``, ``threads``, ``single_run_ms``, ``peak_rss_mb``,
        ``single_loop_scenario_steps_per_s``, ``numpy_scenario_steps_per_s``.
    """
    import numba

    from robosmc.bench_numpy import numpy_batch_rms
    from robosmc.sim.drive import run_loop
    from robosmc.sim.kernel_io import pack
    from robosmc.sim.simulate import simulate_batch

    scenarios = _mc_scenarios(b, t_final)
    n_steps = scenarios[0].sim.n_steps
    simulate_batch(scenarios[:2], threads=threads)  # compile or load the cache
    t0 = time.perf_counter()
    res = simulate_batch(scenarios, threads=threads, progress=progress)
    batch_s = time.perf_counter() - t0
    batch_rate = b * n_steps / batch_s

    subset = scenarios[: min(single_subset, b)]
    inputs = [pack(s) for s in subset]
    run_loop(inputs[0], record_every=0)
    t0 = time.perf_counter()
    for inp in inputs:
        run_loop(inp, record_every=0)
    single_rate = len(subset) * n_steps / (time.perf_counter() - t0)

    np_scenarios = _mc_scenarios(b, numpy_t_final)
    t0 = time.perf_counter()
    numpy_batch_rms(np_scenarios)
    numpy_rate = b * np_scenarios[0].sim.n_steps / (time.perf_counter() - t0)

    singles = bench_single(t_final, repeat=3, reference_t_final=None, progress=False, python=False)
    return {
        "batch": b,
        "t_final": t_final,
        "batch_scenario_steps_per_s": batch_rate,
        "batch_wall_s": batch_s,
        "threads": threads if threads is not None else numba.get_num_threads(),
        "diverged": int(res.diverged.sum()),
        "single_loop_scenario_steps_per_s": single_rate,
        "single_loop_scenarios_timed": len(subset),
        "numpy_scenario_steps_per_s": numpy_rate,
        "numpy_t_final": numpy_t_final,
        "single_run_ms": singles["single_run_ms"],
        "peak_rss_mb": peak_rss_mb(),
    }


def format_batch(res: dict[str, Any]) -> str:
    """A plain-text table of :func:`bench_batch`'s result."""
    rate = res["batch_scenario_steps_per_s"]
    rows = [
        ("batched engine", rate, f"{res['threads']} thread(s), {res['batch_wall_s']:.1f} s wall"),
        (
            "single compiled runs, loop",
            res["single_loop_scenario_steps_per_s"],
            f"{res['single_loop_scenarios_timed']} of the {res['batch']} runs timed",
        ),
        (
            "numpy-vectorized",
            res["numpy_scenario_steps_per_s"],
            f"all {res['batch']} runs over {res['numpy_t_final']:g} s",
        ),
    ]
    lines = [
        f"Batch of {res['batch']} paper runs of the proposed law (masses ±20 %), "
        f"T = {res['t_final']:g} s, dt = 1e-4 s, metrics only:",
        f"{'path':<28} {'scenario-steps/s':>17} {'vs engine':>10}  notes",
    ]
    for name, r, note in rows:
        lines.append(f"{name:<28} {r:>17.3e} {rate / r:>9.1f}x  {note}")
    singles = ", ".join(f"{k} {v:.1f} ms" for k, v in res["single_run_ms"].items())
    lines.append(f"single 20 s runs (compiled, warm): {singles}")
    lines.append(f"peak resident memory: {res['peak_rss_mb']:.0f} MiB")
    return "\n".join(lines)


def check_args(args: argparse.Namespace) -> None:
    """Refuse ``robosmc bench``'s flags before any work, each by its name.

    ``--batch`` in ``[1, MAX_ROWS]`` (:data:`robosmc.limits.MAX_ROWS`, a study's rows),
    ``--threads`` in ``[1, numba's thread count]``, ``--repeat`` in ``[1, MAX_REPEAT]``,
    ``--t-final`` and ``--reference-t-final`` horizons a scenario accepts (finite, > 0,
    within the step limit).

    Raises
    ------
    ConfigError
        Naming the flag.
    """
    import numba

    from robosmc.limits import MAX_ROWS, check_count, check_int

    if getattr(args, "parts", False) and not getattr(args, "hardware", False):
        raise ConfigError("--parts", "times the hardware stages by part: give --hardware too")
    batch = getattr(args, "batch", None)
    if batch is not None:
        check_int("--batch", batch, 1)
        check_count("--batch", batch, MAX_ROWS, f"a batch of {batch} runs")
    threads = getattr(args, "threads", None)
    if threads is not None:
        check_int("--threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
    check_int("--repeat", getattr(args, "repeat", 1), 1, MAX_REPEAT)
    base = paper_scenario(PROPOSED_LAW)
    for flag, t in (("--t-final", args.t_final), ("--reference-t-final", args.reference_t_final)):
        if t is None:
            continue
        try:
            base.replace(**{"sim.t_final": t})
        except ConfigError as exc:
            raise ConfigError(flag, str(exc).split(": ", 1)[-1]) from None


def main(args: argparse.Namespace) -> int:
    """CLI entry of ``robosmc bench``."""
    check_args(args)
    if getattr(args, "hardware", False):
        res = bench_hardware(
            1024 if args.batch is None else args.batch,
            t_final=args.t_final,
            threads=args.threads,
            progress=not args.json,
            parts=args.parts,
        )
        print(json.dumps(res, indent=2) if args.json else format_hardware(res))
        return 0
    if args.batch is not None:
        res = bench_batch(
            args.batch, t_final=args.t_final, threads=args.threads, progress=not args.json
        )
        print(json.dumps(res, indent=2) if args.json else format_batch(res))
        return 0
    res = bench_single(
        args.t_final,
        repeat=args.repeat,
        reference_t_final=args.reference_t_final,
        progress=not args.json,
    )
    print(json.dumps(res, indent=2) if args.json else format_single(res))
    return 0

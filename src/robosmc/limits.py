"""Size limits: what a run, a study or a cluster may ask for, checked when it is loaded.

A horizon of ``1e9`` s, a step of ``1e-12`` s, a study of ``1e9`` samples or a LocalCluster of
a million workers cannot finish (or cannot fit in memory) on any machine robosmc runs on;
they are refused at load time, with one line that names the field and the estimate, rather
than grinding for hours or failing with :class:`MemoryError` once the work has started.

The ceilings (``docs/studies.md``, *Limits*):

- :data:`MAX_STEPS` plant steps per run (``round(sim.t_final / sim.dt)``);
- :data:`MAX_ROWS` rows per study (runs per generation of a tune study);
- :data:`MAX_STUDY_STEPS` plant steps of a whole study (rows × steps per run);
- :data:`MAX_WORKERS_PER_CPU` LocalCluster worker processes per CPU core;
- :data:`MEMORY_FRACTION` of the machine's RAM for the memory a command is estimated to
  hold at once (a run's record, a study's row descriptions and table, the workers);
- :data:`NO_WORKER_TIMEOUT_S`: a sweep whose cluster has had no worker (or whose scheduler
  has not answered) for this long stops, its stored results kept
  (``--worker-timeout``, or :data:`WORKER_TIMEOUT_ENV`).

``--allow-large`` on the command line, or the environment variable
:data:`ALLOW_LARGE_ENV` set to ``1``, lifts the count ceilings and lets the memory estimate
reach the whole RAM (beyond it a command is always refused). The command-line flag sets
the variable, so that the worker processes of a LocalCluster see it too; workers of a
remote cluster need it in their own environment.
"""

from __future__ import annotations

import argparse
import os

from robosmc.errors import ConfigError

ALLOW_LARGE_ENV = "ROBOSMC_ALLOW_LARGE"
MAX_STEPS = 10**8  # plant steps per run (the paper's run: 2·10^5)
MAX_ROWS = 10**7  # rows per study, runs per tune generation
MAX_STUDY_STEPS = 10**12  # plant steps of a whole study
MAX_WORKERS_PER_CPU = 4  # LocalCluster worker processes per CPU core
MEMORY_FRACTION = 0.5  # of the RAM, for what one command holds at once
NO_WORKER_TIMEOUT_S = 60.0  # a sweep whose cluster has had no worker this long stops [s]
WORKER_TIMEOUT_ENV = "ROBOSMC_WORKER_TIMEOUT"  # seconds, instead of NO_WORKER_TIMEOUT_S
HINT = f"--allow-large or {ALLOW_LARGE_ENV}=1 lifts the limit"


def allow_large() -> bool:
    """Whether the ceilings are lifted (:data:`ALLOW_LARGE_ENV` is ``1``, ``true`` or ``yes``)."""
    return os.environ.get(ALLOW_LARGE_ENV, "").strip().lower() in ("1", "true", "yes")


def total_memory() -> int | None:
    """The machine's physical memory [bytes], or None where the system does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def cpu_count() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def count_text(x: float) -> str:
    """``"250"``, ``"1e+13"``: a count or a size for a message."""
    if float(x).is_integer() and abs(x) < 10**7:
        return str(int(x))
    return f"{x:.3g}"


def size_text(nbytes: float) -> str:
    """``"1.5 GiB"``: a byte count for a message."""
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes:.0f} B"


def check_count(field: str, value: float, ceiling: int, what: str) -> None:
    """Refuse a count ``value`` beyond ``ceiling`` (unless :func:`allow_large`).

    ``what`` describes the count, its value included (``"2e+13 steps per run"``).

    Raises
    ------
    ConfigError
        ``"<field>: <what>, beyond the limit of <ceiling> (…)"``.
    """
    if value <= ceiling or allow_large():
        return
    raise ConfigError(field, f"{what}, beyond the limit of {count_text(ceiling)} ({HINT})")


def check_memory(field: str, nbytes: float, what: str) -> None:
    """Refuse an estimate of ``nbytes`` held at once beyond the memory budget.

    The budget is :data:`MEMORY_FRACTION` of the RAM (all of it with :func:`allow_large`);
    nothing is refused where the RAM is unknown.

    Raises
    ------
    ConfigError
        Naming ``field``, the estimate and the budget.
    """
    ram = total_memory()
    if ram is None:  # pragma: no cover - not POSIX
        return
    large = allow_large()
    budget = ram if large else MEMORY_FRACTION * ram
    if nbytes <= budget:
        return
    share = "the machine's" if large else f"{MEMORY_FRACTION:.0%} of the machine's"
    hint = "" if large else f"; {HINT} up to the whole RAM"
    raise ConfigError(
        field,
        f"{what} needs about {size_text(nbytes)}, more than {share} "
        f"{size_text(ram)} of memory{hint}",
    )


def check_steps(t_final: float, dt: float, default_t_final: float, default_dt: float) -> int:
    """Refuse a run of more than :data:`MAX_STEPS` steps; return its step count.

    The field named is the one further from its default (``sim.dt`` for a tiny step,
    ``sim.t_final`` for a long horizon).
    """
    steps = t_final / dt
    if steps <= MAX_STEPS or allow_large():
        return round(steps)
    field = "sim.dt" if default_dt / dt > t_final / default_t_final else "sim.t_final"
    what = f"t_final / dt = {t_final:g} s / {dt:g} s = {count_text(steps)} steps per run"
    check_count(field, steps, MAX_STEPS, what)
    return round(steps)  # pragma: no cover - check_count raised


def check_workers(workers: int, field: str = "--workers", per_worker_bytes: float = 0) -> None:
    """Refuse a LocalCluster of more than :data:`MAX_WORKERS_PER_CPU` processes per core.

    ``per_worker_bytes`` is the estimated memory of one worker process.
    """
    cpus = cpu_count()
    what = f"{count_text(workers)} worker processes on {cpus} CPU cores"
    check_count(field, workers, MAX_WORKERS_PER_CPU * cpus, what)
    if per_worker_bytes:
        check_memory(field, workers * per_worker_bytes, f"{workers} worker processes")


def add_allow_large(parser: argparse.ArgumentParser) -> None:
    """Add ``--allow-large`` to a command (``robosmc.cli.main`` sets :data:`ALLOW_LARGE_ENV`)."""
    parser.add_argument(
        "--allow-large",
        action="store_true",
        help="accept runs and studies beyond the size limits (docs/studies.md, Limits)",
    )

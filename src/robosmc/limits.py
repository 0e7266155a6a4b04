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
- :data:`NO_WORKER_TIMEOUT_S`: a sweep whose cluster has had no live worker (none
  connected, every one dead or stopped, none heard from) or whose scheduler has not
  answered for this long stops, its stored results kept (``--worker-timeout``, or
  :data:`WORKER_TIMEOUT_ENV`).

Bounds of what a file or a call may hold, whatever ``--allow-large`` says (no real input
comes near them; beyond them a parser recurses without end, a loader crashes in native
code, or an integer no longer fits the compiled loop's 64 bits):

- :data:`MAX_NESTING` levels of tables and arrays in a file (:func:`check_data`);
- :data:`MAX_STRING_CHARS` characters of any string, a path included, and
  :data:`MAX_NAME_CHARS` of a name, a label or a key (:func:`check_data`,
  :func:`check_name`);
- :data:`MAX_INT` for every integer field (:func:`check_int`);
- :data:`MAX_MODEL_LINKS` links, bodies or joints of a URDF or MJCF model, counted in its
  XML before any loader sees it (:func:`check_model_size`).

``--allow-large`` on the command line, or the environment variable
:data:`ALLOW_LARGE_ENV` set to ``1``, lifts the count ceilings and lets the memory estimate
reach the whole RAM (beyond it a command is always refused). The command-line flag sets
the variable, so that the worker processes of a LocalCluster see it too; workers of a
remote cluster need it in their own environment.
"""

from __future__ import annotations

import argparse
import json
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
MAX_NESTING = 16  # levels of tables and arrays in a file (a scenario's deepest: 4)
MAX_STRING_CHARS = 4096  # characters of a string value, a path included (Linux's PATH_MAX)
MAX_NAME_CHARS = 255  # characters of a name, a label, a key (NAME_MAX)
MAX_INT = 2**63 - 1  # every integer field: the compiled loop's int64
MAX_MODEL_LINKS = 1000  # links, bodies or joints of a URDF or MJCF model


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


def _short(text: str, chars: int = 40) -> str:
    """The head of a long string, for a message (``'xxxx…' (1000000 characters)``)."""
    if len(text) <= chars:
        return repr(text)
    return f"{text[:chars]!r}… ({len(text)} characters)"


def check_name(field: str, value: object, what: str = "a name") -> None:
    """Refuse a name or label longer than :data:`MAX_NAME_CHARS` characters.

    Raises
    ------
    ConfigError
        Naming ``field`` and the length.
    """
    if isinstance(value, str) and len(value) > MAX_NAME_CHARS:
        raise ConfigError(
            field,
            f"{what} of {len(value)} characters, more than {MAX_NAME_CHARS}: {_short(value)}",
        )


def check_data(data: object, prefix: str = "", nesting: int = MAX_NESTING) -> None:
    """Refuse parsed input (a TOML file's tables, a dict of overrides) no real file holds.

    Iterative, in one pass over the values: tables and arrays nested more than ``nesting``
    levels, a string of more than :data:`MAX_STRING_CHARS` characters, a key of more than
    :data:`MAX_NAME_CHARS`, an integer beyond :data:`MAX_INT` in magnitude.

    Raises
    ------
    ConfigError
        Naming the dotted path of the value (``prefix`` first).
    """
    stack: list[tuple[str, object, int]] = [(prefix, data, 0)]
    while stack:
        where, value, depth = stack.pop()
        if isinstance(value, str):
            if len(value) > MAX_STRING_CHARS:
                raise ConfigError(
                    where,
                    f"a string of {len(value)} characters, more than {MAX_STRING_CHARS}: "
                    f"{_short(value)}",
                )
            continue
        if isinstance(value, int) and not isinstance(value, bool):
            if abs(value) > MAX_INT:
                raise ConfigError(where, f"the integer {count_text(value)} is beyond ±2**63 - 1")
            continue
        if isinstance(value, dict):
            items = list(value.items())
        elif isinstance(value, list | tuple):
            items = list(enumerate(value))
        else:
            continue
        if depth >= nesting and items:
            raise ConfigError(where, f"tables and arrays nested more than {nesting} levels deep")
        for key, item in items:
            if isinstance(key, str):
                if len(key) > MAX_NAME_CHARS:
                    raise ConfigError(
                        where,
                        f"a key of {len(key)} characters, more than {MAX_NAME_CHARS}: "
                        f"{_short(key)}",
                    )
                name = key if key and key.isprintable() else json.dumps(key)  # "", a newline
                path = f"{where}.{name}" if where else name
            else:
                path = f"{where}[{key}]"
            stack.append((path, item, depth + 1))


def check_int(field: str, value: int, low: int = 0, high: int = MAX_INT) -> None:
    """Refuse an integer field outside ``[low, high]`` (``high`` at most :data:`MAX_INT`).

    Raises
    ------
    ConfigError
        ``"<field>: must be an integer in [low, high], got <value>"``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        shown = count_text(value) if isinstance(value, int) else repr(value)
        raise ConfigError(field, f"must be an integer in [{low}, {count_text(high)}], got {shown}")


def int_flag(text: str, low: int) -> int:
    """A command-line integer within ``[low, MAX_INT]``, for an ``argparse`` type.

    Raises
    ------
    ValueError
        For text that is not an integer (``argparse`` names the flag and the text).
    argparse.ArgumentTypeError
        Below ``low`` or beyond :data:`MAX_INT`.
    """
    value = int(text)
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
    if value > MAX_INT:
        raise argparse.ArgumentTypeError(f"must be at most 2**63 - 1, got {text}")
    return value


_MODEL_TAGS = {"robot": ("link", "joint"), "mujoco": ("body", "joint", "freejoint")}
MAX_INCLUDED_FILES = 1000  # files an MJCF may include, transitively, for the count


def check_model_size(path: str | os.PathLike[str], field: str = "urdf") -> None:
    """Refuse a URDF or MJCF file of more than :data:`MAX_MODEL_LINKS` links, bodies or
    joints, counted in its XML before a loader sees it (Pinocchio's and MuJoCo's loaders
    recurse along a chain and crash on a long one). The largest robots shipped by
    example-robot-data have under 100 links. An MJCF's ``<include>`` files count with it
    (relative to its folder, as MuJoCo reads them).

    The count streams the files (:func:`xml.etree.ElementTree.iterparse`); a file that is
    not well-formed XML, or an include that is not there, is left to the loader, which
    says why.

    Raises
    ------
    ConfigError
        Naming ``field``, the count and the limit.
    """
    import xml.etree.ElementTree as ET

    main = os.fspath(path)
    counts: dict[str, int] = {}
    tags: tuple[str, ...] = ()
    queue, seen = [main], {os.path.abspath(main)}
    while queue:
        file = queue.pop()
        if not os.path.isfile(file):  # a FIFO or device would block the count: the
            continue  # loader's own checks refuse what is not a regular file
        try:
            for event, element in ET.iterparse(file, events=("start", "end")):
                if not tags:
                    tags = _MODEL_TAGS.get(element.tag, ())
                    if not tags:
                        return  # neither a URDF nor an MJCF: the loader says what it is
                if event == "end":
                    element.clear()  # a streamed count: no tree is kept
                    continue
                if element.tag == "include" and element.get("file") and "body" in tags:
                    included = os.path.join(os.path.dirname(main), element.get("file", ""))
                    if os.path.abspath(included) not in seen and len(seen) < MAX_INCLUDED_FILES:
                        seen.add(os.path.abspath(included))
                        queue.append(included)
                if element.tag in tags:
                    counts[element.tag] = counts.get(element.tag, 0) + 1
                    if counts[element.tag] > MAX_MODEL_LINKS:
                        raise ConfigError(
                            field,
                            f"{main}: more than {MAX_MODEL_LINKS} <{element.tag}> elements "
                            f"(at most {MAX_MODEL_LINKS} links, bodies or joints per model)",
                        )
        except (ET.ParseError, OSError, RecursionError):
            continue  # the loader says why

"""``robosmc sweep``: a study's rows in chunks on Dask workers, each chunk stored when done.

The driver (this process) validates the study, opens the store, finds the rows no valid
chunk file holds yet, splits them into chunks (never across controllers, nor across grid
points when the grid varies a field a batch must share) and submits one Dask task per chunk.
A task rebuilds its scenarios from the chunk's base scenario and per-row overrides and runs
them through :func:`robosmc.simulate_batch` on the worker. As tasks finish
(:func:`distributed.as_completed`), their results are written to the store at once.

Reliability:

- a worker that dies mid-task (killed, out of memory, a crash in native code) loses
  nothing that was stored; the scheduler reruns its task elsewhere, and if the scheduler
  gives up on a task (:class:`distributed.KilledWorker`) the driver resubmits it, up to
  ``max_attempts`` times;
- an interrupted driver (Ctrl-C, a crash, a reboot) leaves every chunk stored so far;
  the same command resumes and computes only what is missing;
- results do not depend on the chunking or the number of workers, because the batched
  engine's results do not depend on batch composition or threads.

Where the work runs: a :class:`distributed.LocalCluster` of ``workers`` single-threaded
worker processes that the driver starts when no scheduler address is given (the best
throughput on one machine: one process per core, each running its chunk on one thread), or
any running Dask scheduler (``tcp://host:8786``) with workers that can import robosmc.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import itertools
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from robosmc._io import atomic_write_text
from robosmc.config import dump_toml
from robosmc.errors import ConfigError, RobosmcError
from robosmc.limits import (
    NO_WORKER_TIMEOUT_S,
    WORKER_TIMEOUT_ENV,
    check_workers,
    cpu_count,
)
from robosmc.outdir import SAMPLES_DIR, check_entries, make_dirs
from robosmc.progress import Progress
from robosmc.studies.spec import StudySpec
from robosmc.studies.store import open_study_folder

MAX_AUTO_CHUNK = 250  # rows per task at most when the size is chosen automatically
TASKS_PER_WORKER = 8  # automatic chunk size: about this many tasks per worker thread
WAIT_FOR_WORKERS_S = 600  # --scheduler with --workers N: how long to wait for N workers
CONNECT_TIMEOUT_S = 10  # --scheduler: how long to wait for its answer
POLL_S = 1.0  # how often the driver checks its cluster while it waits [s]
WAIT_S = 0.02  # the driver's sleep between looks at its finished tasks [s]
FETCH_TIMEOUT_S = 30.0  # a finished task's result not fetched in this long: its worker died
WORKER_BYTES = 256 * 2**20  # memory of one LocalCluster worker process, robosmc imported

_BATCH_LOCK = threading.Lock()  # a batch takes the worker's threads: one at a time per process


class StudyError(RobosmcError):
    """A study that could not be completed (a task failed for good, no scheduler...).

    Not a bad input: the command line exits with :attr:`exit_code` 1.
    """

    exit_code = 1


# --------------------------------------------------------------------------- the task


@dataclass(frozen=True)
class ChunkTask:
    """One Dask task: rows ``start <= row < stop`` of one controller.

    Attributes
    ----------
    start, stop : int
        The rows.
    base : dict
        The controller's base scenario, as :func:`robosmc.config.scenario_to_dict` writes it.
    overrides : tuple of dict
        Dotted-path overrides of each row (``stop - start`` of them).
    threads : int or None
        Threads of the batched engine (None: the worker's thread count).
    infos : tuple of dict
        The rows' :meth:`~robosmc.studies.spec.StudySpec.row_info`, kept by the driver for
        the store (not sent to the worker).
    """

    start: int
    stop: int
    base: dict[str, Any]
    overrides: tuple[dict[str, Any], ...]
    threads: int | None = None
    infos: tuple[dict[str, Any], ...] = field(default=(), compare=False, repr=False)

    def __reduce__(self):  # the worker needs no row infos
        return (ChunkTask, (self.start, self.stop, self.base, self.overrides, self.threads))

    @property
    def size(self) -> int:
        return self.stop - self.start


def _worker_threads() -> int | None:
    try:
        from distributed import get_worker

        nthreads = int(get_worker().state.nthreads)
    except (ImportError, ValueError, AttributeError):
        return None
    import numba

    return max(1, min(nthreads, numba.config.NUMBA_NUM_THREADS))


def run_chunk(task: ChunkTask) -> dict[str, Any]:
    """Run one chunk with the batched engine (called on a Dask worker).

    Returns
    -------
    dict
        ``start``, ``stop``, ``metrics`` (metric → array (B, n)), ``status`` (B,),
        ``t_stop`` (B,), ``reasons`` (B,), ``wall_s`` and ``host`` (``hostname:pid``).
    """
    from robosmc.config import scenario_from_dict, with_overrides
    from robosmc.sim.simulate import simulate_batch

    tic = time.perf_counter()
    base = scenario_from_dict(task.base)
    scenarios = [with_overrides(base, over) for over in task.overrides]
    threads = task.threads if task.threads is not None else _worker_threads()
    with _BATCH_LOCK:  # several tasks of one multi-threaded worker take turns
        # One kernel per law for every mix of hardware stages: a study's small chunks
        # would otherwise compile up to three (specialize, simulate_batch).
        res = simulate_batch(scenarios, threads=threads, specialize=False)
    return {
        "start": task.start,
        "stop": task.stop,
        "metrics": res.metrics,
        "status": res.status,
        "t_stop": res.t_stop,
        "reasons": list(res.reasons),
        "wall_s": time.perf_counter() - tic,
        "host": f"{socket.gethostname()}:{os.getpid()}",
    }


def make_tasks(
    spec: StudySpec, ranges: Sequence[tuple[int, int]], chunk_size: int
) -> list[ChunkTask]:
    """Chunk tasks of at most ``chunk_size`` rows covering ``ranges``, the controllers' in
    turn.

    The batched engine compiles a kernel per law on its first use (a minute or so, then
    cached on disk): taken in turn, the workers' first tasks are of different laws and
    compile different kernels at once, where tasks in row order would have every worker
    compile the first law's.
    """
    bases: dict[str, dict[str, Any]] = {}
    by_law: dict[str, list[ChunkTask]] = {}
    for a, b in ranges:
        for start in range(a, b, chunk_size):
            stop = min(start + chunk_size, b)
            infos = [spec.row_info(r) for r in range(start, stop)]
            controller = infos[0]["controller"]
            if controller not in bases:
                bases[controller] = spec.controller_base(controller).to_dict()
            overrides = tuple(i["overrides"] for i in infos)
            task = ChunkTask(start, stop, bases[controller], overrides, infos=tuple(infos))
            by_law.setdefault(controller, []).append(task)
    turns = itertools.zip_longest(*by_law.values())
    return [task for turn in turns for task in turn if task is not None]


def auto_chunk_size(n_rows: int, n_threads: int) -> int:
    """About :data:`TASKS_PER_WORKER` tasks per worker thread, at most MAX_AUTO_CHUNK rows."""
    return max(1, min(MAX_AUTO_CHUNK, math.ceil(n_rows / (TASKS_PER_WORKER * max(n_threads, 1)))))


# --------------------------------------------------------------------------- the cluster

SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
MAX_ADDRESS_LENGTH = 1000


def check_scheduler_address(address: str) -> str:
    """Refuse what cannot be a Dask scheduler address; return it.

    An address is ``scheme://host:port`` with a Dask scheme (:data:`SCHEDULER_SCHEMES`), or
    ``host:port`` (TCP).

    Raises
    ------
    ConfigError
        Naming ``--scheduler``: a web address (``http://``: a dashboard, not a scheduler), an
        unknown scheme, no port or a port outside 1–65535, control characters, or an
        address longer than :data:`MAX_ADDRESS_LENGTH` characters.
    """
    field = "--scheduler"
    if not isinstance(address, str) or not address.strip():
        raise ConfigError(field, f"must be an address like tcp://host:8786, got {address!r}")
    if len(address) > MAX_ADDRESS_LENGTH:
        raise ConfigError(field, f"an address of {len(address)} characters is not an address")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in address) or " " in address:
        raise ConfigError(field, f"{address!r} holds a space or a control character")
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme in ("http", "https"):
        raise ConfigError(
            field,
            f"{address!r} is a web address (a dashboard?); a Dask scheduler's address is "
            "tcp://host:8786",
        )
    if scheme not in SCHEDULER_SCHEMES:
        raise ConfigError(
            field, f"unknown scheme {scheme!r} in {address!r} (known: tcp, tls, ws, wss, ucx)"
        )
    if scheme == "inproc":
        return address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(
            field, f"{address!r} is not host:port with a port in 1-65535 (tcp://host:8786)"
        )
    return address


def check_local_workers(workers: int | None) -> int:
    """The LocalCluster's worker count (default: the CPU count), refused beyond the limits.

    Raises
    ------
    ConfigError
        Naming ``--workers``: more than :data:`~robosmc.limits.MAX_WORKERS_PER_CPU` per CPU
        core, or more memory than the machine has (:data:`WORKER_BYTES` each).
    """
    n = workers or cpu_count()
    check_workers(n, "--workers", WORKER_BYTES)
    return n


async def _identity(address: str, timeout: float) -> dict[str, Any]:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout: float | None = None) -> dict[str, Any]:
    """Ask ``address`` who it is, within ``timeout`` seconds (default
    :data:`CONNECT_TIMEOUT_S`); return the scheduler's identity.

    Raises
    ------
    StudyError
        If nothing answers in time, or what answers is not a Dask scheduler (a web server,
        a dashboard, another protocol).
    """
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    try:
        info = asyncio.run(asyncio.wait_for(_identity(address, timeout), timeout + 1.0))
    except TimeoutError:
        raise StudyError(
            f"cannot reach a Dask scheduler at {address}: no answer within {timeout:g} s"
        ) from None
    except OSError as exc:  # refused, unroutable, no route: Dask's message says which
        raise StudyError(f"cannot reach a Dask scheduler at {address}: {exc}") from None
    except Exception as exc:  # a web server's answer read as a frame can be anything
        why = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        raise StudyError(
            f"cannot reach a Dask scheduler at {address}: it does not answer as one ({why})"
        ) from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise StudyError(f"{address} answers, but not as a Dask scheduler")
    return info


_NOISY = ("distributed", "tornado", "asyncio")


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own logging silenced (its teardown after a lost scheduler logs dozens of lines)."""
    names = [n for n in logging.root.manager.loggerDict if n.partition(".")[0] in _NOISY]
    loggers = [logging.getLogger(name) for name in (*_NOISY, *names)]
    levels = [log.level for log in loggers]
    for log in loggers:
        log.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for log, level in zip(loggers, levels, strict=True):
            log.setLevel(level)


def _close(closing: Any, timeout: float) -> None:
    with _quiet_dask(), contextlib.suppress(Exception):
        closing.close(timeout=timeout)


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    quiet: bool = True,
) -> Iterator[Any]:
    """A :class:`distributed.Client`: to ``scheduler``, or to a LocalCluster started here.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``). None starts a LocalCluster of
        ``workers`` single-threaded worker processes on loopback, closed on exit.
    workers : int, optional
        LocalCluster: its number of worker processes (default: the CPU count). With a
        scheduler: wait until at least this many workers are connected.
    quiet : bool
        Silence Dask's own logging while the client is open (what fails is raised, in one
        line); False keeps its warnings and errors.

    Raises
    ------
    ConfigError
        For a malformed scheduler address (:func:`check_scheduler_address`) or a
        LocalCluster beyond the limits (:func:`check_local_workers`).
    StudyError
        If the scheduler cannot be reached or is not one (:func:`probe_scheduler`, within
        :data:`CONNECT_TIMEOUT_S`), or too few workers connect within
        :data:`WAIT_FOR_WORKERS_S`.
    """
    require_distributed()
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if quiet:
            stack.enter_context(_quiet_dask())
        yield from _client(Client, LocalCluster, scheduler, workers, quiet)


def _client(Client, LocalCluster, scheduler, workers, quiet) -> Iterator[Any]:
    level = logging.ERROR if quiet else logging.WARNING
    if scheduler:
        check_scheduler_address(scheduler)
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except Exception as exc:
            why = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            raise StudyError(f"cannot reach the Dask scheduler at {scheduler}: {why}") from None
        try:
            if workers:
                try:
                    client.wait_for_workers(workers, timeout=WAIT_FOR_WORKERS_S)
                except TimeoutError:
                    have = len(client.nthreads())
                    raise StudyError(
                        f"{scheduler}: {have} of the {workers} workers asked for connected "
                        f"within {WAIT_FOR_WORKERS_S} s"
                    ) from None
            yield client
        finally:
            _close(client, CONNECT_TIMEOUT_S)
        return
    n = check_local_workers(workers)
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
        silence_logs=level,
    )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            _close(client, CONNECT_TIMEOUT_S)
    except StudyError:  # its workers lost (stopped, hung): closing need not wait for them
        _kill_workers(cluster)
        raise
    finally:
        _close(cluster, CONNECT_TIMEOUT_S)


def require_distributed() -> None:
    """Raise :class:`StudyError`, naming the extra to install, where Dask distributed is
    not installed; imports nothing."""
    if importlib.util.find_spec("distributed") is None:
        raise StudyError(
            "robosmc sweep, tune and hardware need Dask distributed: "
            "pip install 'robosmc[studies]'"
        )


def check_run_settings(scheduler: str | None, workers: int | None) -> None:
    """Every check of a sweep's cluster settings that needs no cluster; writes nothing.

    Dask distributed installed (:func:`require_distributed`), the scheduler's address
    (:func:`check_scheduler_address`) or the LocalCluster's size
    (:func:`check_local_workers`), and :data:`~robosmc.limits.WORKER_TIMEOUT_ENV`
    (:func:`worker_timeout_s`): refused before any folder is made, not after.
    """
    require_distributed()
    if scheduler:
        check_scheduler_address(scheduler)
    else:
        check_local_workers(workers)
    worker_timeout_s()


def _kill_workers(cluster: Any) -> None:
    """SIGKILL the worker processes of a LocalCluster this process started (a stopped
    process takes no SIGTERM, and the cluster's close would wait for each)."""
    import signal

    for pid in _local_worker_pids(SimpleNamespace(cluster=cluster)):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def worker_timeout_s() -> float:
    """How long a sweep waits with no worker before it stops [s]: the environment variable
    :data:`~robosmc.limits.WORKER_TIMEOUT_ENV` (``robosmc sweep --worker-timeout S`` sets
    it), else :data:`~robosmc.limits.NO_WORKER_TIMEOUT_S`.

    Raises
    ------
    ConfigError
        Naming the variable, for a value that is not a positive number of seconds.
    """
    text = os.environ.get(WORKER_TIMEOUT_ENV, "").strip()
    if not text:
        return NO_WORKER_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(WORKER_TIMEOUT_ENV, f"must be a number of seconds > 0, got {text!r}")
    return value


def _n_threads(client: Any) -> int:
    return max(1, sum(client.nthreads().values()))


class _Watch:
    """The cluster's pulse, taken every :data:`POLL_S` while the driver waits for results.

    A worker is alive while the scheduler hears its heartbeat: its ``last_seen``, on the
    scheduler's clock, is brought to this one's by the least difference the polls have seen
    (so a skew between the clocks does not matter, and a heartbeat sent just before the
    worker stopped, polled late, counts from when it was sent); a worker process
    of the driver's own LocalCluster, also while it runs (a process busy importing robosmc
    for its first task may miss a few heartbeats; a stopped one is not running). :meth:`check`
    raises :class:`StudyError` once the scheduler has had no running worker that is alive
    (none connected, every one dead, or stopped: ``SIGSTOP``, a hung host, which the
    scheduler keeps for minutes), or has not answered, for ``worker_timeout`` seconds.
    """

    def __init__(self, client: Any, worker_timeout: float):
        self.client = client
        self.timeout = worker_timeout
        self.last_seen = self.last_answer = time.monotonic()
        self.next_poll = 0.0
        self.beats: dict[str, Any] = {}  # running worker -> its last heartbeat, as polled
        # This clock minus the scheduler's, over-estimated by the least delay between a
        # heartbeat and the poll that saw it: a heartbeat's time here, whatever the skew.
        self.offset = math.inf

    def wait_s(self, longest: float) -> float:
        """How long a fetch may wait: at most ``longest``, and not past the moment the
        cluster would count as lost (a fetch from a stopped worker never returns)."""
        left = self.last_seen + self.timeout - time.monotonic() + POLL_S
        return max(0.5, min(longest, left))

    def check(self) -> None:
        now = time.monotonic()
        if now < self.next_poll:
            return
        self.next_poll = now + POLL_S
        client = self.client
        try:
            info = client.sync(client.scheduler.identity, callback_timeout=max(POLL_S, 5.0))
        except Exception:  # the scheduler is gone, or does not answer
            info = None
        else:
            self.last_answer = now
        if isinstance(info, dict):
            workers = info.get("workers") or {}
            beats = {
                address: w.get("last_seen")
                for address, w in workers.items()
                if isinstance(w, dict) and w.get("status") == "running" and w.get("nthreads")
            }
            times = [b for b in beats.values() if isinstance(b, int | float)]
            if times:  # the latest heartbeat, on this process's clock
                self.offset = min(self.offset, *(now - b for b in times))
                self.last_seen = max(self.last_seen, max(times) + self.offset)
            elif beats:
                self.last_seen = now  # a scheduler that reports no heartbeats: running is alive
            if any(address not in self.beats for address in beats):
                self.last_seen = now  # a worker connected
            if any(_process_running(pid) for pid in _local_worker_pids(client)):
                self.last_seen = now  # busy (importing, unpickling), neither stopped nor dead
            self.beats = beats
        where = getattr(client, "scheduler", None)
        where = getattr(where, "address", None) or "the scheduler"
        if info is None and now - self.last_answer > self.timeout:
            raise StudyError(
                f"lost the Dask scheduler ({where}): no answer for {self.timeout:g} s; the "
                "chunks stored so far are kept and the same command resumes"
            )
        if now - self.last_seen > self.timeout:
            raise StudyError(
                f"no Dask worker at {where} for {self.timeout:g} s (every worker died, "
                "stopped or none connected: none sent a heartbeat); the chunks stored so far "
                "are kept and the same command resumes"
            )


def _local_worker_pids(client: Any) -> list[int]:
    """The worker processes of the LocalCluster behind ``client`` (none for a scheduler
    elsewhere, whose workers only their heartbeats vouch for)."""
    cluster = getattr(client, "cluster", None)
    pids = []
    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(getattr(getattr(nanny, "process", None), "process", None), "pid", None)
        if isinstance(pid, int):
            pids.append(pid)
    return pids


def _process_running(pid: int) -> bool:
    """Whether process ``pid`` runs or waits (Linux ``/proc``): False when it is stopped
    (``SIGSTOP``, traced), a zombie, gone, or where the system does not say."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in (b"T", b"t", b"Z", b"X", b"x")


@dataclass(frozen=True)
class TaskDone:
    """A finished task, as the driver's callbacks see it."""

    task: ChunkTask
    result: dict[str, Any]
    attempt: int


def run_tasks(
    client: Any,
    tasks: Sequence[ChunkTask],
    on_done: Callable[[TaskDone], None],
    *,
    evaluate: Callable[[ChunkTask], dict[str, Any]] = run_chunk,
    max_attempts: int = 3,
    tag: str = "robosmc",
    worker_timeout: float | None = None,
) -> dict[str, int]:
    """Run ``tasks`` on the cluster; call ``on_done`` in this process as each finishes.

    A task whose worker died is rerun by the scheduler (so is a finished one whose result
    was lost with its worker before it was fetched); one the scheduler gave up on
    (:class:`distributed.KilledWorker`) or cancelled is resubmitted, at most
    ``max_attempts`` times in all. Any other error in a task stops everything and raises
    :class:`StudyError`; so does a cluster that has had no running worker, or a scheduler
    that has not answered, for ``worker_timeout`` seconds (default
    :func:`worker_timeout_s`; every worker killed, none connected, the scheduler gone):
    what ``on_done`` stored is kept.

    Returns
    -------
    dict
        ``resubmitted``: how many resubmissions were needed.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    def submit(task: ChunkTask, attempt: int):
        key = f"{tag}-rows-{task.start}-{task.stop}-try{attempt}"
        return client.submit(evaluate, task, key=key, pure=False)

    pending = {}
    for task in tasks:
        pending[submit(task, 1)] = (task, 1)
    resubmitted = 0
    ac = as_completed(list(pending))

    def retry(fut, task: ChunkTask, attempt: int, why: BaseException | None) -> None:
        nonlocal resubmitted
        pending.pop(fut, None)
        fut.release()
        if attempt >= max_attempts:
            raise StudyError(
                f"rows {task.start}-{task.stop - 1} failed {attempt} times; last: "
                f"{type(why).__name__}: {why}"
            ) from why
        resubmitted += 1
        new = submit(task, attempt + 1)
        pending[new] = (task, attempt + 1)
        ac.add(new)

    watch = _Watch(client, worker_timeout_s() if worker_timeout is None else worker_timeout)
    fetch_s = max(1.0, min(watch.timeout, FETCH_TIMEOUT_S))

    def handle(fut) -> None:
        task, attempt = pending[fut]
        if fut.status == "finished":
            try:
                result = fut.result(timeout=watch.wait_s(fetch_s))
            except Exception:  # its result was lost with its worker while fetched
                if fut.status != "error":
                    ac.add(fut)  # the scheduler computes it again
                    watch.next_poll = 0.0  # its worker may be stopped: look at once
                    return
            else:
                pending.pop(fut)
                fut.release()
                on_done(TaskDone(task, result, attempt))
                return
        if fut.status == "error":
            exc = fut.exception()
            if isinstance(exc, KilledWorker):
                retry(fut, task, attempt, exc)
                return
            pending.pop(fut)
            fut.release()
            raise StudyError(
                f"rows {task.start}-{task.stop - 1} failed (attempt {attempt}): "
                f"{type(exc).__name__}: {exc}"
            ) from exc
        if fut.status == "cancelled":
            watch.next_poll = 0.0
            watch.check()  # cancelled by a scheduler that is going away?
            retry(fut, task, attempt, None)
            return
        ac.add(fut)  # finished, then lost with its worker: it is being recomputed

    try:
        while not ac.is_empty():
            batch = ac.next_batch(block=False) if ac.has_ready() else []
            for fut in batch:
                watch.check()  # between fetches too: each may wait fetch_s on a lost worker
                handle(fut)
            watch.check()
            if not batch:
                time.sleep(WAIT_S)
    finally:
        if pending:
            with _quiet_dask(), contextlib.suppress(Exception):
                client.cancel(list(pending), force=True)
    return {"resubmitted": resubmitted}


# --------------------------------------------------------------------------- progress


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


# --------------------------------------------------------------------------- the driver


@dataclass(frozen=True)
class ChunkRecord:
    """A chunk just stored (what ``on_chunk`` callbacks receive)."""

    start: int
    stop: int
    path: Path
    attempt: int
    wall_s: float
    host: str


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_study` did.

    Attributes
    ----------
    out : Path
        The study folder.
    n_rows : int
        Rows of the study.
    rows_reused : int
        Rows already stored (valid chunk files) when it started.
    rows_computed : int
        Rows computed and stored by this call.
    chunks_computed : int
        Chunk files written by this call.
    bad_chunks : tuple of (str, str)
        Chunk files found invalid (quarantined and recomputed) and why.
    resubmitted : int
        Tasks resubmitted after the scheduler gave up on them.
    wall_s : float
        Wall time of the whole call [s].
    compute_s : float
        Wall time from the first submission to the last chunk stored [s].
    chunk_size : int
        Rows per task.
    report : Path or None
        ``report.md``, when written.
    """

    out: Path
    n_rows: int
    rows_reused: int
    rows_computed: int
    chunks_computed: int
    bad_chunks: tuple[tuple[str, str], ...]
    resubmitted: int
    wall_s: float
    compute_s: float
    chunk_size: int
    report: Path | None = None
    hosts: tuple[str, ...] = field(default=())


def run_study(
    spec: StudySpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
    report: bool = True,
    evaluate: Callable[[ChunkTask], dict[str, Any]] = run_chunk,
    on_chunk: Callable[[ChunkRecord], None] | None = None,
    max_attempts: int = 3,
) -> SweepResult:
    """Run (or resume) a study on Dask and store its results in ``out``.

    Parameters
    ----------
    spec : StudySpec
        The validated study (:func:`robosmc.studies.load_study`).
    out : str or Path
        The study folder: ``study.json``, ``chunks/``, and the summary.
    scheduler : str, optional
        Address of a running Dask scheduler; None starts a LocalCluster here.
    workers : int, optional
        Worker processes of the LocalCluster (default: CPU count); with ``scheduler``, the
        number of workers to wait for.
    chunk_size : int, optional
        Rows per task (default: the study file's ``chunk_size``, else about
        :data:`TASKS_PER_WORKER` tasks per worker thread). Results do not depend on it.
    progress : bool
        Status lines on stderr, and a progress bar on a terminal
        (:class:`robosmc.progress.Progress`).
    report : bool
        Write the summary (tables, figures, ``report.md``) when all rows are stored.
    evaluate : callable
        The function a worker calls on a :class:`ChunkTask` (default :func:`run_chunk`).
    on_chunk : callable, optional
        Called in this process after each chunk is stored, with a :class:`ChunkRecord`.
    max_attempts : int
        Submissions of one task at most when workers keep dying under it.

    Returns
    -------
    SweepResult

    Raises
    ------
    StoreError, robosmc.outdir.OutputDirError
        If ``out`` holds another study's or another job's results, or another process
        writes into it (nothing in it is touched then).
    StudyError
        If a task fails for good or the scheduler cannot be reached.
    """
    check_run_settings(scheduler, workers)  # bad settings: refused before the folder is made
    with open_study_folder(spec, out) as store:  # checked, then locked for the whole run
        return _run_locked(
            spec,
            store,
            scheduler,
            workers,
            chunk_size,
            progress,
            report,
            evaluate,
            on_chunk,
            max_attempts,
        )


def _run_locked(
    spec,
    store,
    scheduler,
    workers,
    chunk_size,
    progress,
    report,
    evaluate,
    on_chunk,
    max_attempts,
) -> SweepResult:
    """:func:`run_study`'s work, in the study folder ``store.root`` it holds the lock of."""
    tic = time.perf_counter()
    out = store.root
    scan = store.scan()
    log = Progress("robosmc sweep", spec.n_rows, enabled=progress, completed=scan.n_done)
    for name, why in scan.bad:
        log.say(f"robosmc sweep: recomputing {name}: {why}")
    ranges = scan.missing_ranges(spec.groups())
    n_missing = sum(b - a for a, b in ranges)
    rows_computed = chunks = resubmitted = 0
    hosts: set[str] = set()
    compute_s = 0.0
    size = chunk_size or spec.chunk_size or 0
    log.say(
        f"robosmc sweep: {spec.name}: {spec.n_rows} rows "
        f"({', '.join(spec.controllers)}; {spec.n_grid} grid points × {spec.n_samples} "
        f"samples); {scan.n_done} stored, {n_missing} to run"
    )
    if n_missing:
        with dask_client(scheduler, workers) as client:
            size = size or auto_chunk_size(n_missing, _n_threads(client))
            tasks = make_tasks(spec, ranges, size)
            t_submit = time.perf_counter()

            def store_chunk(done: TaskDone) -> None:
                nonlocal rows_computed, chunks
                res, task = done.result, done.task
                path = store.write_chunk(task.start, task.stop, res, infos=task.infos or None)
                rows_computed += task.size
                chunks += 1
                hosts.add(res.get("host", "?"))
                log.advance(task.size)
                if on_chunk is not None:
                    on_chunk(
                        ChunkRecord(
                            task.start,
                            task.stop,
                            path,
                            done.attempt,
                            float(res.get("wall_s", math.nan)),
                            res.get("host", "?"),
                        )
                    )

            with log:
                stats = run_tasks(
                    client,
                    tasks,
                    store_chunk,
                    evaluate=evaluate,
                    max_attempts=max_attempts,
                    tag=f"robosmc-{spec.fingerprint[:10]}",
                )
            resubmitted = stats["resubmitted"]
            compute_s = time.perf_counter() - t_submit
    report_path = None
    if report:
        from robosmc.studies.summary import write_report

        report_path = write_report(spec, out, progress=progress)
    wall = time.perf_counter() - tic
    log.say(
        f"robosmc sweep: done in {_duration(wall)}: {rows_computed} rows computed, "
        f"{scan.n_done} reused; results in {out}"
    )
    return SweepResult(
        out=out,
        n_rows=spec.n_rows,
        rows_reused=scan.n_done,
        rows_computed=rows_computed,
        chunks_computed=chunks,
        bad_chunks=scan.bad,
        resubmitted=resubmitted,
        wall_s=wall,
        compute_s=compute_s,
        chunk_size=size,
        report=report_path,
        hosts=tuple(sorted(hosts)),
    )


def check_sample_paths(out: str | Path, rows: Sequence[int]) -> None:
    """Refuse to export rows whose ``samples/<row>.toml`` is not a file robosmc may
    replace (a folder, a link, a FIFO); reads only."""
    check_entries(Path(out), (), (SAMPLES_DIR,))
    check_entries(Path(out) / SAMPLES_DIR, [f"{row}.toml" for row in rows])


def export_sample(spec: StudySpec, out: str | Path, row: int) -> Path:
    """Write the complete scenario of ``row`` to ``out/samples/<row>.toml``.

    ``robosmc run out/samples/<row>.toml --out DIR`` reruns that sample alone and gives
    the very numbers stored for it.
    """
    info = spec.row_info(row)
    scenario = spec.sample_scenario(row)
    check_sample_paths(out, [row])
    folder = make_dirs(Path(out) / SAMPLES_DIR)
    path = folder / f"{row}.toml"
    head = [
        f"# Row {row} of study {spec.name!r}: controller {info['controller']}, grid point "
        f"{info['grid']}, random sample {info['sample']}.",
    ]
    if spec.samples:
        head.append(
            f"# Its seed: numpy.random.SeedSequence({spec.seed}, spawn_key=({info['sample']},))"
            f" (noise.seed = {info['overrides']['noise.seed']})."
        )
    head.append(f"# Rerun it alone: robosmc run {path} --out DIR")
    atomic_write_text(path, "\n".join(head) + "\n" + dump_toml(scenario.to_dict()))
    return path

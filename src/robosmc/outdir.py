"""Output folders: each belongs to one job, marked by a manifest and guarded by a lock.

Every command that writes results (``robosmc run``, ``paper``, ``sweep``, ``tune``) writes
into an output folder ``--out``. Such a folder belongs to one *job*:

- its kind (:data:`KINDS`) and identity are recorded in ``DIR/.robosmc.json``
  (:data:`MANIFEST`, with the robosmc version and the folder's creation time). The identity
  is what makes a rerun the same job: the study's fingerprint for a sweep (the meaning of
  its stored rows), the resolved input file for a run or a tune, and the experiment itself
  for ``paper``;
- the same job may write into it again (a rerun refreshes it, a sweep resumes); any other
  job is refused (:class:`OutputDirError`, exit code 2 from the command line) before
  anything is computed or written. So is a folder that holds files robosmc did not write
  (a non-empty folder without a manifest), an input file inside the output folder (it
  would be overwritten), a folder inside another job's folder (that job's refresh would
  replace it), and an ``--out`` that cannot be a folder (an existing file, a path below a
  file, a path under ``/proc``, ``/sys`` or ``/dev``);
- a process that writes into it holds an OS-level lock on ``DIR/.robosmc.lock``
  (:data:`LOCK`, :func:`fcntl.flock`): a second writer is refused with a line naming the
  holder (pid, host, command, start time). The operating system releases the lock when
  its holder exits, however it ends, so a killed process never leaves the folder locked.

See ``docs/studies.md`` (Results and folders).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robosmc.errors import ConfigError

try:  # POSIX; elsewhere the folder lock is not available and writers are not serialised
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

MANIFEST = ".robosmc.json"
LOCK = ".robosmc.lock"
KINDS = ("run", "paper", "sweep", "tune")
FIELD = "--out"
SYSTEM_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))
LEGACY_MARKS = {"sweep": "study.json"}  # folders written before manifests existed
COMMIT_WAIT_S = 30.0  # how long a finished job waits for the lock to store its results


class OutputDirError(ConfigError):
    """An output folder that this job may not write into (names ``--out``)."""

    def __init__(self, message: str):
        super().__init__(FIELD, message)


@dataclass(frozen=True)
class Job:
    """What a command is about to write into an output folder.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    identity : str
        What makes a rerun the same job (a study's fingerprint, a resolved input path).
    inputs : tuple of Path
        Files the job reads; none may lie inside its output folder.
    label : str
        A few words naming the job in messages and in the manifest (its input file, the
        study's name).
    """

    kind: str
    identity: str
    inputs: tuple[Path, ...] = ()
    label: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"job kind must be one of {KINDS}, got {self.kind!r}")


def input_job(kind: str, path: str | Path, *, label: str = "") -> Job:
    """The job of a command that reads one input file: its identity is the resolved path."""
    resolved = Path(path).resolve()
    return Job(kind, str(resolved), (resolved,), label or str(path))


# --------------------------------------------------------------------------- the path


def check_path(out: str | Path) -> Path:
    """Refuse an ``--out`` that cannot be an output folder; returns it resolved.

    Writes nothing.

    Raises
    ------
    OutputDirError
        If ``out`` is an existing file (or a link to one, or a broken link), lies below a
        file, under ``/proc``, ``/sys`` or ``/dev``, or below a folder robosmc may not
        write into, or is no usable path at all (too long, a loop of links).
    """
    try:
        return _check_path(Path(out))
    except (OSError, RuntimeError) as exc:  # ENAMETOOLONG, ELOOP, "Symlink loop"
        why = getattr(exc, "strerror", None) or str(exc)
        raise OutputDirError(f"{out} is not a usable path ({why})") from None


def _check_path(out: Path) -> Path:
    if out.is_symlink() and not out.exists():
        raise OutputDirError(f"{out} is a broken symbolic link")
    resolved = out.resolve()
    for root in SYSTEM_ROOTS:
        if resolved == root or root in resolved.parents:
            raise OutputDirError(f"{out} is under {root}, not a place for results")
    if resolved.exists() and not resolved.is_dir():
        raise OutputDirError(f"{out} is an existing file, not a folder")
    for above in resolved.parents:
        if above.exists():
            if not above.is_dir():
                raise OutputDirError(f"{out} lies below {above}, which is a file")
            if not resolved.exists() and not os.access(above, os.W_OK | os.X_OK):
                raise OutputDirError(f"{out} cannot be created: {above} is not writable")
            break
    if resolved.exists() and not os.access(resolved, os.W_OK | os.X_OK):
        raise OutputDirError(f"{out} is not writable")
    return resolved


# --------------------------------------------------------------------------- the manifest


def read_manifest(out: str | Path) -> dict[str, Any] | None:
    """The manifest of ``out``, or None where there is none.

    Raises
    ------
    OutputDirError
        If the manifest cannot be read.
    """
    path = Path(out) / MANIFEST
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputDirError(f"{path} unreadable ({exc.strerror})") from None
    try:
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("kind") not in KINDS:
            raise ValueError("no kind")
    except ValueError:
        raise OutputDirError(
            f"{path} is not a robosmc manifest; choose another --out or delete that folder"
        ) from None
    return data


def write_manifest(out: str | Path, job: Job) -> Path:
    """Write ``out/.robosmc.json`` for ``job`` (keeps the creation time of an existing one)."""
    from robosmc._version import package_version

    path = Path(out) / MANIFEST
    try:
        held = read_manifest(out)
    except OutputDirError:
        held = None
    created = (held or {}).get("created") or _now()
    data = {
        "kind": job.kind,
        "identity": job.identity,
        "label": job.label,
        "robosmc": package_version(),
        "created": created,
        "updated": _now(),
    }
    _write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _ours(name: str) -> bool:
    """The folder's own bookkeeping (lock, manifest, their temporary files)."""
    return (
        name in (LOCK, MANIFEST)
        or name.startswith(f"{MANIFEST}.")
        or (name.startswith(f".{MANIFEST}.") and name.endswith(".tmp"))
    )


def check_owner(out: str | Path, job: Job) -> Path:
    """Refuse ``out`` unless it is absent, empty, or ``job``'s own folder; writes nothing.

    Parameters
    ----------
    out : str or Path
        The output folder.
    job : Job
        What is about to write into it.

    Returns
    -------
    Path
        ``out`` resolved.

    Raises
    ------
    OutputDirError
        A bad path (:func:`check_path`), a folder of another job or of files robosmc did
        not write, a folder inside another job's folder, or an input file inside it.
    """
    resolved = check_path(out)
    for item in job.inputs:
        src = Path(item).resolve()
        if src == resolved or resolved in src.parents:
            raise OutputDirError(
                f"{out} holds the input {item}, which the results would overwrite; "
                "choose another --out"
            )
    for above in resolved.parents:
        if (above / MANIFEST).is_file():
            outer = read_manifest(above) or {}
            raise OutputDirError(
                f"{out} lies inside {above}, the results of a robosmc {outer.get('kind')} "
                f"({outer.get('label') or '?'}); choose another --out"
            )
    if not resolved.is_dir():
        return resolved
    held = read_manifest(resolved)
    if held is None:
        names = [p.name for p in resolved.iterdir() if not _ours(p.name)]
        legacy = LEGACY_MARKS.get(job.kind)
        if names and not (legacy and legacy in names):
            raise OutputDirError(
                f"{out} is not empty and was not written by robosmc; choose another --out "
                "or an empty folder"
            )
        return resolved
    if held["kind"] != job.kind:
        raise OutputDirError(
            f"{out} holds the results of a robosmc {held['kind']} "
            f"({held.get('label') or '?'}); choose another --out for this {job.kind}"
        )
    if held.get("identity") != job.identity:
        raise OutputDirError(
            f"{out} holds the results of another {job.kind} ({held.get('label') or '?'}); "
            f"choose another --out or delete that folder"
        )
    return resolved


def check_inputs_kept(out: str | Path, names: Sequence[str], job: Job) -> None:
    """Refuse to replace ``out/<name>`` where it is one of the job's input files.

    Catches an input that is the same file as a result by another name (a hard link, a
    link through another path) that :func:`check_owner`'s path comparison cannot see.
    """
    for name in names:
        target = Path(out) / name
        if not target.exists():
            continue
        for item in job.inputs:
            with contextlib.suppress(OSError):
                if os.path.samefile(target, item):
                    raise OutputDirError(
                        f"{target} is the input {item}, which the results would overwrite; "
                        "choose another --out"
                    )


# --------------------------------------------------------------------------- the lock


def _holder_text(fh: Any) -> str:
    with contextlib.suppress(OSError, ValueError):
        fh.seek(0)
        data = json.loads(fh.read() or "{}")
        if data:
            return (
                f"pid {data.get('pid')} on {data.get('host')}, `{data.get('command')}`, "
                f"since {data.get('since')}"
            )
    return "a process that has not said who it is yet"


@contextlib.contextmanager
def folder_lock(out: str | Path, *, wait_s: float = 0.0) -> Iterator[Path]:
    """Hold the lock of folder ``out`` (which must exist) for the block.

    Parameters
    ----------
    out : str or Path
        The folder.
    wait_s : float
        How long to wait for a lock another process holds (0: refuse at once).

    Raises
    ------
    OutputDirError
        If another process holds the lock (the message names it).
    """
    path = Path(out) / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    with os.fdopen(fd, "r+", encoding="utf-8") as fh:
        if fcntl is not None:
            deadline = time.monotonic() + wait_s
            while True:
                try:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise OutputDirError(
                            f"{out} is in use by another robosmc: {_holder_text(fh)}; "
                            "wait for it to finish"
                        ) from None
                    time.sleep(0.2)
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "since": _now(),
        }
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps(holder) + "\n")
        fh.flush()
        try:
            yield path
        finally:
            with contextlib.suppress(OSError):
                fh.seek(0)
                fh.truncate()
            # closing the file releases the lock (so does the process's end)


def ensure_unlocked(out: str | Path) -> None:
    """Refuse at once if another process holds the lock of an existing folder ``out``."""
    if (Path(out) / LOCK).is_file():
        with folder_lock(out):
            pass


def check_before(out: str | Path, job: Job) -> Path:
    """Every check of ``out`` for ``job`` that can run before the job does; writes nothing.

    :func:`check_owner`, and a refusal naming the holder where another process holds the
    folder's lock. Commands call it before they compute anything.
    """
    resolved = check_owner(out, job)
    if resolved.is_dir():
        ensure_unlocked(out)
    return resolved


@contextlib.contextmanager
def claim(out: str | Path, job: Job, verify: Callable[[], None] | None = None) -> Iterator[Path]:
    """Check ``out`` for ``job``, create it, lock it and mark it for the block.

    The checks of :func:`check_owner` run before anything is created and again once the
    lock is held (another writer may have come first), with ``verify`` (a further check
    of the folder's content); then the manifest is written.

    Yields
    ------
    Path
        ``out`` resolved, locked for the block.
    """
    resolved = check_owner(out, job)
    try:
        resolved.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    with folder_lock(resolved):
        check_owner(out, job)
        if verify is not None:
            verify()
        write_manifest(resolved, job)
        yield resolved

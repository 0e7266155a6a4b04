"""Output folders: each belongs to one job, marked by a manifest and guarded by a lock.

Every command that writes results (``robosmc run``, ``paper``, ``sweep``, ``tune``,
``hardware``) writes into an output folder ``--out``. Such a folder belongs to one *job*:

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
  its holder exits, however it ends, so a killed process never leaves the folder locked;
- nothing is written through a symbolic link: the lock is opened without following one
  (``O_NOFOLLOW``) and must be a regular file of robosmc's (empty or naming a holder), the
  manifest and every result are written to a new temporary file and renamed into place;
- a folder holds exactly what its latest job wrote: the manifest lists the job's files,
  and a refresh removes the previous job's files it did not write again (never a file it
  did not write: a folder holding one is refused);
- another job's folder may lie inside a folder only where that folder's kind leaves room
  for it (:func:`nested_allowed`): a run inside a sweep's ``samples/``, the two sweeps
  ``grid/`` and ``point/`` of a hardware study;
- files and folders are created with the modes the umask gives (0644 and 0755 under the
  usual umask 022), staged results included;
- a staging folder (:func:`stage_dir`) holds a mark its process keeps locked, so that the
  next command removes a killed process's (:func:`clean_stages`, :func:`clean_leftovers`)
  and never a live one's;
- an output file outside ``--out`` (``robosmc run --rerun FILE``) passes the same checks
  before any work (:func:`check_output_file`).

See ``docs/studies.md`` (Results and folders).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import socket
import stat
import sys
import tempfile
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
KINDS = ("run", "paper", "sweep", "tune", "hardware")
FIELD = "--out"
SYSTEM_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))
# folders written before manifests existed: a kind and the names that mark its folders
LEGACY_MARKS = {"sweep": ("study.json",), "hardware": ("hardware.json", "grid", "point")}
STAGE_MARK = ".robosmc-stage"  # inside a staging folder, locked by the process filling it
TMP_SUFFIX = ".robosmc-tmp"  # a file being written, renamed into place when complete
HARDWARE_PARTS = ("grid", "point")  # the sweep folders inside a hardware study's folder
SAMPLES_DIR = "samples"  # a sweep's exported rows: run folders may lie inside it
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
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


def input_job(
    kind: str, path: str | Path, *, label: str = "", also: Sequence[str | Path] = ()
) -> Job:
    """The job of a command that reads one input file: its identity is the resolved path.

    ``also``: the further files it reads (a study's base scenario, a robot's URDF or MJCF,
    :func:`scenario_inputs`); none of them may lie inside the output folder either.
    """
    resolved = Path(path).resolve()
    extra = tuple(Path(p).resolve() for p in also)
    return Job(kind, str(resolved), (resolved, *extra), label or str(path))


def scenario_inputs(scenario: Any) -> tuple[Path, ...]:
    """The files a scenario reads besides its own: the robot's ``urdf``, ``mjcf`` and
    ``nominal_urdf`` (resolved), where it names them."""
    robot = getattr(scenario, "robot", None)
    names = (getattr(robot, key, "") for key in ("urdf", "mjcf", "nominal_urdf"))
    return tuple(Path(name).expanduser().resolve() for name in names if name)


# --------------------------------------------------------------------------- modes and files


def _umask() -> int:
    try:  # Linux: the process's umask without changing it
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode of a new file under the umask (0644 under the usual 022)."""
    return 0o666 & ~_umask()


def dir_mode() -> int:
    """The mode of a new folder under the umask (0755 under the usual 022)."""
    return 0o777 & ~_umask()


def temp_file(target: str | Path) -> tuple[int, Path]:
    """A new, empty temporary file beside ``target`` (``O_EXCL``: never an existing file
    or a link), with the umask's mode; returns its descriptor and path.

    Its name ends in :data:`TMP_SUFFIX`, so the folder's writer can tell a leftover of a
    killed process (:func:`clean_leftovers`).
    """
    target = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX, dir=target.parent)
    with contextlib.suppress(OSError):
        os.fchmod(fd, file_mode())
    return fd, Path(tmp)


def write_file(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a new temporary file and an atomic rename.

    Nothing is opened through a link: the temporary file is new (:func:`temp_file`) and the
    rename replaces a link at ``path`` rather than writing where it points.
    """
    path = Path(path)
    fd, tmp = temp_file(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def make_dirs(path: str | Path) -> Path:
    """``mkdir -p`` with the umask's modes; refuses (OSError) where ``path`` is a link."""
    path = Path(path)
    if entry_kind(path) == "link":
        raise OSError(errno.ELOOP, "a symbolic link", str(path))
    path.mkdir(parents=True, exist_ok=True)
    return path


def entry_kind(path: str | Path) -> str | None:
    """What ``path`` itself is (its last part not followed): ``"file"``, ``"dir"``,
    ``"link"``, ``"other"`` (a FIFO, a socket, a device) or None where nothing is."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return "link"
    if stat.S_ISREG(st.st_mode):
        return "file"
    if stat.S_ISDIR(st.st_mode):
        return "dir"
    return "other"


_WHAT = {"link": "a symbolic link", "dir": "a folder", "file": "a file", "other": "not a file"}


def check_entries(
    folder: str | Path,
    files: Sequence[str] = (),
    dirs: Sequence[str] = (),
    field: str = FIELD,
) -> None:
    """Refuse a folder whose named entries are not what robosmc writes there; reads only.

    Each of ``files`` must be absent or a regular file, each of ``dirs`` absent or a
    folder; neither may be a symbolic link (robosmc writes through none), a FIFO or a
    device.

    Raises
    ------
    robosmc.errors.ConfigError
        Naming ``field`` (``--out`` by default) and the entry.
    """
    for names, want in ((files, "file"), (dirs, "dir")):
        for name in names:
            path = Path(folder) / name
            kind = entry_kind(path)
            if kind is not None and kind != want:
                raise ConfigError(
                    field,
                    f"{path} is {_WHAT[kind]}, where robosmc writes {_WHAT[want]}; "
                    "move it away or choose another --out",
                )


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
        If the manifest cannot be read, or is a link or no regular file.
    """
    path = Path(out) / MANIFEST
    try:
        fd = os.open(path, os.O_RDONLY | _NOFOLLOW | _NONBLOCK | _CLOEXEC)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputDirError(
                f"{path} is a symbolic link, not a robosmc manifest; choose another --out"
            ) from None
        raise OutputDirError(f"{path} unreadable ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise OutputDirError(f"{path} is not a file, not a robosmc manifest")
            text = fh.read(1 << 20).decode("utf-8")
    except OSError as exc:
        raise OutputDirError(f"{path} unreadable ({exc.strerror})") from None
    except UnicodeDecodeError:
        text = ""
    try:
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("kind") not in KINDS:
            raise ValueError("no kind")
        files = data.get("files")
        if files is not None and not (
            isinstance(files, list) and all(isinstance(f, str) for f in files)
        ):
            raise ValueError("files")
    except ValueError:
        raise OutputDirError(
            f"{path} is not a robosmc manifest; choose another --out or delete that folder"
        ) from None
    return data


def write_manifest(out: str | Path, job: Job, files: Sequence[str] | None = None) -> Path:
    """Write ``out/.robosmc.json`` for ``job`` (keeps the creation time of an existing one).

    ``files``: the names the job wrote into the folder (a run's, the paper's, a tune's);
    None keeps the list of an existing manifest of the same job, or lists none (a sweep,
    whose store grows).
    """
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
    if files is None and held is not None and held.get("identity") == job.identity:
        files = held.get("files")
    if files is not None:
        data["files"] = sorted(files)
    write_file(path, json.dumps(data, indent=1) + "\n")
    return path


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _ours(name: str) -> bool:
    """The folder's own bookkeeping (lock, manifest, their temporary files)."""
    return (
        name in (LOCK, MANIFEST)
        or name.startswith(f"{MANIFEST}.")
        or (name.startswith(f".{MANIFEST}.") and name.endswith((".tmp", TMP_SUFFIX)))
    )


def is_leftover(path: Path) -> bool:
    """A temporary file or a staging folder robosmc was writing (maybe a killed one's)."""
    kind = entry_kind(path)
    if kind == "file":
        return path.name.startswith(".") and path.name.endswith(TMP_SUFFIX)
    return kind == "dir" and entry_kind(path / STAGE_MARK) == "file"


def nested_allowed(outer: str, rel: Path, kind: str, outer_dir: Path) -> bool:
    """Whether a ``kind`` job's folder may lie at ``rel`` inside a folder of job ``outer``.

    A sweep leaves room for runs inside ``samples/`` (``robosmc run
    DIR/samples/12.toml --out DIR/samples/12``: the sweep's refresh never replaces
    ``samples/``); a hardware study for its sweeps ``grid/`` and ``point/`` and what those
    sweeps leave room for. Anywhere else the outer job's refresh could replace it.
    """
    parts = rel.parts
    if outer == "sweep":
        return kind == "run" and len(parts) >= 2 and parts[0] == SAMPLES_DIR
    if outer == "hardware" and parts and parts[0] in HARDWARE_PARTS:
        if len(parts) == 1:
            return kind == "sweep"
        return (outer_dir / parts[0] / MANIFEST).is_file()  # the sweep's own rule applies
    return False


def _nested_check(resolved: Path, kind: str, what: str, field: str = FIELD) -> None:
    for above in resolved.parents:
        if entry_kind(above / MANIFEST) == "file":
            outer = read_manifest(above) or {}
            rel = resolved.relative_to(above)
            if nested_allowed(str(outer.get("kind")), rel, kind, above):
                continue
            advice = "choose another --out" if field == FIELD else "choose another path"
            message = (
                f"{what} lies inside {above}, the results of a robosmc {outer.get('kind')} "
                f"({outer.get('label') or '?'}); {advice}"
            )
            raise OutputDirError(message) if field == FIELD else ConfigError(field, message)


def _check_bookkeeping(folder: Path) -> None:
    """The lock and the manifest of an existing folder: regular files, not links."""
    for name in (LOCK, MANIFEST):
        kind = entry_kind(folder / name)
        if kind not in (None, "file"):
            raise OutputDirError(
                f"{folder / name} is {_WHAT[kind]}, not robosmc's; choose another --out "
                "or remove it"
            )


def foreign_files(folder: Path, held: dict[str, Any]) -> list[str]:
    """Entries of a job's folder that its manifest does not list (None: lists nothing)."""
    files = held.get("files")
    if files is None:
        return []
    listed = set(files)
    return sorted(
        p.name
        for p in folder.iterdir()
        if p.name not in listed and not _ours(p.name) and not is_leftover(p)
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
        not write, a folder inside another job's folder (:func:`nested_allowed`), an
        input file inside it, or a lock or manifest that is a link or a folder.
    """
    resolved = check_path(out)
    for item in job.inputs:
        src = Path(item).resolve()
        if src == resolved or resolved in src.parents:
            raise OutputDirError(
                f"{out} holds the input {item}, which the results would overwrite; "
                "choose another --out"
            )
    _nested_check(resolved, job.kind, str(out))
    if not resolved.is_dir():
        return resolved
    _check_bookkeeping(resolved)
    held = read_manifest(resolved)
    if held is None:
        names = [p.name for p in resolved.iterdir() if not _ours(p.name) and not is_leftover(p)]
        legacy = LEGACY_MARKS.get(job.kind, ())
        if names and not any(mark in names for mark in legacy):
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
    foreign = foreign_files(resolved, held)
    if foreign:
        raise OutputDirError(
            f"{out} holds {foreign[0]!r}, which robosmc did not write there; move it away "
            "or choose another --out"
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


def check_output_file(
    path: str | Path,
    field: str,
    *,
    inputs: Sequence[str | Path] = (),
    out: str | Path | None = None,
    taken: Sequence[str] = (),
    magic: bytes | None = None,
) -> Path:
    """Refuse an output file (``--rerun FILE``) that robosmc may not write; writes nothing.

    The checks of ``--out`` for a file: not under ``/proc``, ``/sys`` or ``/dev``, not a
    folder, a link, a FIFO or a device, in an existing writable folder, not one of the
    job's ``inputs`` (by path or as the same file), not inside another job's folder
    (:func:`nested_allowed`). Inside the job's own folder ``out`` it may only lie at the
    top and by a name the job does not write itself (``taken``). An existing file is
    replaced only when it starts with ``magic`` (a file of the same format).

    Returns
    -------
    Path
        The path, its folder resolved (the file itself is no link).

    Raises
    ------
    robosmc.errors.ConfigError
        Naming ``field``.
    """
    given = Path(path)
    try:
        if not given.name or given.name in (".", ".."):
            raise ConfigError(field, f"{path} is not a file name")
        parent = given.parent.resolve()
        resolved = parent / given.name
        for root in SYSTEM_ROOTS:
            if resolved == root or root in resolved.parents:
                raise ConfigError(field, f"{path} is under {root}, not a place for results")
        own = Path(out).resolve() if out is not None else None
        kind = entry_kind(resolved)
        if kind not in (None, "file"):
            raise ConfigError(field, f"{path} is {_WHAT[kind]}, not a file robosmc may write")
        for item in inputs:
            src = Path(item).resolve()
            same = kind == "file" and src.exists() and os.path.samefile(resolved, src)
            if src == resolved or same:
                raise ConfigError(field, f"{path} is the input {item}; choose another file")
        if own is not None and (resolved == own or own in resolved.parents):
            if parent != own:
                raise ConfigError(field, f"{path} lies in a folder inside {own}; write it there")
            if given.name in taken or _ours(given.name):
                raise ConfigError(
                    field, f"{path} is the name of one of the results in {own}; choose another"
                )
        else:
            if entry_kind(parent) != "dir":
                why = "does not exist" if entry_kind(parent) is None else "is not a folder"
                raise ConfigError(field, f"{path}: its folder {parent} {why}")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ConfigError(field, f"{path} cannot be written: {parent} is not writable")
            _nested_check(resolved, "", str(path), field)
        if kind == "file" and magic is not None and os.path.getsize(resolved):
            with open(resolved, "rb") as fh:
                if fh.read(len(magic)) != magic:
                    raise ConfigError(
                        field,
                        f"{path} exists and is not a file of this format; robosmc replaces "
                        "only its own: choose another file",
                    )
    except (OSError, RuntimeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ConfigError(field, f"{path} is not a usable path ({why})") from None
    return resolved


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


def _open_lock(path: Path, *, create: bool) -> int | None:
    """Open the lock file ``path`` without following a link; None where it is absent.

    Refuses (:class:`OutputDirError`) a link, a folder, a FIFO or a device, and a file with
    other names (a hard link: truncating it would change that other file).
    """
    flags = os.O_RDWR | _NOFOLLOW | _NONBLOCK | _CLOEXEC | (os.O_CREAT if create else 0)
    try:
        fd = os.open(path, flags, 0o666)
    except FileNotFoundError:
        if create:
            raise OutputDirError(f"{path.parent} cannot hold its lock (it vanished)") from None
        return None
    except OSError as exc:
        kind = entry_kind(path)
        what = _WHAT.get(kind or "", exc.strerror or "unusable")
        raise OutputDirError(
            f"{path} is {what}, not robosmc's lock file; remove it or choose another --out"
        ) from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        os.close(fd)
        what = "a file with other names (a hard link)" if st.st_nlink != 1 else "not a file"
        raise OutputDirError(
            f"{path} is {what}, not robosmc's lock file; remove it or choose another --out"
        )
    return fd


def _acquire(fh: Any, out: str | Path, wait_s: float) -> None:
    if fcntl is None:  # pragma: no cover - Windows
        return
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                raise OutputDirError(
                    f"{out} is in use by another robosmc: {_holder_text(fh)}; "
                    "wait for it to finish"
                ) from None
            time.sleep(0.2)


def _check_lock_text(fh: Any, path: Path) -> None:
    """A lock file robosmc wrote holds nothing or one holder's JSON (a killed holder's)."""
    fh.seek(0)
    text = fh.read(65536)
    if not text.strip():
        return
    try:
        data = json.loads(text)
        if isinstance(data, dict) and "pid" in data:
            return
    except ValueError:
        pass
    raise OutputDirError(
        f"{path} holds something robosmc did not write; remove it or choose another --out"
    )


@contextlib.contextmanager
def folder_lock(out: str | Path, *, wait_s: float = 0.0) -> Iterator[Path]:
    """Hold the lock of folder ``out`` (which must exist) for the block.

    The lock file is opened without following a link and must be robosmc's (a regular
    file with one name, empty or naming a holder): nothing else is ever truncated.

    Parameters
    ----------
    out : str or Path
        The folder.
    wait_s : float
        How long to wait for a lock another process holds (0: refuse at once).

    Raises
    ------
    OutputDirError
        If another process holds the lock (the message names it), or ``out/.robosmc.lock``
        is not robosmc's lock file.
    """
    path = Path(out) / LOCK
    fd = _open_lock(path, create=True)
    with os.fdopen(fd, "r+", encoding="utf-8", errors="replace") as fh:
        _acquire(fh, out, wait_s)
        _check_lock_text(fh, path)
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
    """Refuse at once if another process holds the lock of an existing folder ``out``,
    or its lock file is not robosmc's; writes nothing."""
    path = Path(out) / LOCK
    fd = _open_lock(path, create=False)
    if fd is None:
        return
    with os.fdopen(fd, "r+", encoding="utf-8", errors="replace") as fh:
        _acquire(fh, out, 0.0)
        _check_lock_text(fh, path)


# --------------------------------------------------------------------------- leftovers


def stage_dir(out: str | Path) -> tuple[Path, Any]:
    """A new staging folder beside ``out`` for results to be moved into it.

    The folder ``.<name>.tmp-XXXXXXXX`` holds :data:`STAGE_MARK`, which names ``out`` and is
    locked by this process until :func:`drop_stage`: a later command tells a killed
    process's staging folder (unlocked) from a live one (:func:`clean_stages`).

    Returns
    -------
    (Path, file)
        The folder and the open, locked mark.
    """
    out = Path(out)
    parent = out.resolve().parent
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    try:
        fd = os.open(stage / STAGE_MARK, os.O_RDWR | os.O_CREAT | os.O_EXCL | _NOFOLLOW, 0o600)
        fh = os.fdopen(fd, "r+", encoding="utf-8")
        if fcntl is not None:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write(json.dumps({"out": str(out.resolve()), "pid": os.getpid()}) + "\n")
        fh.flush()
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return stage, fh


def drop_stage(stage: Path, mark: Any) -> None:
    """Remove a staging folder of :func:`stage_dir` (whatever is left in it) and unlock it."""
    shutil.rmtree(stage, ignore_errors=True)
    with contextlib.suppress(OSError):
        mark.close()


def _dead_stage(stage: Path, out: Path | None) -> bool:
    """Whether ``stage`` is a staging folder (of ``out``, if given) no process fills."""
    if entry_kind(stage) != "dir":
        return False
    try:
        fd = os.open(stage / STAGE_MARK, os.O_RDWR | _NOFOLLOW | _NONBLOCK | _CLOEXEC)
    except OSError:
        return False
    with os.fdopen(fd, "r+", encoding="utf-8", errors="replace") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            return False
        try:
            named = json.loads(fh.read(65536) or "{}").get("out")
        except (ValueError, AttributeError):
            return False
        if out is not None and named != str(out):
            return False
        if fcntl is None:  # pragma: no cover - Windows: no way to tell a live one
            return False
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False  # its process is alive and filling it
        return True


def clean_stages(out: str | Path) -> list[Path]:
    """Remove the staging folders of ``out`` that killed processes left beside it.

    Only folders named ``.<name>.tmp-*`` whose :data:`STAGE_MARK` names ``out`` and is
    locked by no process; returns those removed.
    """
    out = Path(out).resolve()
    removed = []
    with contextlib.suppress(OSError):
        for entry in out.parent.iterdir():
            if entry.name.startswith(f".{out.name}.tmp-") and _dead_stage(entry, out):
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
    return removed


def clean_leftovers(folder: str | Path) -> list[Path]:
    """Remove what killed writers left inside ``folder``: files ``.*`` + :data:`TMP_SUFFIX`
    and the manifest's temporary files (only the folder's lock holder may call it), and
    staging folders that no process fills (:func:`clean_stages`). Returns what it removed.
    """
    folder = Path(folder)
    removed = []
    with contextlib.suppress(OSError):
        for entry in folder.iterdir():
            kind = entry_kind(entry)
            temp = entry.name.startswith(".") and entry.name.endswith(TMP_SUFFIX)
            manifest_tmp = entry.name.startswith(f".{MANIFEST}.") and entry.name.endswith(".tmp")
            if kind in ("file", "link") and (temp or manifest_tmp):
                with contextlib.suppress(OSError):
                    entry.unlink()
                    removed.append(entry)
            elif kind == "dir" and ".tmp-" in entry.name and _dead_stage(entry, None):
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
    return removed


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
    created = not resolved.exists()
    try:
        make_dirs(resolved)
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    with folder_lock(resolved):
        try:
            check_owner(out, job)
            if verify is not None:
                verify()
        except BaseException:
            if created:  # refused after all (another writer came first): leave no trace
                with contextlib.suppress(OSError):
                    (resolved / LOCK).unlink()
                    resolved.rmdir()
            raise
        clean_leftovers(resolved)  # a killed writer's, now that this process holds the lock
        write_manifest(resolved, job)
        yield resolved

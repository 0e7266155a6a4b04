"""Writing outputs so that a failed command leaves nothing half-written."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path

from robosmc.outdir import (
    COMMIT_WAIT_S,
    STAGE_MARK,
    Job,
    OutputDirError,
    _ours,
    check_before,
    check_inputs_kept,
    check_owner,
    check_path,
    clean_leftovers,
    clean_stages,
    dir_mode,
    drop_stage,
    entry_kind,
    folder_lock,
    make_dirs,
    read_manifest,
    stage_dir,
    write_file,
    write_manifest,
)


@contextlib.contextmanager
def atomic_output_dir(
    out: str | Path, job: Job | None = None, *, prune: bool = False
) -> Iterator[Path]:
    """Yield a fresh staging folder; on success its files move into ``out``.

    Everything is written into a hidden sibling of ``out`` first. If the block raises, the
    staging folder is removed and ``out`` is left as it was (not even created). On success
    each staged file replaces its namesake in ``out`` by an atomic rename. A staging folder
    of ``out`` that a killed process left is removed first
    (:func:`robosmc.outdir.clean_stages`).

    Parameters
    ----------
    out : str or Path
        The output folder.
    job : robosmc.outdir.Job, optional
        The job writing it. ``out`` is checked for it before the block runs
        (:func:`robosmc.outdir.check_owner`: another job's folder, files robosmc did not
        write, an input inside it) and again at the end under the folder's lock, which
        the files are moved under; the previous job's files that this one did not write
        again are removed, and the folder's manifest lists the new ones. Without a job
        only the path itself is checked (:func:`robosmc.outdir.check_path`).
    prune : bool
        Without a job: remove whatever ``out`` holds that the block did not write (a
        folder of figures that holds exactly the latest ones).

    Raises
    ------
    robosmc.outdir.OutputDirError
        Before the block runs, or at the end (then nothing of the block's output is kept).
    """
    if job is None:
        check_path(out)
    else:
        check_before(out, job)
    out = Path(out)
    parent = out.resolve().parent
    try:
        make_dirs(parent)
        clean_stages(out)
        stage, mark = stage_dir(out)
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    try:
        yield stage
        if job is not None:
            _commit_owned(stage, out, job)
        else:
            _commit(stage, out, prune=prune)
    finally:
        drop_stage(stage, mark)


def _staged(stage: Path) -> list[Path]:
    return [p for p in stage.iterdir() if p.name != STAGE_MARK]


def _remove(path: Path) -> None:
    if entry_kind(path) == "dir":
        shutil.rmtree(path)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _commit(stage: Path, out: Path, *, prune: bool = False, stale: Sequence[str] = ()) -> None:
    """Move the staged files into ``out`` (the whole stage where ``out`` is absent), then
    remove ``stale`` names (and with ``prune`` every other entry) the stage did not hold."""
    items = _staged(stage)
    if not out.exists() and not out.is_symlink():
        with contextlib.suppress(OSError):  # another process created it meanwhile
            (stage / STAGE_MARK).unlink()
            os.chmod(stage, dir_mode())  # mkdtemp's 0700: the umask's mode, like any folder
            os.replace(stage, out)
            return
    names = {item.name for item in items}
    for item in items:
        target = out / item.name
        kind = entry_kind(target)
        if kind == "dir":
            shutil.rmtree(target)
        elif kind is not None and entry_kind(item) == "dir":  # a file or a link in its place
            target.unlink()
        os.replace(item, target)
    for entry in list(out.iterdir()):
        if entry.name in names or _ours(entry.name):
            continue
        if prune or entry.name in stale:
            _remove(entry)


def _commit_owned(stage: Path, out: Path, job: Job) -> None:
    """:func:`_commit` for ``job``, under the folder's lock, then its manifest."""
    try:
        make_dirs(out)
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    with folder_lock(out, wait_s=COMMIT_WAIT_S):
        check_owner(out, job)
        names = [p.name for p in _staged(stage)]
        check_inputs_kept(out, names, job)
        held = read_manifest(out)
        if held is None:
            stale: list[str] = []
        elif held.get("files") is None:  # written before manifests listed their files
            stale = [p.name for p in out.iterdir() if not _ours(p.name)]
        else:
            stale = list(held["files"])
        clean_leftovers(out)
        _commit(stage, out, stale=stale)
        write_manifest(out, job, files=names)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a new temporary file and an atomic rename
    (never through a link; the umask's mode: :func:`robosmc.outdir.write_file`)."""
    write_file(path, text)

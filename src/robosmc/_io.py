"""Writing outputs so that a failed command leaves nothing half-written."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from robosmc.outdir import (
    COMMIT_WAIT_S,
    Job,
    OutputDirError,
    check_before,
    check_inputs_kept,
    check_owner,
    check_path,
    folder_lock,
    write_manifest,
)


@contextlib.contextmanager
def atomic_output_dir(out: str | Path, job: Job | None = None) -> Iterator[Path]:
    """Yield a fresh staging folder; on success its files move into ``out``.

    Everything is written into a hidden sibling of ``out`` first. If the block raises, the
    staging folder is removed and ``out`` is left as it was (not even created). On success
    each staged file replaces its namesake in ``out`` by an atomic rename.

    Parameters
    ----------
    out : str or Path
        The output folder.
    job : robosmc.outdir.Job, optional
        The job writing it. ``out`` is checked for it before the block runs
        (:func:`robosmc.outdir.check_owner`: another job's folder, files robosmc did not
        write, an input inside it) and again at the end under the folder's lock, which
        the files are moved under; then the folder's manifest is written. Without a job
        only the path itself is checked (:func:`robosmc.outdir.check_path`).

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
        parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    try:
        yield stage
        if job is not None:
            _commit_owned(stage, out, job)
        else:
            _commit(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _commit(stage: Path, out: Path) -> None:
    """Move the staged files into ``out`` (the whole stage where ``out`` is absent)."""
    if not out.exists():
        with contextlib.suppress(OSError):  # another process created it meanwhile
            os.replace(stage, out)
            return
    for item in stage.iterdir():
        target = out / item.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(item, target)


def _commit_owned(stage: Path, out: Path, job: Job) -> None:
    """:func:`_commit` for ``job``, under the folder's lock, then its manifest."""
    try:
        out.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"{out} cannot be created ({exc.strerror})") from None
    with folder_lock(out, wait_s=COMMIT_WAIT_S):
        check_owner(out, job)
        check_inputs_kept(out, [p.name for p in stage.iterdir()], job)
        _commit(stage, out)
        write_manifest(out, job)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise

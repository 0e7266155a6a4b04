"""The result store of a study: one Parquet file per finished chunk, written atomically.

Layout of a study folder ``DIR``::

    DIR/.robosmc.json                   the folder's owner (robosmc.outdir): this sweep
    DIR/.robosmc.lock                   locked by the one process writing into DIR
    DIR/study.json                      the study (its rows' fingerprint, sizes, settings)
    DIR/chunks/rows-<start>-<stop>.parquet   rows start <= row < stop, one per chunk
    DIR/quarantine/                     chunk files found corrupt, kept for a post-mortem

A chunk file is written to a hidden temporary file in ``chunks/``, flushed to disk and
renamed over its final name (:func:`os.replace`, atomic on POSIX and Windows), so a chunk
file either exists complete or not at all — whatever kills the process. On reading, each
file is checked: it must parse (Parquet footer, page CRCs), carry this study's fingerprint
and its own row range in its metadata, hold exactly those rows, the expected columns, a
SHA-256 of its content that matches, and rows that say they are what the study says they
are (controller, grid point, sample, seed: :meth:`ChunkStore.row_identity`). An entry of a
chunk file's name that is no regular file (a folder, a link, a FIFO) is never opened. A file
that fails is moved to ``quarantine/`` by the writer, which holds the folder's lock
(:func:`open_study_folder`), and its rows are computed again; a reader skips it and moves
nothing.

``pyarrow.parquet.read_table("DIR/chunks")`` (or pandas' ``read_parquet``) reads every row
at once; :meth:`ChunkStore.load` does so after validating each file.

Columns (one row per closed-loop run): ``row``, ``controller``, ``grid``, ``sample``,
``seed``, ``spawn_key`` (the sample's ``SeedSequence(seed, spawn_key=(spawn_key,))``),
``noise.seed``, the named random factors (``mass_scale``, ``q0_offset``), one column per
overridden dotted path (``robot.m2``, ``initial.q0`` …; arrays as lists), then the results:
``status`` (0 = completed), ``t_stop``, ``reason`` and ``<metric>_j<joint>`` for every
metric of :data:`robosmc.metrics.ALL_METRICS` (NaN where a run diverged or a law has no such
metric).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import re
import stat
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc._io import atomic_write_text
from robosmc.errors import RobosmcError
from robosmc.metrics import ALL_METRICS
from robosmc.outdir import (
    SAMPLES_DIR,
    TMP_SUFFIX,
    Job,
    check_before,
    check_entries,
    claim,
    entry_kind,
    input_job,
    make_dirs,
    scenario_inputs,
    temp_file,
)
from robosmc.robots.build import robot_dof
from robosmc.studies.spec import NAMED_FACTORS, StudySpec

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa

CHUNK_RE = re.compile(r"^rows-(\d{10})-(\d{10})\.parquet$")
META_STUDY = b"robosmc.study"
META_ROWS = b"robosmc.rows"
META_SHA = b"robosmc.sha256"
META_FORMAT = b"robosmc.format"
STORE_FORMAT = "2"  # 2: the fingerprint keeps the controllers' order
# What a sweep writes at the top of its folder: files, and folders (robosmc.outdir rules).
FOLDER_FILES = ("study.json", "summary.csv", "summary.json", "report.md")
FOLDER_DIRS = ("chunks", "quarantine", "figures", SAMPLES_DIR)


class StoreError(RobosmcError):
    """A study folder that cannot be used (another study's results, unreadable files)."""


def study_job(spec: StudySpec, kind: str = "sweep") -> Job:
    """The job of a study command in its output folder (:mod:`robosmc.outdir`).

    A sweep is the same job whenever its rows mean the same (the study's fingerprint); a
    tune, whenever it reads the same study file.
    """
    also = study_inputs(spec)
    if kind == "tune" and spec.source is not None:
        return input_job("tune", spec.source, label=f"study {spec.name!r}", also=also)
    inputs = (Path(spec.source).resolve(),) if spec.source is not None else ()
    label = f"study {spec.name!r}, {spec.n_rows} rows"
    return Job(kind, spec.fingerprint, (*inputs, *also), label)


def study_inputs(spec: StudySpec) -> tuple[Path, ...]:
    """The files a study reads besides its own: ``[study] base`` (a scenario file) and the
    base robot's URDF or MJCF (:func:`robosmc.outdir.scenario_inputs`)."""
    files = list(scenario_inputs(spec.base))
    if spec.source is not None:
        from robosmc.config import read_toml

        try:
            ref = read_toml(spec.source).get("study", {}).get("base", "paper")
        except Exception:  # the study was loaded from it: unreadable now, nothing to add
            ref = "paper"
        if isinstance(ref, str) and ref != "paper":
            path = Path(ref).expanduser()
            if not path.is_absolute():
                path = Path(spec.source).parent / path
            files.append(path.resolve())
    return tuple(files)


@contextlib.contextmanager
def open_study_folder(
    spec: StudySpec, out: str | Path, *, create: bool = True
) -> Iterator[ChunkStore]:
    """The store of ``spec`` in folder ``out``, locked for the block.

    Every check runs before anything in ``out`` is touched: the path and its owner
    (:func:`robosmc.outdir.check_before`), then ``study.json``
    (:meth:`ChunkStore.check_held`). Then the folder is created, locked
    (:func:`robosmc.outdir.claim`), checked again under the lock and opened.

    Parameters
    ----------
    spec : StudySpec
        The study.
    out : str or Path
        Its folder.
    create : bool
        Whether a folder without this study's results may be started (False: the modes
        that only read the stored rows, such as ``--report-only``).

    Raises
    ------
    StoreError, robosmc.outdir.OutputDirError
        If ``out`` may not be used for this study; nothing in it was touched.
    """
    store = check_study_folder(spec, out, create=create)
    verify = functools.partial(store.check_held, required=not create)
    with claim(out, study_job(spec), verify=verify):
        store.open()
        yield store


def check_study_folder(spec: StudySpec, out: str | Path, *, create: bool = True) -> ChunkStore:
    """The checks of :func:`open_study_folder`, reading only; returns the (unopened) store.

    Commands call it before they reach for a cluster, so that a folder they may not use is
    refused first.
    """
    store = ChunkStore(out, spec)
    check_before(out, study_job(spec))
    store.check_held(required=not create)
    return store


def chunk_name(start: int, stop: int) -> str:
    """File name of the chunk holding rows ``start <= row < stop``."""
    return f"rows-{start:010d}-{stop:010d}.parquet"


def metric_columns(n: int) -> list[str]:
    """``<metric>_j<joint>`` for every metric and joint (1-based)."""
    return [f"{m}_j{j + 1}" for m in ALL_METRICS for j in range(n)]


def _content_sha256(table: pa.Table) -> str:
    """SHA-256 of a table's values (column names and values in order), layout-independent."""
    data = table.replace_schema_metadata(None).to_pydict()
    text = json.dumps(data, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class ScanResult:
    """What a study folder holds.

    Attributes
    ----------
    done : array (n_rows,) of bool
        Rows held by a valid chunk file.
    chunks : tuple of (int, int)
        Row ranges of the valid chunk files.
    bad : tuple of (str, str)
        ``(file name, reason)`` of each chunk file found invalid (now in quarantine).
    """

    done: np.ndarray
    chunks: tuple[tuple[int, int], ...]
    bad: tuple[tuple[str, str], ...] = ()

    @property
    def n_done(self) -> int:
        return int(self.done.sum())

    def missing_ranges(self, groups: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
        """Maximal runs of missing rows, split at the group boundaries."""
        out = []
        for g0, g1 in groups:
            missing = ~self.done[g0:g1]
            if not missing.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate(([0], missing.astype(np.int8), [0]))))
            out += [
                (g0 + int(a), g0 + int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
            ]
        return out


@dataclass
class ChunkStore:
    """The Parquet chunk store of one study in folder ``root``.

    Parameters
    ----------
    root : Path
        The study folder (``--out``).
    spec : StudySpec
        The study; its fingerprint marks every file, so results of another study are never
        mixed in.
    """

    root: Path
    spec: StudySpec
    _n: int = field(init=False)

    def __post_init__(self) -> None:
        self.root = Path(self.root)
        self._n = robot_dof(self.spec.base.robot)

    @property
    def chunk_dir(self) -> Path:
        return self.root / "chunks"

    @property
    def quarantine_dir(self) -> Path:
        return self.root / "quarantine"

    # ------------------------------------------------------------------ study.json

    def check_held(self, *, required: bool = False) -> bool:
        """Check, reading only, that ``root`` holds this study if it holds one.

        Parameters
        ----------
        required : bool
            Refuse a folder that holds no study yet.

        Returns
        -------
        bool
            Whether ``root/study.json`` exists (and is this study's).

        Raises
        ------
        StoreError
            If ``root`` holds the results of a different study, or of an older store
            format, or (with ``required``) none.
        """
        check_entries(self.root, FOLDER_FILES, FOLDER_DIRS)  # nothing to trip on after the work
        meta = self.root / "study.json"
        if not meta.is_file():
            if required:
                raise StoreError(
                    f"{self.root} holds no results of study {self.spec.name!r}; run "
                    "robosmc sweep first"
                )
            return False
        try:
            held = json.loads(meta.read_text(encoding="utf-8"))
            if not isinstance(held, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise StoreError(f"{meta}: unreadable ({exc}); remove it to start over") from None
        if held.get("store_format") != STORE_FORMAT:
            raise StoreError(
                f"{self.root} was written by another version of robosmc (store format "
                f"{held.get('store_format')!r}, this one reads {STORE_FORMAT!r}); choose "
                "another --out or delete that folder"
            )
        if held.get("fingerprint") != self.spec.fingerprint:
            raise StoreError(
                f"{self.root} holds the results of another study "
                f"({held.get('name')!r}, {held.get('n_rows')} rows): its rows differ from "
                "this study file's; choose another --out or delete that folder"
            )
        return True

    def open(self) -> None:
        """Create the folder or check that it holds this study.

        The caller holds the folder's lock (:func:`open_study_folder`).

        Raises
        ------
        StoreError
            If ``root`` holds the results of a different study.
        """
        meta = self.root / "study.json"
        if self.check_held():
            make_dirs(self.chunk_dir)
            return
        make_dirs(self.root)
        make_dirs(self.chunk_dir)
        from robosmc._version import package_version

        data = {
            "name": self.spec.name,
            "fingerprint": self.spec.fingerprint,
            "n_rows": self.spec.n_rows,
            "robosmc": package_version(),
            "store_format": STORE_FORMAT,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "source": str(self.spec.source) if self.spec.source else None,
            "study": self.spec.to_dict(),
        }
        atomic_write_text(meta, json.dumps(data, indent=1) + "\n")

    # ------------------------------------------------------------------ writing

    def chunk_table(
        self,
        start: int,
        stop: int,
        result: Mapping[str, Any],
        infos: Sequence[Mapping[str, Any]] | None = None,
    ) -> pa.Table:
        """The Arrow table of rows ``start <= row < stop`` and their results.

        Parameters
        ----------
        start, stop : int
            The row range.
        result : mapping
            ``metrics`` (metric → array (B, n)), ``status`` (B,), ``t_stop`` (B,),
            ``reasons`` (B,) as :func:`robosmc.studies.run.run_chunk` returns them.
        infos : sequence of dict, optional
            The rows' :meth:`~robosmc.studies.spec.StudySpec.row_info` (computed if absent).
        """
        import pyarrow as pa

        if infos is None:
            infos = [self.spec.row_info(r) for r in range(start, stop)]
        elif [i["row"] for i in infos] != list(range(start, stop)):
            raise StoreError(f"chunk {start}-{stop}: row infos of other rows")
        cols: dict[str, Any] = {
            "row": pa.array([i["row"] for i in infos], pa.int64()),
            "controller": pa.array([i["controller"] for i in infos], pa.string()),
            "grid": pa.array([i["grid"] for i in infos], pa.int64()),
            "sample": pa.array([i["sample"] for i in infos], pa.int64()),
            "seed": pa.array([i["seed"] for i in infos], pa.int64()),
            "spawn_key": pa.array([i["spawn_key"] for i in infos], pa.int64()),
        }
        for name in self.factor_names():
            cols[name] = _column([i["factors"][name] for i in infos])
        for path in self.override_paths():
            cols[path] = _column([i["overrides"].get(path) for i in infos])
        B = stop - start
        status = np.asarray(result["status"], dtype=np.int64)
        if status.shape != (B,):
            raise StoreError(f"chunk {start}-{stop}: {status.shape[0]} results for {B} rows")
        cols["status"] = pa.array(status, pa.int64())
        cols["t_stop"] = pa.array(np.asarray(result["t_stop"], dtype=float), pa.float64())
        cols["reason"] = pa.array(list(result["reasons"]), pa.string())
        metrics = result["metrics"]
        for m in ALL_METRICS:
            values = np.asarray(metrics.get(m, np.full((B, self._n), np.nan)), dtype=float)
            for j in range(self._n):
                cols[f"{m}_j{j + 1}"] = pa.array(values[:, j], pa.float64())
        table = pa.table(cols)
        meta = {
            META_STUDY: self.spec.fingerprint.encode(),
            META_ROWS: f"{start},{stop}".encode(),
            META_FORMAT: STORE_FORMAT.encode(),
        }
        meta[META_SHA] = _content_sha256(table).encode()
        return table.replace_schema_metadata(meta)

    def write_chunk(
        self,
        start: int,
        stop: int,
        result: Mapping[str, Any],
        infos: Sequence[Mapping[str, Any]] | None = None,
    ) -> Path:
        """Write rows ``[start, stop)`` atomically; returns the chunk file's path."""
        import pyarrow.parquet as pq

        table = self.chunk_table(start, stop, result, infos)
        target = self.chunk_dir / chunk_name(start, stop)
        if entry_kind(target) not in (None, "file"):  # a folder, a FIFO, a link: keep it
            self._quarantine(target)
        fd, tmp = temp_file(target)  # new (O_EXCL), the umask's mode, ends in .robosmc-tmp
        try:
            with os.fdopen(fd, "wb") as fh:
                pq.write_table(table, fh, compression="zstd", write_page_checksum=True)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        return target

    def factor_names(self) -> list[str]:
        """The named random factors of the study, in file order."""
        return [f.name for f in self.spec.random if f.name in NAMED_FACTORS]

    def override_paths(self) -> list[str]:
        """Every dotted path a row may override, in a fixed order."""
        paths = list(self.spec.grid_paths)
        for f in self.spec.random:
            if f.name == "mass_scale":
                paths += ["robot.m1", "robot.m2"]
            elif f.name == "q0_offset":
                paths.append("initial.q0")
            else:
                paths.append(f.name)
        if self.spec.samples:
            paths.append("noise.seed")
        return list(dict.fromkeys(paths))

    # ------------------------------------------------------------------ reading

    def check_file(self, path: Path) -> tuple[int, int]:
        """Validate one chunk file; returns its row range.

        Raises
        ------
        StoreError
            With the reason, if the file is unreadable, partial, corrupt, or another study's.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        m = CHUNK_RE.match(path.name)
        if not m:
            raise StoreError(f"{path.name}: not a chunk file name")
        start, stop = int(m.group(1)), int(m.group(2))
        if not 0 <= start < stop <= self.spec.n_rows:
            raise StoreError(f"{path.name}: rows outside [0, {self.spec.n_rows})")
        data = _read_regular(path)
        try:
            pf = pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True)
            table = pf.read()
        except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
            raise StoreError(f"{path.name}: unreadable Parquet ({exc})") from None
        meta = table.schema.metadata or {}
        if meta.get(META_STUDY) != self.spec.fingerprint.encode():
            raise StoreError(f"{path.name}: written for another study")
        if meta.get(META_ROWS) != f"{start},{stop}".encode():
            raise StoreError(f"{path.name}: its metadata names other rows")
        if table.num_rows != stop - start:
            raise StoreError(f"{path.name}: {table.num_rows} rows, expected {stop - start}")
        expected = self.expected_columns()
        if table.column_names != expected:
            raise StoreError(f"{path.name}: unexpected columns")
        rows = table.column("row").to_numpy()
        if not np.array_equal(rows, np.arange(start, stop)):
            raise StoreError(f"{path.name}: rows are not {start} … {stop - 1}")
        if meta.get(META_SHA) != _content_sha256(table).encode():
            raise StoreError(f"{path.name}: checksum mismatch (content corrupt)")
        for name, want in self.row_identity(start, stop).items():
            got = column_array(table, name)
            if not np.array_equal(got, want):
                k = int(np.flatnonzero(got != want)[0])
                held, said = (np.asarray(v[k]).tolist() for v in (got, want))
                raise StoreError(
                    f"{path.name}: row {start + k} has {name} {held!r}, but the study "
                    f"says {said!r}"
                )
        return start, stop

    def row_identity(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """What rows ``start <= row < stop`` are, by the study's layout.

        The columns ``controller``, ``grid``, ``sample``, ``seed`` and ``spawn_key`` as
        :meth:`~robosmc.studies.spec.StudySpec.row_info` gives them (same values, computed
        for the whole range at once): a chunk file whose rows say otherwise is refused.
        """
        spec = self.spec
        rows = np.arange(start, stop)
        c, rest = np.divmod(rows, spec.rows_per_controller)
        g, r = np.divmod(rest, spec.n_samples)
        return {
            "controller": np.array(spec.controllers, dtype=object)[c],
            "grid": g,
            "sample": r,
            "seed": np.full(rows.shape, spec.seed),
            "spawn_key": r if spec.samples else np.full(rows.shape, -1),
        }

    def expected_columns(self) -> list[str]:
        """The column names of every chunk file, in order."""
        return [
            "row",
            "controller",
            "grid",
            "sample",
            "seed",
            "spawn_key",
            *self.factor_names(),
            *self.override_paths(),
            "status",
            "t_stop",
            "reason",
            *metric_columns(self._n),
        ]

    def scan(self, *, quarantine: bool = True) -> ScanResult:
        """Find the valid chunk files; move invalid ones to ``quarantine/``.

        Leftover temporary files of an interrupted write are removed. Overlapping chunk
        files (which this package never writes) keep the first and quarantine the rest.

        Parameters
        ----------
        quarantine : bool
            Move invalid files and remove temporary ones: only for the folder's writer,
            which holds its lock (:func:`open_study_folder`). False reads only: invalid
            files are skipped and listed in ``bad``, nothing in the folder changes.
        """
        done = np.zeros(self.spec.n_rows, dtype=bool)
        chunks, bad = [], []
        if not self.chunk_dir.is_dir():
            return ScanResult(done, ())
        for path in sorted(self.chunk_dir.iterdir()):
            kind = entry_kind(path)
            temp = path.name.startswith(".") and path.name.endswith((".tmp", TMP_SUFFIX))
            if temp and kind != "dir":
                if quarantine:  # a writer's file in progress unless we hold the lock
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                continue
            if not path.name.endswith(".parquet") or (
                kind == "dir" and not CHUNK_RE.match(path.name)
            ):
                continue
            try:
                if kind != "file":  # a folder, a link, a FIFO (reading it would block)
                    raise StoreError(f"{path.name}: not a regular file")
                start, stop = self.check_file(path)
                if done[start:stop].any():
                    raise StoreError(f"{path.name}: overlaps another chunk file")
            except StoreError as exc:
                bad.append((path.name, str(exc)))
                if quarantine:
                    self._quarantine(path)
                continue
            done[start:stop] = True
            chunks.append((start, stop))
        return ScanResult(done, tuple(chunks), tuple(bad))

    def _quarantine(self, path: Path) -> None:
        make_dirs(self.quarantine_dir)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        os.replace(path, self.quarantine_dir / f"{path.name}.{stamp}.{os.getpid()}")

    def load(self, *, allow_partial: bool = False) -> pa.Table:
        """Every stored row, sorted by ``row``, as one Arrow table.

        Reads only (:meth:`scan` without quarantine): an invalid chunk file's rows count as
        missing, and the file stays where it is for the next sweep to quarantine.

        Raises
        ------
        StoreError
            If rows are missing (unless ``allow_partial``).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        scan = self.scan(quarantine=False)
        if not allow_partial and scan.n_done != self.spec.n_rows:
            raise StoreError(
                f"{self.root}: {self.spec.n_rows - scan.n_done} of {self.spec.n_rows} rows "
                "missing; run the sweep again to finish it"
            )
        tables = [
            pq.read_table(
                pa.BufferReader(_read_regular(self.chunk_dir / chunk_name(a, b)))
            ).replace_schema_metadata(None)
            for a, b in sorted(scan.chunks)
        ]
        if not tables:
            return pa.table({c: pa.array([], pa.float64()) for c in self.expected_columns()})
        return pa.concat_tables(tables)


def _read_regular(path: Path) -> bytes:
    """The bytes of a regular file, opened without following a link and without blocking
    (a FIFO in its place is refused, not waited on)."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise StoreError(f"{path.name}: unreadable ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise StoreError(f"{path.name}: not a regular file")
        return fh.read()


def _column(values: list[Any]) -> pa.Array:
    """An Arrow column of one field's values (floats, ints, strings or float lists)."""
    import pyarrow as pa

    first = next((v for v in values if v is not None), None)
    if isinstance(first, tuple | list):
        lists = [None if v is None else [float(x) for x in v] for v in values]
        return pa.array(lists, pa.list_(pa.float64()))
    if isinstance(first, bool):
        return pa.array(values, pa.bool_())
    if isinstance(first, int):
        return pa.array(values, pa.int64())
    if isinstance(first, str):
        return pa.array(values, pa.string())
    return pa.array([None if v is None else float(v) for v in values], pa.float64())


def column_array(table: pa.Table, name: str) -> np.ndarray:
    """A column as numpy: float lists become a 2-D array, strings an object array."""
    import pyarrow as pa

    col = table.column(name)
    if pa.types.is_list(col.type):
        values = col.to_pylist()
        return np.array([[math.nan] if v is None else v for v in values], dtype=float)
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return np.array(col.to_pylist(), dtype=object)
    return col.to_numpy(zero_copy_only=False)

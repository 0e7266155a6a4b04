"""``robosmc sweep`` and ``robosmc tune``: thin wrappers around the functions the tests import.

Imports only the standard library and robosmc at module level; Dask, pyarrow and cmaes are
imported when a command runs, so ``robosmc --help`` works without them.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Iterator
from pathlib import Path

from robosmc.limits import (
    NO_WORKER_TIMEOUT_S,
    WORKER_TIMEOUT_ENV,
    add_allow_large,
    check_int,
    int_flag,
)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from robosmc.studies.spec import load_study

    spec = load_study(args.study)  # every check before any work or any cluster
    if args.export_sample or args.report_only:
        from robosmc.studies.store import open_study_folder

        for row in args.export_sample or ():
            spec.locate(row)
        if args.export_sample:
            from robosmc.studies.run import check_sample_paths

            check_sample_paths(args.out, args.export_sample)
        # refused before anything in the folder is touched; locked while writing
        with open_study_folder(spec, args.out, create=bool(args.export_sample)):
            if args.export_sample:
                from robosmc.studies.run import export_sample

                for row in args.export_sample:
                    print(export_sample(spec, args.out, row))
                return 0
            from robosmc.studies.summary import write_report

            print(write_report(spec, args.out, progress=not args.quiet))
        return 0
    from robosmc.studies.run import run_study
    from robosmc.studies.store import check_study_folder

    check_study_folder(spec, args.out)  # a folder it may not use: refused before any cluster
    with _cluster_settings(args):
        result = run_study(
            spec,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            chunk_size=args.chunk_size,
            progress=not args.quiet,
            report=not args.no_report,
        )
    if result.report is not None:
        print(result.report)
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from robosmc.errors import ConfigError
    from robosmc.studies.spec import load_study

    spec = load_study(args.study)
    if spec.tune is None:
        raise ConfigError("tune", f"{args.study} has no [tune] table")
    if args.generations is not None:
        import dataclasses

        if args.generations < 1:
            raise ConfigError("--generations", "must be >= 1")
        check_int("--generations", args.generations, 1)
        tune = dataclasses.replace(spec.tune, generations=args.generations)
        try:  # the limits of [tune] generations, named by the flag
            spec = spec.with_changes(tune=tune)
        except ConfigError as exc:
            if exc.field != "tune.generations":
                raise
            raise ConfigError("--generations", str(exc).split(": ", 1)[1]) from None
    from robosmc.outdir import check_before
    from robosmc.studies.store import study_job
    from robosmc.studies.tune import run_tune

    check_before(args.out, study_job(spec, "tune"))  # refused before any cluster
    with _cluster_settings(args):
        result = run_tune(
            spec,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.quiet,
        )
    print(result.report)
    return 0


def _positive_int(text: str) -> int:
    return int_flag(text, 1)


def _row(text: str) -> int:
    return int_flag(text, 0)


def _cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="a running Dask scheduler, e.g. tcp://host:8786 (default: start a LocalCluster)",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes (default: CPU count); with --scheduler, "
        "wait for N workers",
    )
    p.add_argument(
        "--worker-timeout",
        type=_seconds,
        default=None,
        metavar="S",
        help="stop (results kept, resumable) after S seconds without a worker "
        f"(default {NO_WORKER_TIMEOUT_S:g})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    add_allow_large(p)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


@contextlib.contextmanager
def _cluster_settings(args: argparse.Namespace) -> Iterator[None]:
    """Check ``--scheduler`` (and that it answers) or ``--workers`` before anything is
    written; ``--worker-timeout`` set while the command runs."""
    from robosmc.studies.run import (
        check_local_workers,
        check_scheduler_address,
        probe_scheduler,
        worker_timeout_s,
    )

    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    else:
        check_local_workers(args.workers)
    saved = os.environ.get(WORKER_TIMEOUT_ENV)
    if args.worker_timeout is None:
        worker_timeout_s()  # a bad ROBOSMC_WORKER_TIMEOUT: refused before any folder
    if args.scheduler is not None:
        probe_scheduler(args.scheduler)  # before the output folder is made
    if args.worker_timeout is not None:
        os.environ[WORKER_TIMEOUT_ENV] = repr(args.worker_timeout)
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(WORKER_TIMEOUT_ENV, None)
        else:
            os.environ[WORKER_TIMEOUT_ENV] = saved


def add_commands(sub) -> None:
    """Add ``sweep`` and ``tune`` to the ``robosmc`` subparsers ``sub``."""
    p = sub.add_parser(
        "sweep",
        help="run a study (Monte Carlo and/or grid) on Dask; resumes where it stopped",
        description="Run a study file's rows in chunks on Dask workers; each finished chunk "
        "is stored in DIR/chunks at once, so the same command resumes an interrupted study.",
    )
    p.add_argument("study", type=Path, help="study file (.toml)")
    p.add_argument("--out", type=Path, required=True, help="study folder (results, report)")
    _cluster_options(p)
    p.add_argument(
        "--chunk-size",
        type=_positive_int,
        default=None,
        metavar="K",
        help="rows per Dask task (results do not depend on it)",
    )
    p.add_argument("--no-report", action="store_true", help="skip the summary and figures")
    p.add_argument("--report-only", action="store_true", help="only (re)write the summary of DIR")
    p.add_argument(
        "--export-sample",
        type=_row,
        nargs="+",
        metavar="ROW",
        default=None,
        help="write DIR/samples/ROW.toml, the complete scenario of a row, for robosmc run",
    )
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser(
        "tune",
        help="CMA-ES over a controller's gains on a Monte Carlo population (Dask)",
        description="Tune gains with CMA-ES: each generation is one batch over the Monte "
        "Carlo population; the tuned gains are compared with the start on held-out samples.",
    )
    p.add_argument("study", type=Path, help="study file with a [tune] table (.toml)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    _cluster_options(p)
    p.add_argument("--generations", type=int, default=None, help="override [tune] generations")
    p.set_defaults(func=_cmd_tune)

"""``robosmc`` command line: thin wrappers around the functions the tests import.

Every command validates its input before it writes anything; a bad input prints one line
``robosmc: error: …`` naming the field and exits with code 2. A study that cannot finish
(no scheduler, no worker left, a task that keeps failing) prints one line and exits 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robosmc.errors import RobosmcError
from robosmc.limits import ALLOW_LARGE_ENV, add_allow_large, int_flag

EXIT_USAGE = 2
EXIT_OUTPUT = 1  # stdout could not be written (a full disk, a closed pipe)


class _Stdout:
    """``sys.stdout`` that remembers whether a write to it failed (a full disk, a closed
    pipe), so that :func:`main` tells that failure from any other ``OSError``."""

    def __init__(self, stream: Any):
        self.stream = stream
        self.failed = False

    def write(self, text: str) -> int:
        try:
            return self.stream.write(text)
        except OSError:
            self.failed = True
            raise

    def flush(self) -> None:
        try:
            self.stream.flush()
        except OSError:
            self.failed = True
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)

    def silence(self) -> None:
        """Point the failed stdout at /dev/null: the interpreter's last flush then passes."""
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self.stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):  # not a real file (a test's capture)
            pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, like every other bad input
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _cmd_paper(args: argparse.Namespace) -> int:
    from robosmc.experiments.paper_run import run_paper

    animate = _animate_options(args)
    run_paper(
        args.out,
        t_final=args.t_final,
        refine=not args.no_refine,
        progress=not args.quiet,
        animate=animate,
    )
    return 0


def _check_record_memory(path: Path, overrides: dict[str, Any] | None = None) -> None:
    """Refuse a run whose record (every signal at every sample, per law) cannot fit."""
    from robosmc.config import load_run_file
    from robosmc.experiments.single import apply_overrides
    from robosmc.limits import check_memory, count_text
    from robosmc.robots.build import robot_dof
    from robosmc.sim.loop import N_RECORDED

    run_file = apply_overrides(load_run_file(path), overrides or {})
    sim = run_file.scenario.sim
    runs = len(run_file.compare or ()) or 1
    samples = sim.n_steps + 1
    nbytes = runs * samples * N_RECORDED * robot_dof(run_file.scenario.robot) * 8
    what = f"recording {runs} run(s) of {count_text(samples)} samples"
    check_memory("sim.t_final", nbytes, what)


def _cmd_run(args: argparse.Namespace) -> int:
    from robosmc.experiments.single import run_scenario_file

    overrides = dict(args.set or ())
    _check_record_memory(args.scenario, overrides)
    animate = _animate_options(args)
    run_scenario_file(
        args.scenario,
        args.out,
        progress=not args.quiet,
        animate=animate,
        rerun=args.rerun,
        overrides=overrides,
        trajectories=args.trajectories or args.record_every is not None,
        record_every=args.record_every or 1,
        started=getattr(args, "started", None),
    )
    return 0


def parse_set(text: str) -> tuple[str, Any]:
    """``--set PATH=VALUE``: the dotted path and its value, read as a TOML value.

    ``5``, ``3.0``, ``[1.0, 1.5]``, ``true``, ``"text"`` are TOML values; anything else
    (``smc``, ``my-run``) is taken as a string. The scenario validates the value.

    Raises
    ------
    argparse.ArgumentTypeError
        Without ``=`` or without a path before it.
    """
    path, eq, raw = text.partition("=")
    path = path.strip()
    if not eq or not path:
        raise argparse.ArgumentTypeError(f"expected PATH=VALUE, got {text!r}")
    try:
        parsed = tomllib.loads(f"value = {raw.strip()}")
    except tomllib.TOMLDecodeError:
        return path, raw.strip()
    return (path, parsed["value"]) if list(parsed) == ["value"] else (path, raw.strip())


def _add_set_argument(p: argparse.ArgumentParser) -> None:
    """``--set PATH=VALUE`` (repeatable): a field of the file by its dotted path."""
    p.add_argument(
        "--set",
        type=parse_set,
        action="append",
        metavar="PATH=VALUE",
        help="override a field of the file by dotted path, e.g. --set sim.t_final=5 "
        "--set controller.k1=3 --set initial.q0=[1.0,1.5] (compare.<law>.<gain> for a "
        "[compare] table); VALUE is a TOML value, validated as the file is",
    )


def _record_every(text: str) -> int:
    try:
        return int_flag(text, 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None


def _add_trajectory_arguments(p: argparse.ArgumentParser) -> None:
    """``--trajectories`` and ``--record-every`` (which implies it)."""
    p.add_argument(
        "--trajectories",
        action="store_true",
        help="also write trajectories.parquet: t, q, dq, q_ref, tau, d_hat of every law, "
        "units in its metadata (needs pyarrow: pip install 'robosmc[studies]')",
    )
    p.add_argument(
        "--record-every",
        type=_record_every,
        default=None,
        metavar="K",
        help="trajectories.parquet keeps every K-th sample (default 1); implies --trajectories",
    )


def _add_animate_arguments(p: argparse.ArgumentParser) -> None:
    """``--animate`` and its knobs (robosmc.animate); a knob implies ``--animate``."""
    from robosmc.animate import DEFAULT_FPS, DEFAULT_MAX_FRAMES, FORMATS

    g = p.add_argument_group("animation (implied by any --animate-* option)")
    g.add_argument(
        "--animate",
        action="store_true",
        help="also write animation.gif, the arm following its reference, into report.md",
    )
    g.add_argument(
        "--animate-fps",
        type=float,
        metavar="FPS",
        help=f"frames per second (default {DEFAULT_FPS:g})",
    )
    g.add_argument(
        "--animate-frames",
        type=int,
        metavar="N",
        help=f"most frames; a longer run plays faster (default {DEFAULT_MAX_FRAMES})",
    )
    g.add_argument("--animate-format", choices=FORMATS, help="gif (default) or mp4 (needs ffmpeg)")


def _animate_options(args: argparse.Namespace):
    """The AnimationOptions the arguments ask for, or None; validated before any run."""
    knobs = {
        "fps": args.animate_fps,
        "max_frames": args.animate_frames,
        "format": args.animate_format,
    }
    if not args.animate and all(v is None for v in knobs.values()):
        return None
    from robosmc.animate import AnimationOptions

    return AnimationOptions(**{k: v for k, v in knobs.items() if v is not None})


def _cmd_schema(args: argparse.Namespace) -> int:
    import json

    if args.kind == "study":
        from robosmc.studies.spec import study_json_schema as schema
    else:
        from robosmc.config import scenario_json_schema as schema
    print(json.dumps(schema(), indent=2))
    return 0


def _cmd_hardware(args: argparse.Namespace) -> int:
    from robosmc.experiments.hardware import run_hardware

    result = run_hardware(
        args.out,
        study=args.study,
        samples=args.samples,
        point_samples=args.point_samples,
        t_final=args.t_final,
        workers=args.workers,
        progress=not args.quiet,
    )
    print(result.report)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from robosmc.bench import main as bench_main

    return bench_main(args)


def _version_text() -> str:
    from robosmc._version import package_version

    return f"robosmc {package_version()}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``robosmc`` command."""
    parser = _Parser(
        prog="robosmc",
        description="Robust tracking control of robot manipulators: the paper reproduced, "
        "any scenario, batches, URDF robots and studies on Dask.",
    )
    parser.add_argument("--version", action="version", version=_version_text())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("paper", help="reproduce the paper's experiment (Table 2, Figs 2-9)")
    p.add_argument("--out", type=Path, default=Path("robosmc-paper"), help="output folder")
    p.add_argument("--t-final", type=float, default=20.0, help="horizon [s] (paper: 20)")
    p.add_argument("--no-refine", action="store_true", help="skip the dt = 1e-5 check")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    add_allow_large(p)
    _add_animate_arguments(p)
    p.set_defaults(func=_cmd_paper)

    p = sub.add_parser("run", help="run one scenario TOML file (or its [compare.<law>] laws)")
    p.add_argument("scenario", type=Path, help="scenario file (.toml)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    add_allow_large(p)
    _add_animate_arguments(p)
    p.add_argument(
        "--rerun",
        type=Path,
        metavar="FILE.rrd",
        help="also write a Rerun recording (q, q_ref, tau, d_hat, the robot's poses); "
        "needs rerun-sdk",
    )
    _add_set_argument(p)
    _add_trajectory_arguments(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("bench", help="measure speed against a baseline in the same run")
    p.add_argument("--t-final", type=float, default=20.0, help="horizon of each run [s]")
    p.add_argument(
        "--reference-t-final",
        type=float,
        default=None,
        help="horizon of the plain-Python reference loop [s] (default: same as --t-final)",
    )
    p.add_argument("--repeat", type=int, default=5, help="timed repetitions (best is kept)")
    p.add_argument(
        "--batch",
        type=int,
        default=None,
        metavar="B",
        help="also benchmark the batched engine on B scenarios (e.g. 1024)",
    )
    p.add_argument("--threads", type=int, default=None, help="threads of the batched engine")
    p.add_argument(
        "--hardware",
        action="store_true",
        help="batched engine: ideal runs beside runs with every hardware stage on, and the "
        "ratio (B from --batch, default 1024)",
    )
    p.add_argument(
        "--parts",
        action="store_true",
        help="with --hardware: each part of the stages (noise, sensing and actuation, "
        "friction) timed on its own too, against the same ideal batch",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_allow_large(p)
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("schema", help="print the JSON Schema of scenario or study files")
    p.add_argument(
        "kind",
        nargs="?",
        choices=("scenario", "study"),
        default="scenario",
        help="scenario: files for robosmc run ([compare.<law>] included) and the scenario "
        "files robosmc writes; study: files for sweep, tune and hardware (default: scenario)",
    )
    p.set_defaults(func=_cmd_schema)

    p = sub.add_parser(
        "hardware",
        help="the paper's four laws over hardware non-idealities, and its claims at a "
        "realistic point (docs/hardware.md)",
    )
    p.add_argument("--out", type=Path, default=Path("robosmc-hardware"), help="output folder")
    p.add_argument(
        "--samples", type=int, default=None, help="random samples per grid cell (default: file's)"
    )
    p.add_argument(
        "--point-samples",
        type=int,
        default=None,
        help="random samples per law at the realistic point",
    )
    p.add_argument("--workers", type=int, default=None, help="Dask worker processes")
    p.add_argument("--t-final", type=float, default=None, help="horizon [s] (default: file's)")
    p.add_argument(
        "--study", type=Path, default=None, help="a study file of its shape (default: shipped)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_hardware)

    _add_study_commands(sub)
    return parser


def _add_study_commands(sub) -> None:
    """Subcommands of robosmc.studies (sweeps and tuning on Dask, imported lazily)."""
    from robosmc.studies.cli import add_commands

    add_commands(sub)


def _process_start() -> float:
    """The :func:`time.perf_counter` at which this process started (its imports too).

    Read from ``/proc`` where there is one; elsewhere, now.
    """
    now = time.perf_counter()
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        age = uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: starttime
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - max(age, 0.0)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robosmc`` console script."""
    started = _process_start() if argv is None else time.perf_counter()
    args = build_parser().parse_args(argv)
    args.started = started  # "done in" covers the whole command
    saved = os.environ.get(ALLOW_LARGE_ENV)
    if getattr(args, "allow_large", False):  # seen by this process and its LocalCluster
        os.environ[ALLOW_LARGE_ENV] = "1"
    stdout = sys.stdout = _Stdout(sys.stdout)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a full disk or a closed pipe fails here, not at exit
        return code
    except RobosmcError as exc:  # a bad input exits 2; a study that could not finish, 1
        print(f"robosmc: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", EXIT_USAGE))
    except OSError as exc:
        if not stdout.failed:
            raise
        stdout.silence()
        why = "closed by its reader" if isinstance(exc, BrokenPipeError) else exc.strerror
        print(f"robosmc: error: stdout: cannot write the output ({why})", file=sys.stderr)
        return EXIT_OUTPUT
    except KeyboardInterrupt:
        print("robosmc: interrupted", file=sys.stderr)
        return 130
    finally:
        if sys.stdout is stdout:
            sys.stdout = stdout.stream
        if saved is None:
            os.environ.pop(ALLOW_LARGE_ENV, None)
        else:
            os.environ[ALLOW_LARGE_ENV] = saved


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""Every ``robosmc`` command that README.md and docs/*.md show runs as written.

The shell blocks (```bash, ```console) of the README and of docs/*.md are read line by line;
each ``robosmc …`` command in them must parse with the CLI's own argument parser and name
input files that exist (or that an earlier command of the same block writes). The cheap
ones run for real, on a tiny horizon (``--set sim.t_final=0.01``, ``--t-final 0.01``) and
with their ``--out`` in a temporary folder; the long ones (other robots, the paper's
experiment) are marked slow, and those that need a cluster or minutes of work (``sweep``,
``tune``, ``hardware``, ``bench``) are parsed only. Every command named in inline code or a
synopsis (```text) uses only subcommands and options that exist.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from robosmc.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"bash", "sh", "shell", "console"}
FENCE = re.compile(r"^ {0,3}(```+|~~~+)\s*([^\s`]*)")
TINY = "0.01"  # [s] the horizon a doc command runs with here
RUN_HERE = {"run", "schema", "paper"}
# A word of a synopsis rather than of a command: DIR, STUDY.toml, [--json], <law>, a|b, ...
PLACEHOLDER = re.compile(
    r"^[A-Z][A-Z0-9_]*(\.\w+)?$|^[A-Z]+/|[\[\]<>|]|\.\.\.|…"
)  # commands cheap enough to run (paper: slow)


@dataclasses.dataclass(frozen=True)
class Block:
    """One fenced code block of a Markdown file."""

    file: Path
    line: int  # of its first content line
    lang: str
    lines: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class DocCommand:
    """A ``robosmc`` command line of a shell block."""

    file: Path
    line: int
    argv: tuple[str, ...]  # after "robosmc"
    console: bool  # from a ```console block (a session shown with its output)
    earlier_outs: tuple[str, ...]  # --out folders of the commands before it in its block

    @property
    def id(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"


def fenced_blocks(path: Path) -> list[Block]:
    """The fenced code blocks of ``path``, in order."""
    blocks, lines = [], path.read_text(encoding="utf-8").split("\n")
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start = m[1], m[2].lower(), i + 1
        i += 1
        while i < len(lines) and not lines[i].lstrip().startswith(fence):
            i += 1
        blocks.append(Block(path, start + 1, lang, tuple(lines[start:i])))
        i += 1
    return blocks


def _logical_lines(block: Block) -> list[tuple[int, str]]:
    """(line number, text) of each shell line, ``\\`` continuations joined."""
    out, pending, first = [], "", 0
    for k, text in enumerate(block.lines):
        if block.lang == "console" and not pending:
            if not text.startswith("$ "):
                continue  # output shown under the prompt
            text = text[2:]
        if not pending:
            first = block.line + k
        if text.rstrip().endswith("\\"):
            pending += text.rstrip()[:-1] + " "
            continue
        out.append((first, pending + text))
        pending = ""
    return out


def _commands(block: Block) -> list[DocCommand]:
    found, outs = [], []
    for line, text in _logical_lines(block):
        tokens = shlex.split(text, comments=True)
        segment: list[str] = []
        for tok in [*tokens, "&&"]:
            if tok not in ("&&", "||", ";", "|"):
                segment.append(tok)
                continue
            if segment and segment[0] == "robosmc":
                argv = tuple(segment[1:])
                found.append(
                    DocCommand(block.file, line, argv, block.lang == "console", tuple(outs))
                )
                if "--out" in argv:
                    outs.append(argv[argv.index("--out") + 1])
            segment = []
    return found


BLOCKS = [b for path in DOCS for b in fenced_blocks(path)]
COMMANDS = [c for b in BLOCKS if b.lang in SHELL for c in _commands(b)]


def _parse(argv):
    """The parsed namespace, or None for ``--version`` / ``--help`` (which exit 0)."""
    try:
        return build_parser().parse_args(list(argv))
    except SystemExit as exc:
        if exc.code == 0:
            return None
        raise AssertionError(f"does not parse: robosmc {shlex.join(argv)}") from None


def _inputs(args) -> list[Path]:
    """The input files a parsed command reads (its scenario or study file)."""
    return [v for k in ("scenario", "study") if isinstance(v := getattr(args, k, None), Path)]


def _produced(path: Path, cmd: DocCommand) -> bool:
    """Whether ``path`` lies in the output folder of an earlier command of its block."""
    return any(Path(out) in path.parents for out in cmd.earlier_outs)


# --------------------------------------------------------------------------- the collection


def test_the_docs_show_commands():
    files = {c.file.name for c in COMMANDS}
    assert {"README.md", "studies.md", "animation.md", "robots.md"} <= files
    subcommands = {c.argv[0] for c in COMMANDS if c.argv}
    assert {"run", "paper", "sweep", "tune", "hardware"} <= subcommands
    readme = [c.argv for c in COMMANDS if c.file.name == "README.md" and c.line <= 6]
    assert readme == [("paper",)]  # the README's first line: pip install -e . && robosmc paper


def test_every_code_block_names_its_language():
    bare = [f"{b.file.relative_to(ROOT)}:{b.line - 1}" for b in BLOCKS if not b.lang]
    assert not bare, f"fenced blocks without a language (bash, text, toml, ...): {bare}"


# --------------------------------------------------------------------------- parse, files


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: c.id)
def test_doc_command_parses_and_its_files_exist(cmd):
    args = _parse(cmd.argv)
    if args is None or cmd.console:  # a console block shows a session (big.toml, say)
        return
    for path in _inputs(args):
        assert (ROOT / path).is_file() or _produced(path, cmd), (
            f"{cmd.id}: robosmc {shlex.join(cmd.argv)}: {path} does not exist"
        )


def _inline_commands() -> list[tuple[str, str, Path, int]]:
    """(where, text, file, line) of each ``robosmc …`` in inline code or a synopsis line.

    A synopsis line is one of a ```text block (its indented lines after it are its wrap).
    """
    found = []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        blocks = [m.span() for m in re.finditer(r"(?ms)^ {0,3}```.*?^ {0,3}```", text)]
        for m in re.finditer(r"`(robosmc [^`]*)`", text):
            if not any(a <= m.start() < b for a, b in blocks):
                line = text.count("\n", 0, m.start()) + 1
                found.append((f"{path.name}:{line}", " ".join(m[1].split()), path, line))
    for b in BLOCKS:
        if b.lang == "text":
            for k, line in enumerate(b.lines):
                if line.startswith("robosmc "):
                    rest = [x for x in b.lines[k + 1 :] if x.startswith(" ")]  # its wrap
                    where = f"{b.file.name}:{b.line + k}"
                    found.append((where, " ".join([line, *rest]), b.file, b.line + k))
    return found


def _words(text: str) -> list[str]:
    return text.replace("\\|", "|").split()[1:]


def _whole(words: list[str]) -> bool:
    """Whether inline words are a whole command (not a name alone, no placeholder)."""
    return len(words) > 1 and not any(PLACEHOLDER.search(w) for w in words)


INLINE = _inline_commands()
INLINE_WHOLE = [
    DocCommand(file, line, tuple(_words(text)), False, ())
    for _, text, file, line in INLINE
    if _whole(_words(text))
]


def test_inline_commands_name_real_subcommands_and_options():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.dest == "command").choices
    assert len(INLINE) > 40 and len(INLINE_WHOLE) > 3
    bad = []
    for where, text, _, _ in INLINE:
        words = _words(text)
        sub = words[0] if words else ""
        if sub.startswith("--"):
            known = set(parser._option_string_actions)
        elif sub in subparsers:
            known = set(subparsers[sub]._option_string_actions)
        else:
            if not re.fullmatch(r"[a-z_.]+\.toml", sub):  # `robosmc run paper.toml` is run's
                bad.append(f"{where}: {text}: no subcommand {sub!r}")
            continue
        for flag in re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", text):
            if flag not in known:
                bad.append(f"{where}: {text}: robosmc {sub} has no {flag}")
        if _whole(words):
            try:  # a whole command, no placeholder in it: it parses, its files exist
                args = _parse(words)
            except AssertionError as exc:
                bad.append(f"{where}: {exc}")
                continue
            missing = [p for p in _inputs(args) if args and not (ROOT / p).is_file()]
            bad += [f"{where}: {text}: {p} does not exist" for p in missing]
    assert not bad, "\n".join(bad)


# --------------------------------------------------------------------------- run them


def _robot_kind(scenario: Path) -> str:
    data = tomllib.loads((ROOT / scenario).read_text(encoding="utf-8"))
    return str(data.get("robot", {}).get("kind", "two_link"))


def _runnable() -> list:
    params, seen = [], set()
    for cmd in [*COMMANDS, *INLINE_WHOLE]:
        try:
            args = _parse(cmd.argv)
        except AssertionError:  # the parse tests report it
            continue
        same = list(cmd.argv)
        if "--out" in same:
            del same[same.index("--out") + 1]
        if tuple(same) in seen:  # the same command elsewhere but for its --out: run once
            continue
        seen.add(tuple(same))
        if cmd.console or (args is None and cmd.argv != ("--version",)):
            continue
        if args is not None and args.command not in RUN_HERE:
            continue
        if args is not None and any(_produced(p, cmd) for p in _inputs(args)):
            continue  # its input comes from a sweep (parsed above, not run)
        slow = args is not None and (
            args.command == "paper"
            or (args.command == "run" and _robot_kind(args.scenario) != "two_link")
        )
        params.append(pytest.param(cmd, id=cmd.id, marks=[pytest.mark.slow] if slow else []))
    return params


def _here(argv: tuple[str, ...], tmp: Path) -> list[str]:
    """``argv`` with its ``--out`` in ``tmp`` and a tiny horizon."""
    argv = list(argv)
    if "--out" in argv:
        k = argv.index("--out") + 1
        argv[k] = str(tmp / Path(argv[k]).name)
    elif argv[0] == "paper":
        argv += ["--out", str(tmp / "robosmc-paper")]
    if argv[0] == "run":
        argv[1] = str(ROOT / argv[1])
        argv += ["--set", f"sim.t_final={TINY}"]
    elif argv[0] == "paper":
        argv = [a for a in argv if a != "--t-final"] + ["--t-final", TINY, "--no-refine"]
    return [*argv, "--quiet"] if argv[0] in ("run", "paper") else argv


@pytest.mark.parametrize("cmd", _runnable())
def test_doc_command_runs(cmd, tmp_path, capsys):
    argv = _here(cmd.argv, tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # --version
        code = exc.code
    captured = capsys.readouterr()
    assert code == 0, f"{cmd.id}: robosmc {shlex.join(argv)}: {captured.err}"
    if argv[0] in ("run", "paper"):
        out = Path(argv[argv.index("--out") + 1])
        assert (out / "report.md").is_file() and (out / "metrics.json").is_file()
    if argv[0] == "run" and "--trajectories" in argv:
        assert (out / "trajectories.parquet").is_file()
    if argv[0] == "run" and "--set" in cmd.argv:  # the doc's own overrides hold
        data = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
        assert set(data["overrides"]) >= {
            cmd.argv[k + 1].partition("=")[0] for k, a in enumerate(cmd.argv) if a == "--set"
        }
    if argv[0] == "schema":
        assert "$defs" in json.loads(captured.out)  # a JSON Schema
    if argv == ["--version"]:
        assert captured.out.startswith("robosmc ")

"""The command line at its edges: --version, --set overrides, trajectories.parquet, versions.

Each bad input is one line naming the field, exit code 2, nothing written and nothing
existing damaged; a good ``--set`` changes the run exactly as editing the file would.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from importlib.metadata import version

import numpy as np
import pytest

import robosmc
from robosmc._version import NOT_INSTALLED, dependency_versions, package_version
from robosmc.cli import _process_start, main, parse_set
from robosmc.config import load_run_file
from robosmc.errors import ConfigError
from robosmc.experiments.paper import paper_toml_path
from robosmc.experiments.single import (
    TRAJECTORY_FILE,
    TRAJECTORY_UNITS,
    apply_overrides,
    write_trajectories,
)

PAPER = str(paper_toml_path())
SETS = ["--set", "sim.t_final=0.05", "--set", "controller.k1=3", "--set", "initial.q0=[1.0,1.2]"]
EVERY = 10


@pytest.fixture(scope="module")
def set_run(tmp_path_factory):
    """``robosmc run paper.toml`` with three overrides and every 10th sample recorded."""
    out = tmp_path_factory.mktemp("edges") / "out"
    argv = ["run", PAPER, "--out", str(out), *SETS, "--record-every", str(EVERY)]
    assert main(argv) == 0
    return out


def _code(argv: list[str]) -> int:
    """``main``'s exit code, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# --------------------------------------------------------------------------- --version


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"robosmc {package_version()}"


def test_version_from_the_console_entry_point():
    done = subprocess.run(
        [sys.executable, "-m", "robosmc.cli", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0 and done.stdout.strip() == f"robosmc {package_version()}"


# --------------------------------------------------------------------------- --set parsing


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("sim.t_final=5", ("sim.t_final", 5)),
        ("sim.t_final = 2.5", ("sim.t_final", 2.5)),
        ("initial.q0=[1.0,1.5]", ("initial.q0", [1.0, 1.5])),
        ("initial.q0=[1.0, 1.5]", ("initial.q0", [1.0, 1.5])),
        ("controller.name=smc", ("controller.name", "smc")),  # not TOML: a string
        ('name="my run"', ("name", "my run")),
        ("noise.enabled=true", ("noise.enabled", True)),
        ("name=a=b", ("name", "a=b")),
        ("name=1\nsim = 2", ("name", "1\nsim = 2")),  # never more than one value
    ],
)
def test_set_values_are_toml_values(text, expected):
    path, value = parse_set(text)
    assert (path, value) == expected and type(value) is type(expected[1])


@pytest.mark.parametrize("text", ["sim.t_final", "=5", " =5", ""])
def test_set_without_a_path_is_refused(text):
    with pytest.raises(argparse.ArgumentTypeError):
        parse_set(text)


def test_set_equals_editing_the_file(tmp_path):
    edited = tmp_path / "edited.toml"
    text = paper_toml_path().read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^t_final = .*$", "t_final = 5.0", text)
    assert n == 1
    edited.write_text(text, encoding="utf-8")
    base = load_run_file(PAPER)
    by_set = apply_overrides(base, {"sim.t_final": 5, "controller.k1": 3.0})
    assert by_set.scenario == load_run_file(edited).scenario.replace(**{"controller.k1": 3.0})
    assert apply_overrides(base, {}) is base


def test_a_field_of_another_section_is_named():
    base = load_run_file(PAPER)
    for path, hint in [("robot.q0", "initial.q0"), ("sim.k1", "controller.k1")]:
        with pytest.raises(ConfigError) as info:
            apply_overrides(base, {path: 1.0})
        assert str(info.value).startswith(f"{path}: unknown key") and f"{hint} is a field" in str(
            info.value
        )


# --------------------------------------------------------------------------- a run with --set


def test_set_run_writes_the_overridden_scenario(set_run):
    sc = robosmc.load_scenario(set_run / "scenario.toml")
    assert sc.sim.t_final == 0.05 and sc.initial.q0 == (1.0, 1.2)
    assert sc.controller.gains.k1 == 3.0
    data = json.loads((set_run / "metrics.json").read_text(encoding="utf-8"))
    assert data["overrides"] == {"sim.t_final": 0.05, "controller.k1": 3, "initial.q0": [1.0, 1.2]}
    expected = robosmc.metrics.summary(robosmc.simulate(sc))
    assert data["metrics"]["rms"] == pytest.approx(list(expected["rms"]), rel=1e-12, abs=0.0)


def test_metrics_json_names_the_versions(set_run):
    data = json.loads((set_run / "metrics.json").read_text(encoding="utf-8"))
    versions = data["versions"]
    assert set(versions) >= {"robosmc", "numba", "pinocchio", "mujoco"}
    assert versions == dependency_versions()
    assert versions["robosmc"] == data["version"] == package_version()
    assert versions["numba"] == version("numba")


def test_versions_import_nothing_and_name_what_is_missing(monkeypatch):
    code = (
        "import sys; from robosmc._version import dependency_versions as d; v = d(); "
        "print(sorted(m for m in ('pinocchio', 'mujoco') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
    monkeypatch.setitem(
        robosmc._version.DEPENDENCIES, "nothing", (("robosmc-no-such-dist",), "no_such_mod")
    )
    assert dependency_versions()["nothing"] == NOT_INSTALLED


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("sim.t_finl=5", "sim.t_finl"),
        ("sim.t_final=abc", "sim.t_final"),
        ("sim.t_final=-1", "sim.t_final"),
        ("sim.dt=0", "sim.dt"),
        ("controller.k9=3", "controller.k9"),
        ("controller.name=smcc", "controller.name"),
        ("initial.q0=[1.0]", "initial.q0"),
        ("robot.q0=[1.0,1.5]", "robot.q0"),
        ("robot.m2=nan", "robot.m2"),
        ("foo=1", "foo"),
        ("compare.smc.k1=3", "compare.smc.k1"),
        ("sim.t_final=1e9", "sim.t_final"),
        ("nope", "--set"),
        ("=3", "--set"),
    ],
)
def test_bad_set_is_one_line_exit_2_and_writes_nothing(set_run, tmp_path, capsys, override, field):
    before = _snapshot(set_run)
    for out in (tmp_path / "new", set_run):  # a fresh folder, and one from an earlier run
        assert _code(["run", PAPER, "--out", str(out), "--set", override]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith("robosmc") and field in err, err
    assert not (tmp_path / "new").exists()
    assert _snapshot(set_run) == before


# --------------------------------------------------------------------------- [compare] files


COMPARE = """name = "two-laws"
[sim]
t_final = 0.01
[compare.ctc]
kp = 100.0
kv = 20.0
[compare.smc]
k1 = 4.3
"""


def test_set_in_compare_tables(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(COMPARE, encoding="utf-8")
    run_file = load_run_file(path)
    new = apply_overrides(run_file, {"compare.smc.k1": 5, "sim.t_final": 0.02})
    assert new.compare["smc"].k1 == 5.0 and new.compare["ctc"] == run_file.compare["ctc"]
    assert new.scenario.sim.t_final == 0.02
    refusals = {
        "controller.k1": "controller.k1: this file runs the laws of its [compare",
        "compare.ntsmc.k1": "compare.ntsmc: unknown value 'ntsmc'",
        "compare.smc.k9": "compare.smc.k9: unknown key",
        "compare.smc.k1": "compare.smc.k1: gain 'k1' must lie in",  # with -1 below
        "compare.smc": "compare.smc: not a gain path",
        "compare.smc.name": "compare.smc.name: the law is the table's name",
    }
    for override, message in refusals.items():
        value = -1.0 if override == "compare.smc.k1" else 1.0
        with pytest.raises(ConfigError) as info:
            apply_overrides(run_file, {override: value})
        assert str(info.value).startswith(message), str(info.value)


# --------------------------------------------------------------------------- trajectories


def test_trajectories_parquet_holds_the_run_at_the_record_rate(set_run):
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(set_run / TRAJECTORY_FILE)
    res = robosmc.simulate(robosmc.load_scenario(set_run / "scenario.toml"))
    n = res.q.shape[1]
    names = ["law", "t"] + [
        f"{s}{j}" for s in ("q", "dq", "q_ref", "tau", "d_hat") for j in (1, 2)
    ]
    assert table.column_names == names and n == 2
    assert table.num_rows == len(res.t[::EVERY]) == 51
    assert set(table.column("law").to_pylist()) == {"stismc"}
    np.testing.assert_array_equal(table.column("t").to_numpy(), res.t[::EVERY])
    for signal in ("q", "dq", "q_ref", "tau", "d_hat"):
        for j in range(n):
            got = table.column(f"{signal}{j + 1}").to_numpy()
            np.testing.assert_array_equal(got, getattr(res, signal)[::EVERY, j])
    meta = {k.decode(): json.loads(v) for k, v in table.schema.metadata.items()}
    assert meta["units"] == {c: TRAJECTORY_UNITS[c.rstrip("12")] for c in names[1:]}
    assert meta["units"]["tau1"] == "N m" and meta["record_every"] == EVERY
    assert meta["dt"] == res.scenario.sim.dt and meta["laws"] == ["stismc"]
    assert meta["versions"] == dependency_versions()
    assert table.schema.field("dq2").metadata == {b"unit": b"rad/s"}
    report = (set_run / "report.md").read_text(encoding="utf-8")
    assert TRAJECTORY_FILE in report


def test_trajectories_of_several_laws_one_after_another(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    short = {"sim.t_final": 0.003}
    ctc = robosmc.simulate(robosmc.paper_scenario("ctc").replace(**short), backend="python")
    st = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**short), backend="python")
    path = write_trajectories({"ctc": ctc, "stismc": st}, tmp_path / "t.parquet")
    table = pq.read_table(path)
    k = len(ctc.t)
    assert table.num_rows == 2 * k
    assert table.column("law").to_pylist() == ["ctc"] * k + ["stismc"] * k
    d_hat = table.column("d_hat1")
    assert d_hat.null_count == k and d_hat.to_pylist()[:k] == [None] * k  # CTC estimates none
    np.testing.assert_array_equal(np.asarray(d_hat.to_pylist()[k:]), st.d_hat[:, 0])
    np.testing.assert_array_equal(table.column("tau2").to_numpy()[:k], ctc.tau[:, 1])


def test_trajectories_without_pyarrow_say_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # find_spec now finds no pyarrow
    out = tmp_path / "out"
    argv = ["run", PAPER, "--out", str(out), "--set", "sim.t_final=0.01", "--trajectories"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "trajectories" in err and "pip install" in err, err
    assert not out.exists()


@pytest.mark.parametrize("every", ["0", "-3", "two", "1.5"])
def test_bad_record_every_is_refused(tmp_path, capsys, every):
    out = tmp_path / "out"
    assert _code(["run", PAPER, "--out", str(out), "--record-every", every]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--record-every" in err
    assert not out.exists()


def test_no_trajectories_without_the_flag_and_done_in_covers_the_command(tmp_path, capsys):
    out = tmp_path / "out"
    tic = time.perf_counter()
    assert main(["run", PAPER, "--out", str(out), "--set", "sim.t_final=0.01"]) == 0
    wall = time.perf_counter() - tic
    assert not (out / TRAJECTORY_FILE).exists()
    assert "trajectories" not in (out / "report.md").read_text(encoding="utf-8")
    err = capsys.readouterr().err
    done = re.search(r"done in ([0-9.]+) s \(simulation ([0-9.]+) s\)", err)
    assert done, err
    total, simulation = float(done[1]), float(done[2])
    assert simulation <= total <= wall + 0.01  # the whole command: loading, runs, figures, files
    assert total >= wall - 1.0, (total, wall)  # only the metrics table is printed after it


def test_process_start_is_in_the_past():
    now = time.perf_counter()
    start = _process_start()
    assert start <= now


@pytest.mark.parametrize(
    "command",
    [
        ["sweep", "examples/study_mc.toml"],
        ["tune", "examples/tune_stismc.toml"],
        ["hardware"],
    ],
)
def test_a_study_without_dask_is_refused_before_its_folder_is_made(
    command, tmp_path, monkeypatch, capsys
):
    """A missing extra is named in one line (what to install), and nothing is written."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    out = tmp_path / "out"
    assert main([*command, "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "pip install 'robosmc[studies]'" in err
    assert not out.exists()

"""``robosmc run SCENARIO.toml``: outputs, repeatability, and failures that write nothing."""

from __future__ import annotations

import csv
import json
import re

import pytest

import robosmc
from robosmc.cli import main
from robosmc.experiments.paper import paper_toml_path
from robosmc.outdir import LOCK, MANIFEST


def _copy_with(tmp_path, replacements: dict[str, str], name: str = "scenario.toml"):
    """A copy of the shipped paper.toml with whole lines replaced (``key = …``)."""
    text = paper_toml_path().read_text(encoding="utf-8")
    for key, line in replacements.items():
        text, n = re.subn(rf"(?m)^{re.escape(key)} = .*$", line, text)
        assert n == 1, key
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    scenario = _copy_with(tmp, {"t_final": "t_final = 1.5"})
    out = tmp / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    return out


def test_writes_the_expected_files(run_out):
    names = {p.name for p in run_out.iterdir() if p.name not in (MANIFEST, LOCK)}
    assert names == {
        "metrics.json",
        "metrics.csv",
        "scenario.toml",
        "report.md",
        "tracking.png",
        "errors.png",
        "torque.png",
        "estimate.png",
    }
    report = run_out.joinpath("report.md").read_text(encoding="utf-8")
    assert "stismc" in report and "(torque.png)" in report


def test_metrics_match_summary_and_csv(run_out):
    data = json.loads(run_out.joinpath("metrics.json").read_text(encoding="utf-8"))
    sc = robosmc.config.scenario_from_dict(data["scenario"])
    assert sc.sim.t_final == 1.5 and sc.controller.name == "stismc"
    expected = robosmc.metrics.summary(robosmc.simulate(sc))
    for m, values in expected.items():
        assert data["metrics"][m] == pytest.approx(list(values), rel=1e-12, abs=0.0), m
    with open(run_out / "metrics.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["joint"] for r in rows] == ["1", "2"]
    assert float(rows[1]["rms"]) == data["metrics"]["rms"][1]


def test_written_scenario_repeats_the_run(run_out, tmp_path):
    again = tmp_path / "again"
    assert main(["run", str(run_out / "scenario.toml"), "--out", str(again), "--quiet"]) == 0
    assert (again / "metrics.csv").read_text() == (run_out / "metrics.csv").read_text()
    assert robosmc.load_scenario(run_out / "scenario.toml") == robosmc.load_scenario(
        again / "scenario.toml"
    )


def test_prints_a_metrics_table(tmp_path, capsys):
    scenario = tmp_path / "ctc.toml"  # every field not given takes the paper's default
    scenario.write_text('name = "ctc-short"\n[controller]\nname = "ctc"\n[sim]\nt_final = 0.2\n')
    assert main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 0
    captured = capsys.readouterr()
    assert "rms" in captured.out and "joint 2" in captured.out and "(ctc)" in captured.out
    assert "robosmc run" in captured.err
    assert not (tmp_path / "o" / "estimate.png").exists()
    written = robosmc.load_scenario(tmp_path / "o" / "scenario.toml")
    assert written == robosmc.load_scenario(scenario)


@pytest.mark.parametrize(
    "replacement",
    [{"control_every": "control_every = 1\nstate_bound = 1.2"}, {"k2": "k2 = 1e9"}],
    ids=["tiny-state-bound", "huge-gain"],
)
def test_diverging_run_exits_2_and_writes_nothing(tmp_path, capsys, replacement):
    scenario = _copy_with(tmp_path, {"t_final": "t_final = 0.5", **replacement})
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("robosmc: error: stismc: simulation diverged at t = ")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario.toml"]


def test_diverging_run_leaves_an_existing_out_dir_untouched(tmp_path, capsys):
    """A run that diverges into a folder of an earlier run leaves that run's files as they were."""
    scenario = _copy_with(tmp_path, {"t_final": "t_final = 0.2"})
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    _copy_with(tmp_path, {"t_final": "t_final = 0.5", "k2": "k2 = 1e9"})  # the same file, edited
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
    assert "simulation diverged at t = " in capsys.readouterr().err  # the run did diverge
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before


def test_bad_scenario_exits_2_before_writing(tmp_path, capsys):
    scenario = _copy_with(tmp_path, {"dt": "dtt = 1e-4"})
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sim.dtt" in err and "did you mean 'dt'" in err
    assert not out.exists()

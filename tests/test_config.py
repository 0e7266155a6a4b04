"""Scenario files: round trips, overrides and every bad input of issue 2 item 7."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import robosmc
from robosmc.cli import main
from robosmc.config import dump_toml, load_scenario, scenario_from_dict, with_overrides
from robosmc.errors import ConfigError
from robosmc.experiments.paper import paper_toml_path

PAPER_TOML = Path(str(paper_toml_path())).read_text()


def test_paper_toml_is_the_paper_scenario():
    expected = robosmc.paper_scenario("stismc").replace(name="paper")
    assert load_scenario(paper_toml_path()) == expected


def test_round_trip_through_dict_and_toml(tmp_path):
    sc = robosmc.paper_scenario("ntsmc", q0=(0.2, 2.0)).replace(
        **{"sim.tau_max": [50.0, 30.0], "noise.q_std": 1e-3, "controller.k1": [2.0, 3.0]}
    )
    assert scenario_from_dict(sc.to_dict()) == sc
    path = tmp_path / "s.toml"
    path.write_text(dump_toml(sc.to_dict()))
    assert load_scenario(path) == sc


def test_overrides_by_dotted_path():
    sc = robosmc.paper_scenario("smc")
    sc2 = with_overrides(sc, {"robot.m2": 1.8, "controller.alpha": 7.0})
    assert sc2.robot.m2 == 1.8 and sc2.controller.gains.alpha == 7.0
    assert sc.robot.m2 == 1.5  # frozen: the original is unchanged
    sc3 = sc.replace(**{"controller.name": "ctc"})
    assert sc3.controller.gains.as_dict() == {"kp": 25.0, "kv": 10.0}


BAD_INPUTS = {
    "unknown key": ("[robot]\nm11 = 1.0\n", "robot.m11: unknown key; did you mean 'm1'?"),
    "unknown section": ("[robto]\nm1 = 1.0\n", "robto: unknown key; did you mean 'robot'?"),
    "unknown gain": (
        '[controller]\nname = "smc"\nalpah = 6.0\n',
        "controller.alpah: unknown key; did you mean 'alpha'?",
    ),
    "wrong shape": ("[initial]\nq0 = [1.0, 1.5, 2.0]\n", "initial.q0: must have shape (2)"),
    "mass <= 0": ("[robot]\nm1 = 0.0\n", "robot.m1: must be > 0"),
    "nominal mass <= 0": ("[robot]\nm2_nominal = -1.2\n", "robot.m2_nominal: must be > 0"),
    "dt <= 0": ("[sim]\ndt = 0.0\n", "sim.dt: must be > 0"),
    "T <= 0": ("[sim]\nt_final = -1.0\n", "sim.t_final: must be > 0"),
    "unknown controller": (
        '[controller]\nname = "stsmc"\n',
        "controller.name: unknown value 'stsmc'",
    ),
    "nan": ("[robot]\nl1 = nan\n", "robot.l1: must be finite"),
    "nan in array": ("[initial]\ndq0 = [0.0, nan]\n", "initial.dq0: must be finite"),
    "wrong type": ('[sim]\ndt = "fast"\n', "sim.dt: must be a number"),
    "bad gain": ('[controller]\nname = "smc"\nphi = 0.0\n', "controller.phi"),
    "wrong gain shape": (
        '[controller]\nname = "ctc"\nkp = [1.0, 2.0, 3.0]\n',
        "controller: gain 'kp' must be a scalar or have 2 entries",
    ),
    "bad model": ('[robot]\nmodel = "physics"\n', "robot.model: unknown value 'physics'"),
    "not toml": ("[robot\nm1 = 1\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS), ids=list(BAD_INPUTS))
def test_bad_input_gives_one_line_and_exit_2(case, tmp_path, capsys):
    text, expected = BAD_INPUTS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert expected in str(info.value)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("robosmc: error: ")
    assert expected in err
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_missing_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "scenario file not found" in capsys.readouterr().err


def test_no_traceback_from_the_console_script(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[sim]\ndt = -1.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "robosmc.cli", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "robosmc: error: sim.dt: must be > 0, got -1.0"
    assert "Traceback" not in proc.stderr


def test_bad_command_line_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["paper", "--t-final", "soon"])
    assert info.value.code == 2

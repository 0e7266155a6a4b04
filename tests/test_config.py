"""Scenario files: the paper's values, round trips, overrides, robot kinds, every bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc.cli import main
from robosmc.config import (
    ExampleRobot,
    RobotConfig,
    Scenario,
    TwoLinkRobot,
    UrdfRobot,
    convert,
    dump_toml,
    load_run_file,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
    with_overrides,
)
from robosmc.errors import ConfigError
from robosmc.experiments.paper import paper_toml_path

PAPER_TOML = Path(str(paper_toml_path())).read_text()


# Table 1 of the paper, typed from the paper: lengths [m], masses [kg], motor inertias
# [kg m²], gravity [m/s²], and the controller's estimated masses m̂1, m̂2 [kg].
TABLE_1 = {
    "l1": 1.0,
    "l2": 0.85,
    "m1": 0.5,
    "m2": 1.5,
    "J1": 5.0,
    "J2": 5.0,
    "g": 9.8,
    "m1_nominal": 0.4,
    "m2_nominal": 1.2,
}


def test_paper_toml_holds_table_1():
    robot = load_scenario(paper_toml_path()).robot
    assert robot.kind == "two_link"
    assert {k: getattr(robot, k) for k in TABLE_1} == TABLE_1


def test_defaults_are_the_paper_scenario():
    assert Scenario() == robosmc.paper_scenario()
    assert load_scenario(paper_toml_path()) == Scenario(name="paper")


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


def test_overrides_switch_the_robot_kind_and_refuse_bad_paths():
    sc = robosmc.paper_scenario()
    assert with_overrides(sc, {"robot.m2": 2}).robot.m2 == 2.0  # an int becomes a float
    with pytest.raises(ConfigError, match=r"^robot\.m22: unknown key; did you mean 'm2'\?$"):
        with_overrides(sc, {"robot.m22": 1.0})
    with pytest.raises(ConfigError, match=r"^robot\.urdf: is required for kind = 'urdf'$"):
        with_overrides(sc, {"robot.kind": "urdf"})
    with pytest.raises(ConfigError, match="not a parameter path"):
        with_overrides(sc, {"m2": 1.0})


@pytest.mark.parametrize("name", ["two\nlines", "tab\tand\x01control\x7f", 'quote " \\ back'])
def test_dump_toml_round_trips_any_name(tmp_path, name):
    sc = robosmc.paper_scenario().replace(name=name, **{"sim.tau_filter_tc": 0.01})
    path = tmp_path / "s.toml"
    path.write_text(dump_toml(sc.to_dict()), encoding="utf-8")
    assert load_scenario(path) == sc


def test_robot_kinds_are_a_tagged_union():
    two_link = scenario_from_dict({"robot": {"m1": 0.6}}).robot  # kind defaults to two_link
    assert isinstance(two_link, TwoLinkRobot) and two_link.kind == "two_link"
    assert two_link == TwoLinkRobot(m1=0.6)
    assert scenario_to_dict(Scenario(robot=two_link))["robot"]["kind"] == "two_link"
    # A URDF robot's section alone (a scenario would load the robot to count its joints).
    urdf = convert({"kind": "urdf", "urdf": "arm.urdf"}, RobotConfig, "robot")
    assert isinstance(urdf, UrdfRobot) and urdf.kind == "urdf" and urdf.urdf == "arm.urdf"
    assert urdf == UrdfRobot(urdf="arm.urdf")
    example = convert({"kind": "example", "example": "panda"}, RobotConfig, "robot")
    assert isinstance(example, ExampleRobot) and example.kind == "example"
    for kind, source in (("urdf", "urdf"), ("example", "example")):
        with pytest.raises(ConfigError) as info:
            scenario_from_dict({"robot": {"kind": kind, source: "x", "m1": 0.5}})
        assert str(info.value).startswith("robot.m1: unknown key")
    with pytest.raises(ConfigError, match=r"^robot\.example: unknown key"):
        scenario_from_dict({"robot": {"kind": "urdf", "urdf": "x", "example": "panda"}})
    with pytest.raises(ConfigError, match=r"^robot\.kind: unknown value 'urfd'.*'urdf'\?$"):
        scenario_from_dict({"robot": {"kind": "urfd"}})


def test_compare_tables_name_their_path(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[compare.smc]\nalpah = 1.0\n")
    with pytest.raises(ConfigError, match=r"^compare\.smc\.alpah: unknown key; did you mean"):
        load_run_file(path)
    path.write_text("[compare.smc]\nalpha = 7.0\n[compare.ctc]\n")
    run = load_run_file(path)
    assert run.compare["smc"].alpha == 7.0 and run.compare["ctc"] == type(run.compare["ctc"])()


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


def test_a_non_finite_entry_of_an_array_is_named_on_one_line():
    """Not the array's multi-line repr (found by test_fuzz_config: reference.terms)."""
    from robosmc.config import _check_finite

    with pytest.raises(ConfigError) as exc:
        _check_finite("reference.terms", np.array([[[1.0, -1.0], [np.nan, 0.0]]] * 2))
    assert str(exc.value) == "reference.terms: must be finite, got nan at [0, 1, 0]"

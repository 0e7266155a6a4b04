"""``robosmc schema``: the JSON Schema of scenario and study files, and files it accepts."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import jsonschema
import pytest

from robosmc.cli import main
from robosmc.config import SECTIONS, Scenario, scenario_to_dict
from robosmc.experiments.paper import paper_toml_path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _schema(capsys, *kind: str) -> dict:
    assert main(["schema", *kind]) == 0
    return json.loads(capsys.readouterr().out)


def _validator(schema: dict):
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def test_scenario_schema_names_every_section_and_accepts_paper_toml(capsys):
    schema = _schema(capsys)
    assert schema == _schema(capsys, "scenario")
    root = schema["$defs"][schema["$ref"].rsplit("/", 1)[-1]]
    assert set(root["properties"]) == {"name", *SECTIONS}
    validator = _validator(schema)
    paper = tomllib.loads(Path(str(paper_toml_path())).read_text())
    validator.validate(paper)
    validator.validate(scenario_to_dict(Scenario()))
    validator.validate({"robot": {"m1": 0.6}})  # the robot's kind may be left out


@pytest.mark.parametrize(
    "bad",
    [
        {"robot": {"kind": "urdf", "urdf": "arm.urdf", "m1": 0.5}},  # a two-link field
        {"robot": {"kind": "two_link", "m11": 0.5}},
        {"sim": {"dt": "fast"}},
        {"controller": {"name": "smc", "eta1": 1.0}},  # a gain of another law
        {"robto": {}},
    ],
)
def test_scenario_schema_refuses_what_the_loader_refuses(capsys, bad):
    validator = _validator(_schema(capsys))
    assert not validator.is_valid(bad)


def test_study_schema_accepts_the_examples(capsys):
    schema = _schema(capsys, "study")
    root = schema["$defs"][schema["$ref"].rsplit("/", 1)[-1]]
    assert set(root["properties"]) == {
        "study",
        "base",
        "gains",
        "grid",
        "random",
        "summary",
        "tune",
    }
    validator = _validator(schema)
    for name in ("study_mc.toml", "study_grid.toml", "tune_stismc.toml"):
        validator.validate(tomllib.loads((EXAMPLES / name).read_text()))
    assert not validator.is_valid({"summary": {"metrics": ["rsm"]}})
    assert not validator.is_valid({"study": {"controllers": ["stsmc"]}})


def test_bad_schema_kind_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["schema", "robot"])
    assert info.value.code == 2


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"studdy": {}}, "studdy: unknown key; did you mean 'study'?"),
        ({"study": {"seed": "x"}}, "study.seed: must be an integer, got 'x'"),
        (
            {"summary": {"primary": "rsm"}},
            "summary.primary: unknown value 'rsm', expected one of ",
        ),
        ({"random": {"samples": 2, "noise.q_std": {"hihg": 1.0}}}, "did you mean 'high'?"),
        ({"tune": {"cost": {"statistc": "mean"}}}, "tune.cost.statistc: unknown key"),
    ],
)
def test_study_errors_read_like_scenario_errors(data, message):
    from robosmc.errors import ConfigError
    from robosmc.studies.spec import study_from_dict

    with pytest.raises(ConfigError) as info:
        study_from_dict(data)
    assert message in str(info.value) and "\n" not in str(info.value)

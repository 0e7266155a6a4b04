"""``robosmc schema``: the JSON Schema of scenario and study files, and files it accepts.

Every file robosmc ships (``examples/``, ``src/robosmc/experiments/``) and every TOML file
its commands write validates under a draft 2020-12 validator against the schema of its
kind, and so do the scenarios inside the JSON files they write; what the loader refuses
(an unknown key, a wrong type, a gain of another law) the schema refuses too, and what the
loader accepts of mutated files the schema accepts.
"""

from __future__ import annotations

import json
import tempfile
import tomllib
from pathlib import Path

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from robosmc.cli import main
from robosmc.config import SECTIONS, Scenario, scenario_to_dict
from robosmc.experiments.paper import paper_toml_path
from test_fuzz_config import _mutate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _schema(capsys, *kind: str) -> dict:
    assert main(["schema", *kind]) == 0
    return json.loads(capsys.readouterr().out)


def _validator(schema: dict) -> Draft202012Validator:
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert jsonschema.validators.validator_for(schema) is Draft202012Validator
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def test_scenario_schema_names_every_section_and_accepts_paper_toml(capsys):
    schema = _schema(capsys)
    assert schema == _schema(capsys, "scenario")
    root = schema["$defs"][schema["$ref"].rsplit("/", 1)[-1]]
    assert set(root["properties"]) == {"name", *SECTIONS, "compare"}
    assert schema["title"] == "robosmc scenario file"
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
    assert schema["title"] == "robosmc study file"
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


# --------------------------------------------------------------------------- shipped files

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted([*EXAMPLES.glob("*.toml"), *(ROOT / "src/robosmc/experiments").glob("*.toml")])
STUDY_FILES = {"study_grid.toml", "study_hardware.toml", "study_mc.toml", "tune_stismc.toml"}


@pytest.fixture(scope="module")
def validators() -> dict[str, Draft202012Validator]:
    from robosmc.config import scenario_json_schema
    from robosmc.studies.spec import study_json_schema

    return {
        "scenario": _validator(scenario_json_schema()),
        "study": _validator(study_json_schema()),
    }


def _errors(validator: Draft202012Validator, data: dict) -> list[str]:
    return [
        f"{'.'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(data)
    ]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_file_validates(validators, path):
    from robosmc.config import load_run_file
    from robosmc.studies.spec import load_study

    kind = "study" if path.name in STUDY_FILES else "scenario"
    # the loader of that kind reads it: the kind is the file's real one
    assert (load_study if kind == "study" else load_run_file)(path) is not None
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert _errors(validators[kind], data) == []


def test_the_compare_examples_are_in_the_shipped_files():
    names = {p.name for p in SHIPPED}
    assert {"panda.toml", "mujoco_panda.toml", "paper.toml", "tune_stismc.toml"} <= names


# --------------------------------------------------------------------------- written files

COMPARE = """
[compare.ctc]
kp = 25.0
kv = 10.0

[compare.smc]
alpha = 6.0
k1 = [4.3, 4.0]
k2 = 2.6
phi = 0.009
"""

STUDY = """
[study]
name = "schema-study"
controllers = ["smc"]
seed = 5

[base]
sim.t_final = 0.05

[random]
samples = 2
mass_scale = { low = 0.8, high = 1.25 }
"""

TUNE = """
[study]
name = "schema-tune"
seed = 3

[base]
sim.t_final = 0.05

[random]
samples = 2
mass_scale = { low = 0.8, high = 1.25 }

[tune]
controller = "smc"
generations = 1
population = 4
held_out = 1

[tune.gains]
alpha = [1.0, 30.0]
k2 = [0.5, 20.0]
"""


def _paper_copy(tmp: Path, name: str, t_final: str, extra: str = "") -> Path:
    text = Path(str(paper_toml_path())).read_text(encoding="utf-8")
    text = text.replace("t_final = 20.0", f"t_final = {t_final}", 1)
    assert f"t_final = {t_final}" in text
    path = tmp / name
    path.write_text(text + extra, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    """A folder holding what ``run`` (one law and ``[compare]``), ``paper``, ``sweep``
    (results, summary, an exported sample) and ``tune`` write, each on a tiny horizon."""
    pytest.importorskip("pyarrow")
    pytest.importorskip("cmaes")
    from distributed import LocalCluster

    from robosmc.studies.run import export_sample, run_study
    from robosmc.studies.spec import load_study
    from robosmc.studies.tune import run_tune

    tmp = tmp_path_factory.mktemp("schema")
    out = tmp / "out"
    one = _paper_copy(tmp, "one.toml", "0.05")
    assert main(["run", str(one), "--out", str(out / "run"), "--quiet"]) == 0
    two = _paper_copy(tmp, "compare.toml", "0.05", COMPARE)
    assert main(["run", str(two), "--out", str(out / "compare"), "--quiet"]) == 0
    paper = ["paper", "--out", str(out / "paper"), "--t-final", "1.2", "--no-refine", "--quiet"]
    assert main(paper) == 0
    (tmp / "study.toml").write_text(STUDY, encoding="utf-8")
    (tmp / "tune.toml").write_text(TUNE, encoding="utf-8")
    study, tune = load_study(tmp / "study.toml"), load_study(tmp / "tune.toml")
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
        silence_logs=50,
    ) as cluster:
        address = cluster.scheduler_address
        run_study(study, out / "sweep", scheduler=address, progress=False)
        run_tune(tune, out / "tune", scheduler=address, progress=False)
    export_sample(study, out / "sweep", 1)
    return out


def _embedded(name: str, data: dict) -> list[dict]:
    """The scenarios inside a JSON file robosmc writes (by the file's name)."""
    if name == "metrics.json" and "scenario" in data:  # robosmc run
        return [data["scenario"]]
    if name == "metrics.json":  # robosmc paper: start -> law -> scenario
        return [sc for by_law in data["scenarios"].values() for sc in by_law.values()]
    if name == "study.json":  # the study's store: its base scenario per law
        return list(data["study"]["controllers"].values())
    if name == "tune.json":  # the start and tuned gains, as [compare.<law>] tables
        return [{"compare": {data["controller"]: data[k]}} for k in ("start", "tuned")]
    assert name in {"summary.json", ".robosmc.json"}, name  # results, no scenario
    return []


@pytest.mark.slow
def test_every_written_file_validates(validators, written):
    toml_files = sorted(written.rglob("*.toml"))
    json_files = sorted(written.rglob("*.json"))
    names = {p.relative_to(written).as_posix() for p in [*toml_files, *json_files]}
    assert {
        "run/scenario.toml",
        "compare/scenario.toml",
        "tune/tuned.toml",
        "sweep/samples/1.toml",
        "run/metrics.json",
        "paper/metrics.json",
        "sweep/study.json",
        "sweep/summary.json",
        "tune/tune.json",
    } <= names, names
    for path in toml_files:  # every TOML file robosmc writes is a scenario
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        assert _errors(validators["scenario"], data) == [], path
    assert "compare" in tomllib.loads((written / "compare/scenario.toml").read_text())
    scenarios = 0
    for path in json_files:
        for sc in _embedded(path.name, json.loads(path.read_text(encoding="utf-8"))):
            assert _errors(validators["scenario"], sc) == [], path
            scenarios += 1
    assert scenarios >= 4 + 1 + 1 + 2


# --------------------------------------------------------------------------- refusals

PAPER = tomllib.loads(Path(str(paper_toml_path())).read_text(encoding="utf-8"))


@pytest.mark.parametrize(
    "change",
    [
        {"sim": {"t_finl": 1.0}},  # a misspelled field
        {"sim": {"dt": "1e-4"}},  # a wrong type
        {"sim": {"control_every": 1.5}},
        {"sim": {"dt": True}},
        {"robot": {"kind": "two_link", "m1": [0.5]}},
        {"robot": {"kind": "scara"}},
        {"initial": {"q0": 1.0}},
        {"controller": {"alpha": 6.0}},  # no name: the proposed law, which has no alpha
        {"compare": {}},
        {"compare": {"pid": {"kp": 1.0}}},
        {"compare": {"smc": {"alpah": 6.0}}},
        {"compare": {"smc": {"k1": "4.3"}}},
        {"compare": {"smc": {"name": "smc"}}},
        {"compare": {"ctc": 25.0}},
    ],
    ids=str,
)
def test_scenario_schema_refuses_what_the_run_loader_refuses(validators, tmp_path, change):
    from robosmc.config import dump_toml, load_run_file
    from robosmc.errors import ConfigError

    data = {**PAPER, **change}
    assert not validators["scenario"].is_valid(data)
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(data), encoding="utf-8")
    with pytest.raises(ConfigError):
        load_run_file(path)


@pytest.mark.parametrize(
    "change",
    [
        {"studdy": {"name": "x"}},
        {"study": {"seed": "7"}},
        {"study": {"controllers": ["pid"]}},
        {"tune": {"controller": "stismc", "generatons": 3}},
        {"tune": {"controller": "stismc", "population": 2.5}},
        {"random": {"samples": "32"}},
        {"random": {"samples": -1}},
    ],
    ids=str,
)
def test_study_schema_refuses_what_the_study_loader_refuses(validators, change):
    from robosmc.errors import ConfigError
    from robosmc.studies.spec import study_from_dict

    data = {**tomllib.loads((EXAMPLES / "tune_stismc.toml").read_text()), **change}
    assert not validators["study"].is_valid(data)
    with pytest.raises(ConfigError):
        study_from_dict(data, root=EXAMPLES)


# --------------------------------------------------------------------------- mutated files

FUZZ = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
RUN_FILE = {**PAPER, **tomllib.loads(COMPARE)}  # the paper's arm with [compare.<law>]


def _accepts_run_file(data: dict) -> bool:
    """Whether ``robosmc run`` reads ``data`` (:func:`~robosmc.config.load_run_file`)."""
    from robosmc.config import dump_toml, load_run_file
    from robosmc.errors import ConfigError

    try:
        text = dump_toml(data)
    except (TypeError, ValueError):  # what no TOML file can hold
        return False
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mutated.toml"
        path.write_text(text, encoding="utf-8")
        try:
            load_run_file(path)
        except ConfigError:
            return False
    return True


@FUZZ
@given(st.data())
def test_the_schema_accepts_every_run_file_the_loader_accepts(validators, data):
    mutated = _mutate(RUN_FILE, data.draw)
    if _accepts_run_file(mutated):
        assert _errors(validators["scenario"], mutated) == [], mutated


@FUZZ
@given(st.data())
def test_the_schema_accepts_every_study_file_the_loader_accepts(validators, data):
    from robosmc.errors import ConfigError
    from robosmc.studies.spec import study_from_dict

    mutated = _mutate(tomllib.loads((EXAMPLES / "tune_stismc.toml").read_text()), data.draw)
    try:
        study_from_dict(mutated, root=EXAMPLES)
    except ConfigError:
        return
    assert _errors(validators["study"], mutated) == [], mutated


def test_an_empty_key_in_a_base_section_is_named():  # found by the study fuzz above
    from robosmc.errors import ConfigError
    from robosmc.studies.spec import study_from_dict

    with pytest.raises(ConfigError) as info:
        study_from_dict({"base": {"sim": {"": {"t_final": 5.0}}}})
    assert str(info.value).startswith('base.sim."": unknown key')

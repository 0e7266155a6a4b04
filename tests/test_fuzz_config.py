"""Fuzzing the loaders: random mutations of the shipped files give a valid object or a
ConfigError that names a field, never another exception.

The files mutated are the paper's scenario (``src/robosmc/experiments/paper.toml``) and the
Monte Carlo study (``examples/study_mc.toml``); a mutation deletes or renames a key, swaps a
value for one of another type (huge, tiny, NaN, infinite or negative numbers, unicode text,
arrays, tables, dates), or nests a value one level deeper or shallower. Nothing is
simulated.
"""

from __future__ import annotations

import copy
import datetime
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robosmc.config import Scenario, scenario_from_dict
from robosmc.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "src" / "robosmc" / "experiments" / "paper.toml"
STUDY_TOML = ROOT / "examples" / "study_mc.toml"

NASTY_NUMBERS = st.sampled_from(
    [
        *(0, -1, 1, 3, -0.0, 0.5, -2.5, 2**63, -(2**63), 10**30, 1e308, -1e308, 1e-308),
        *(5e-324, math.nan, math.inf, -math.inf, 1e9, 1e-12, 10**9),
    ]
)
TEXT = st.text(max_size=12)  # any unicode, control characters and NUL included
LEAVES = st.one_of(
    NASTY_NUMBERS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    TEXT,
    st.booleans(),
    st.dates(),
    st.datetimes(),
    st.times(),
)
VALUES = st.one_of(
    LEAVES,
    st.lists(LEAVES, max_size=4),
    st.lists(st.lists(NASTY_NUMBERS, max_size=3), max_size=3),
    st.dictionaries(TEXT, LEAVES, max_size=3),
)
OPERATIONS = ("delete", "rename", "replace", "nest_in_table", "nest_in_array", "lift")


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) into the nested tables and arrays of ``node``."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        out.append((*prefix, key))
        if isinstance(value, dict | list):
            out += _paths(value, (*prefix, key))
    return out


def _mutate(data: dict, draw) -> dict:
    data = copy.deepcopy(data)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        op = draw(st.sampled_from(OPERATIONS))
        value = parent[key]
        if op == "delete":
            del parent[key]
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(TEXT)] = parent.pop(key)
        elif op == "nest_in_table":
            parent[key] = {draw(TEXT): value}
        elif op == "nest_in_array":
            parent[key] = [value]
        elif op == "lift" and isinstance(value, dict) and value:
            inner = draw(st.sampled_from(sorted(value, key=str)))
            parent[key] = value[inner]
        else:
            parent[key] = draw(VALUES)
    return data


def _read(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def _names_a_field(exc: ConfigError) -> None:
    message = str(exc)
    assert exc.field, message
    assert message.startswith(f"{exc.field}: "), message
    assert "\n" not in message, message


FUZZ = settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@FUZZ
@given(st.data())
def test_mutated_paper_scenario(data):
    mutated = _mutate(_read(PAPER_TOML), data.draw)
    try:
        scenario = scenario_from_dict(mutated)
    except ConfigError as exc:
        _names_a_field(exc)
    else:
        assert isinstance(scenario, Scenario)
        assert scenario_from_dict(scenario.to_dict()) == scenario  # it round-trips


@FUZZ
@given(st.data())
def test_mutated_study(data):
    from robosmc.studies.spec import StudySpec, study_from_dict

    mutated = _mutate(_read(STUDY_TOML), data.draw)
    try:
        spec = study_from_dict(mutated, root=STUDY_TOML.parent)
    except ConfigError as exc:
        _names_a_field(exc)
    else:
        assert isinstance(spec, StudySpec) and spec.n_rows >= 1


@pytest.mark.parametrize("path", [PAPER_TOML, STUDY_TOML])
def test_the_shipped_files_load(path):
    from robosmc.studies.spec import study_from_dict

    data = _read(path)
    obj = study_from_dict(data, root=path.parent) if "study" in data else scenario_from_dict(data)
    assert obj is not None


def test_a_date_is_not_a_number():
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"sim": {"dt": datetime.date(2024, 1, 1)}})
    _names_a_field(err.value)
    assert err.value.field == "sim.dt"

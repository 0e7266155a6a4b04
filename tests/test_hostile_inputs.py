"""Hostile input, second round: each class of bad input ends cleanly.

Inputs stay intact, stale or foreign results are never presented as new, bad input is one
line naming the field or argument (exit 2 on the command line, nothing written), nothing
hangs past its stated timeout, no traceback. The classes: the files a study reads (their
contents are part of its identity), stopped workers, flags against the limits of their file
fields, strings of unreasonable size, models too large for a loader, nesting and integers
beyond what a parser or the compiled loop takes, ``robosmc bench``'s flags and a stdout that
cannot be written, numpy values and malformed arguments at the Python API.

Nothing here compiles a kernel: the sweeps run a stand-in task, and every refusal comes
before a run.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from _cli import one_line
from _dask import local_cluster, worker_process, zeros
from _studies import GOOD, STUDY, URDF
from robosmc.cli import main
from robosmc.config import Scenario, load_scenario, scenario_from_dict
from robosmc.errors import ConfigError
from robosmc.limits import (
    ALLOW_LARGE_ENV,
    MAX_MODEL_LINKS,
    MAX_NAME_CHARS,
    MAX_NESTING,
    MAX_STRING_CHARS,
    WORKER_TIMEOUT_ENV,
    check_data,
    check_model_size,
)
from robosmc.studies.spec import load_study, study_from_dict

FLAT = {  # a URDF arm's scenario: no reference or disturbance terms, the arm at rest
    "initial": {"q0": [0.0, 0.0], "dq0": [0.0, 0.0]},
    "reference": {"offset": [0.0, 0.0], "terms": [[], []]},
    "disturbance": {"terms": [[], []]},
    "sim": {"t_final": 0.01},
}


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _exit(argv: list[str]) -> int:
    """The exit code of ``robosmc ARGV`` (argparse's usage errors exit from inside)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _names(exc: ConfigError, field: str) -> None:
    message = str(exc)
    assert exc.field == field, message
    assert message.startswith(f"{field}: ") and "\n" not in message, message
    assert len(message) < 400, message  # the bad value is shown by its head only


def _tree(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


# --------------------------------------------------------------------------- 3: input files


def _urdf_study(tmp_path: Path, **changes) -> Path:
    """A study of two samples on a URDF arm, its base a scenario file beside the URDF."""
    (tmp_path / "arm.urdf").write_text(URDF.format(**{**GOOD, **changes}), encoding="utf-8")
    base = "\n".join(
        [
            'name = "arm"',
            '[robot]\nkind = "urdf"\nurdf = "arm.urdf"',
            "[initial]\nq0 = [0.0, 0.0]\ndq0 = [0.0, 0.0]",
            "[reference]\noffset = [0.0, 0.0]\nterms = [[], []]",
            "[disturbance]\nterms = [[], []]",
            "[sim]\nt_final = 0.01",
        ]
    )
    _write(tmp_path / "base.toml", base + "\n")
    study = '[study]\nname = "arm"\nbase = "base.toml"\ncontrollers = ["smc"]\n'
    return _write(tmp_path / "study.toml", study + "[random]\nsamples = 8\n")


def test_editing_the_urdf_makes_another_study(tmp_path):
    pytest.importorskip("pinocchio")
    path = _urdf_study(tmp_path)
    spec = load_study(path)
    urdf = str((tmp_path / "arm.urdf").resolve())
    assert list(spec.input_digests) == [urdf]
    assert load_study(path).fingerprint == spec.fingerprint  # the same files: the same study
    _urdf_study(tmp_path, m2=2.0)  # the second link twice as heavy
    edited = load_study(path)
    assert edited.fingerprint != spec.fingerprint
    assert edited.to_dict()["inputs"][urdf] != spec.to_dict()["inputs"][urdf]
    # The base scenario file (a tuned-gains file alike) enters by its values.
    text = (tmp_path / "base.toml").read_text(encoding="utf-8")
    (tmp_path / "base.toml").write_text(text + "[controller]\nname = 'smc'\nk1 = 3.0\n")
    assert load_study(path).fingerprint != edited.fingerprint


def test_a_sweep_on_an_edited_urdf_reuses_nothing(tmp_path):
    """Stored rows of the old robot are never presented as the new robot's: not all of
    them (``0 computed, 8 reused``), nor some (one chunk deleted, a table of two robots)."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    pytest.importorskip("pinocchio")
    from robosmc.outdir import OutputDirError
    from robosmc.studies.run import run_study
    from robosmc.studies.store import StoreError

    path = _urdf_study(tmp_path)
    out = tmp_path / "out"
    run = functools.partial(
        run_study, chunk_size=4, evaluate=zeros(0.0), progress=False, report=False
    )
    with local_cluster(1, threads_per_worker=1) as cl:
        first = run(load_study(path), out, scheduler=cl.scheduler_address)
        assert first.rows_computed == 8
        chunks = sorted((out / "chunks").iterdir())
        chunks[0].unlink()  # one chunk lost: the resume must not mix two robots
        before = _tree(out)
        _urdf_study(tmp_path, m2=2.0)
        with pytest.raises((StoreError, OutputDirError), match="results of another"):
            run(load_study(path), out, scheduler=cl.scheduler_address)
        assert _tree(out) == before  # refused before anything in it was touched
        fresh = run(load_study(path), tmp_path / "fresh", scheduler=cl.scheduler_address)
    assert fresh.rows_reused == 0 and fresh.rows_computed == 8


def test_grid_over_urdf_files_digests_each(tmp_path):
    pytest.importorskip("pinocchio")
    _urdf_study(tmp_path)
    other = tmp_path / "heavy.urdf"
    other.write_text(URDF.format(**{**GOOD, "m2": 3.0}), encoding="utf-8")
    data = {
        "study": {"name": "g", "base": "base.toml", "controllers": ["smc"]},
        "grid": {"robot.urdf": [str(tmp_path / "arm.urdf"), str(other)]},
    }
    spec = study_from_dict(data, root=tmp_path)
    assert str(other.resolve()) in spec.input_digests
    fingerprint = spec.fingerprint
    other.write_text(URDF.format(**{**GOOD, "m2": 4.0}), encoding="utf-8")
    assert study_from_dict(data, root=tmp_path).fingerprint != fingerprint


MJCF = """<mujoco model="inc">
  <compiler meshdir="meshes"/>
  <asset><mesh name="tip" file="tip.obj"/></asset>
  <worldbody>
    <body name="link1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 1 0 0" size="0.05" mass="1"/>
      <include file="link2.xml"/>
    </body>
  </worldbody>
</mujoco>
"""
LINK2 = """<mujoco>
  <body name="link2" pos="1 0 0">
    <joint name="j2" type="hinge" axis="0 0 1"/>
    <geom type="capsule" fromto="0 0 0 1 0 0" size="0.05" mass="{m2}"/>
    <geom type="mesh" mesh="tip" pos="1 0 0" mass="0.1"/>
  </body>
</mujoco>
"""
OBJ = "v 0 0 0\nv {x} 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def test_mjcf_includes_and_meshes_enter_the_fingerprint(tmp_path):
    pytest.importorskip("mujoco")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "arm.xml").write_text(MJCF, encoding="utf-8")
    (tmp_path / "link2.xml").write_text(LINK2.format(m2=1.0), encoding="utf-8")
    (tmp_path / "meshes" / "tip.obj").write_text(OBJ.format(x=0.1), encoding="utf-8")
    base = {"robot": {"kind": "mujoco", "mjcf": str(tmp_path / "arm.xml")}, **FLAT}
    data = {"study": {"name": "mj", "controllers": ["smc"]}, "base": base}
    data["study"]["base"] = str(_write(tmp_path / "base.toml", 'name = "mj"\n'))
    spec = study_from_dict(data)
    names = {Path(p).name for p in spec.input_digests}
    assert names == {"arm.xml", "link2.xml", "tip.obj"}
    fingerprints = {spec.fingerprint}
    (tmp_path / "link2.xml").write_text(LINK2.format(m2=2.0), encoding="utf-8")
    fingerprints.add(study_from_dict(data).fingerprint)
    (tmp_path / "meshes" / "tip.obj").write_text(OBJ.format(x=0.2), encoding="utf-8")
    fingerprints.add(study_from_dict(data).fingerprint)
    assert len(fingerprints) == 3


def test_a_long_lived_process_loads_an_edited_urdf_again(tmp_path):
    """The model cache of a process (a Dask worker serving sweep after sweep) is keyed on
    the file's stamp: the edited robot is loaded, not the cached one."""
    pytest.importorskip("pinocchio")
    from robosmc.robots.build import load_true_robot

    path = tmp_path / "arm.urdf"
    path.write_text(URDF.format(**GOOD), encoding="utf-8")
    cfg = scenario_from_dict({"robot": {"kind": "urdf", "urdf": str(path)}, **FLAT}).robot
    assert load_true_robot(cfg).masses[-1] == pytest.approx(1.0)
    path.write_text(URDF.format(**{**GOOD, "m2": 2.5}), encoding="utf-8")
    assert load_true_robot(cfg).masses[-1] == pytest.approx(2.5)


# --------------------------------------------------------------------------- 7: stopped workers


def _stop_once(pids: list[int], stopped: list[float]):
    def stop(record) -> None:
        if not stopped:
            for pid in pids:
                os.kill(pid, signal.SIGSTOP)
            stopped.append(time.monotonic())

    return stop


def _worker_pids() -> list[int]:
    psutil = pytest.importorskip("psutil")
    kids = psutil.Process().children(recursive=True)
    return [p.pid for p in kids if "spawn_main" in " ".join(p.cmdline())]


def test_stopped_workers_of_its_own_cluster_stop_the_sweep(tmp_path, monkeypatch):
    """Every worker of the sweep's LocalCluster SIGSTOPped once a chunk is stored: the
    sweep stops after the timeout with one line, what was stored is kept, and it resumes."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from robosmc.studies.run import StudyError, run_study
    from robosmc.studies.store import ChunkStore

    spec = study_from_dict(STUDY)
    out = tmp_path / "study"
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "2")
    stopped: list[float] = []
    pids: list[int] = []

    def stop(record) -> None:
        if not pids:
            pids.extend(_worker_pids())
            assert pids
        _stop_once(pids, stopped)(record)

    options = {"chunk_size": 4, "progress": False, "report": False}
    try:
        with pytest.raises(StudyError, match=r"no Dask worker .* for 2 s") as info:
            run_study(spec, out, workers=1, evaluate=zeros(0.2), on_chunk=stop, **options)
        waited = time.monotonic() - stopped[0]
    finally:
        for pid in pids:  # killed on the way out; if not, let it go
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGCONT)
    assert "\n" not in str(info.value)
    assert waited < 2 + 8  # the timeout, a poll, and a close that waits for no stopped worker
    stored = ChunkStore(out, spec).scan().n_done
    assert 4 <= stored < spec.n_rows
    with local_cluster(1, threads_per_worker=1) as cl:
        again = run_study(
            spec, out, scheduler=cl.scheduler_address, evaluate=zeros(0.0), **options
        )
    assert again.rows_reused == stored and again.rows_computed == spec.n_rows - stored


def test_stopped_workers_behind_a_scheduler_stop_the_sweep(tmp_path, monkeypatch):
    """A scheduler whose every worker is stopped keeps them for minutes (worker-ttl): the
    sweep stops after --worker-timeout all the same, with one line, results kept."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from robosmc.studies.run import StudyError, run_study
    from robosmc.studies.store import ChunkStore

    spec = study_from_dict(STUDY)
    out = tmp_path / "study"
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "3")
    with local_cluster() as cl:
        stopped: list[float] = []
        with worker_process(cl.scheduler_address) as worker:
            with pytest.raises(StudyError, match=r"no Dask worker .* for 3 s"):
                run_study(
                    spec,
                    out,
                    scheduler=cl.scheduler_address,
                    chunk_size=4,
                    evaluate=zeros(0.2),
                    on_chunk=_stop_once([worker.pid], stopped),
                    progress=False,
                    report=False,
                )
            assert time.monotonic() - stopped[0] < 3 + 8
            assert len(cl.scheduler.workers) == 1  # the scheduler still counts it
    stored = ChunkStore(out, spec).scan().n_done
    assert 4 <= stored < spec.n_rows


# --------------------------------------------------------------------------- 8: flags


TUNE_STUDY = """
[study]
name = "t"
controllers = ["smc"]
[base]
sim.t_final = 0.05
[random]
samples = 2
[tune]
gains = { k1 = [0.5, 10.0] }
"""


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["tune", "{study}", "--generations", "1000000000000"], "--generations"),
        (["tune", "{study}", "--generations", str(2**64)], "--generations"),
        (["sweep", "{study}", "--chunk-size", str(2**64)], "--chunk-size"),
        (["sweep", "{study}", "--export-sample", str(2**64)], "--export-sample"),
        (["hardware", "--samples", "1000000000000"], "--samples"),
        (["hardware", "--point-samples", "1000000000000"], "--point-samples"),
        (["hardware", "--t-final", "1e12"], "--t-final"),
        (["hardware", "--workers", "1000000"], "--workers"),
        (["run", "{scenario}", "--record-every", str(2**64)], "--record-every"),
        (["run", "{scenario}", "--set", f"sim.control_every={2**64}"], "sim.control_every"),
        (["run", "{scenario}", "--set", f"noise.seed={2**64}"], "noise.seed"),
        (["run", "{scenario}", "--set", f"name='{'x' * 5000}'"], "name"),
    ],
)
def test_flags_obey_the_limits_of_their_file_fields(argv, flag, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    study = _write(tmp_path / "study.toml", TUNE_STUDY)
    scenario = _write(tmp_path / "scenario.toml", "[sim]\nt_final = 0.01\n")
    out = tmp_path / "out"
    argv = [a.format(study=study, scenario=scenario) for a in argv] + ["--out", str(out)]
    tic = time.perf_counter()
    assert _exit(argv) == 2
    assert time.perf_counter() - tic < 30.0
    assert flag in one_line(capsys)
    assert not out.exists()


# --------------------------------------------------------------------------- 9: string sizes

MEGA = "x" * 10**6


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"name": MEGA}, "name"),
        ({"name": "n" * (MAX_NAME_CHARS + 1)}, "name"),
        ({"robot": {"kind": "urdf", "urdf": MEGA}}, "robot.urdf"),
        ({"robot": {"kind": "example", "example": "p" * 300}}, "robot.example"),
        ({"robot": {"kind": "mujoco", "mjcf": "m" * (MAX_STRING_CHARS + 1)}}, "robot.mjcf"),
        (
            {"robot": {"kind": "urdf", "urdf": "a.urdf", "lock_joints": [MEGA]}},
            "robot.lock_joints[0]",
        ),
        ({"sim": {MEGA: 1.0}}, "sim"),
        ({"reference": {"kind": MEGA}}, "reference.kind"),
    ],
)
def test_huge_strings_are_refused_naming_the_field(data, field):
    tic = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(data)
    assert time.perf_counter() - tic < 1.0
    _names(err.value, field)


def test_huge_strings_through_replace_and_the_files(tmp_path, capsys):
    with pytest.raises(ConfigError) as err:
        Scenario().replace(name=MEGA)
    _names(err.value, "name")
    with pytest.raises(ConfigError) as err:
        Scenario(name=MEGA)  # built directly: validated all the same
    _names(err.value, "name")
    scenario = _write(tmp_path / "big.toml", f'name = "{MEGA}"\n[sim]\nt_final = 0.05\n')
    out = tmp_path / "out"
    tic = time.perf_counter()
    assert main(["run", str(scenario), "--out", str(out)]) == 2
    assert time.perf_counter() - tic < 5.0
    assert one_line(capsys).startswith("robosmc: error: name: a string of 1000000")
    assert not out.exists()
    study = _write(tmp_path / "s.toml", f'[study]\nname = "{"s" * 300}"\n[random]\nsamples = 2\n')
    with pytest.raises(ConfigError) as err:
        load_study(study)
    _names(err.value, "study.name")
    with pytest.raises(ConfigError) as err:
        study_from_dict({"study": {"name": "s"}, "grid": {MEGA: [1.0]}})
    _names(err.value, "grid")


# --------------------------------------------------------------------------- 10: model size


def _chain_urdf(path: Path, links: int) -> Path:
    out = ['<?xml version="1.0"?>', '<robot name="chain">', '<link name="l0"/>']
    inertial = (
        '<inertial><origin xyz="0.05 0 0"/><mass value="1"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
    )
    for i in range(1, links):
        out.append(
            f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/>'
            f'<child link="l{i}"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>'
            '<limit lower="-3" upper="3" effort="100" velocity="10"/></joint>'
            f'<link name="l{i}">{inertial}</link>'
        )
    out.append("</robot>")
    path.write_text("\n".join(out), encoding="utf-8")
    return path


def _chain_mjcf(path: Path, bodies: int, nested: bool = True) -> Path:
    body = '<body name="b{i}" pos="0.1 0 0"><joint name="j{i}" axis="0 0 1"/><geom size="0.01"/>'
    if nested:
        xml = "".join(body.format(i=i) for i in range(bodies)) + "</body>" * bodies
    else:
        xml = "".join(body.format(i=i) + "</body>" for i in range(bodies))
    path.write_text(f"<mujoco><worldbody>{xml}</worldbody></mujoco>", encoding="utf-8")
    return path


@pytest.mark.parametrize("kind", ["urdf", "mujoco"])
def test_a_urdf_chain_of_thousands_of_links_is_refused_before_the_loader(kind, tmp_path):
    """A chain of 4000 links crashed Pinocchio's loader (exit 139); it is counted first."""
    pytest.importorskip("pinocchio" if kind == "urdf" else "mujoco")
    path = _chain_urdf(tmp_path / "chain.urdf", 4000)
    tic = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"robot": {"kind": kind, "urdf": str(path)}})
    assert time.perf_counter() - tic < 5.0
    _names(err.value, "robot.urdf")
    assert f"more than {MAX_MODEL_LINKS} <link>" in str(err.value)


@pytest.mark.parametrize("nested", [True, False])
def test_an_mjcf_of_thousands_of_bodies_is_refused_before_the_loader(nested, tmp_path):
    pytest.importorskip("mujoco")
    path = _chain_mjcf(tmp_path / "chain.xml", 4000, nested)
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"robot": {"kind": "mujoco", "mjcf": str(path)}})
    _names(err.value, "robot.mjcf")
    assert "<body>" in str(err.value) or "<joint>" in str(err.value)


def test_the_model_bound_counts_without_loading(tmp_path):
    check_model_size(_chain_urdf(tmp_path / "ok.urdf", MAX_MODEL_LINKS))  # at the bound
    with pytest.raises(ConfigError, match="more than"):
        check_model_size(_chain_urdf(tmp_path / "big.urdf", MAX_MODEL_LINKS + 1))
    check_model_size(_chain_mjcf(tmp_path / "ok.xml", MAX_MODEL_LINKS, nested=False), "mjcf")
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody>", encoding="utf-8")
    check_model_size(tmp_path / "bad.xml")  # not well-formed: the loader says why
    # Bodies split over included files count together.
    half = MAX_MODEL_LINKS // 2 + 1
    body = '<body name="{p}{i}"><joint name="{p}j{i}"/><geom size="0.01"/></body>'
    for part in ("a", "b"):
        bodies = "".join(body.format(p=part, i=i) for i in range(half))
        (tmp_path / f"{part}.xml").write_text(f"<mujoco>{bodies}</mujoco>", encoding="utf-8")
    main = '<mujoco><worldbody><include file="a.xml"/><include file="b.xml"/></worldbody></mujoco>'
    (tmp_path / "split.xml").write_text(main, encoding="utf-8")
    with pytest.raises(ConfigError, match="more than"):
        check_model_size(tmp_path / "split.xml", "mjcf")


def test_a_chain_in_a_subprocess_ends_in_one_line(tmp_path):
    """Through the command line, where the crash was: exit 2, one line, nothing written."""
    pytest.importorskip("pinocchio")
    chain = _chain_urdf(tmp_path / "chain.urdf", 5000)
    scenario = _write(tmp_path / "s.toml", f'[robot]\nkind = "urdf"\nurdf = "{chain.name}"\n')
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "robosmc.cli", "run", str(scenario), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "robot.urdf" in proc.stderr
    assert not out.exists()


# --------------------------------------------------------------------------- 11: nesting, ints


def _nested(depth: int) -> str:
    return "[sim]\nt_final = " + "[" * depth + "]" * depth + "\n"


@pytest.mark.parametrize("depth", [MAX_NESTING + 1, 100, 5000, 20000])
def test_deeply_nested_toml_is_one_line(depth, tmp_path, capsys):
    path = _write(tmp_path / "deep.toml", _nested(depth))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert "nested" in str(err.value) and "\n" not in str(err.value)
    study = _write(tmp_path / "study.toml", "[study]\nname = 'x'\n[base]\n" + _nested(depth)[6:])
    with pytest.raises(ConfigError, match="nested"):
        load_study(study)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "nested" in one_line(capsys)
    assert not out.exists()


def test_deeply_nested_dicts_are_refused_without_recursion():
    value: object = 1.0
    for _ in range(100_000):
        value = [value]
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"initial": {"q0": value}})
    assert err.value.field.startswith("initial.q0[0]") and "nested" in str(err.value)
    check_data({"a": [[[1.0]]]})  # a real file's depth


INT_FIELDS = [
    ("sim.control_every", 2**64),
    ("sim.control_every", 2**63 - 1),  # int64, but more steps than the run has
    ("noise.seed", 2**64),
    ("sensing.encoder_counts", 2**64),
    ("sensing.delay", 2**64),
    ("actuation.delay", 2**70),
]


@pytest.mark.parametrize(("path", "value"), INT_FIELDS)
def test_integers_beyond_int64_are_refused_naming_the_field(path, value, tmp_path, capsys):
    section, key = path.split(".")
    with pytest.raises(ConfigError) as err:  # a dict, as a file parses
        scenario_from_dict({section: {key: value}})
    _names(err.value, path)
    with pytest.raises(ConfigError) as err:  # replace, a Python int and numpy's
        Scenario().replace(**{path: value})
    _names(err.value, path)
    file = _write(tmp_path / "s.toml", f"[{section}]\n{key} = {value}\n")
    out = tmp_path / "out"
    assert main(["run", str(file), "--out", str(out)]) == 2  # the command line
    assert path in one_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("section", "field"),
    [
        ({"study": {"seed": 2**64}}, "study.seed"),
        ({"study": {"chunk_size": 2**64}}, "study.chunk_size"),
        ({"random": {"samples": 2**64}}, "random.samples"),
        (
            {"random": {"samples": 2}, "tune": {"gains": {"k1": [0.5, 10]}, "generations": 2**64}},
            "tune.generations",
        ),
    ],
)
def test_study_integers_beyond_int64_name_the_field(section, field, monkeypatch):
    monkeypatch.setenv(ALLOW_LARGE_ENV, "1")  # no count limit: the integer bound holds
    data = {"study": {"name": "i", "controllers": ["smc"]}, "base": {"sim": {"t_final": 0.05}}}
    for key, table in section.items():
        data[key] = {**data.get(key, {}), **table}
    with pytest.raises(ConfigError) as err:
        study_from_dict(data)
    _names(err.value, field)


# --------------------------------------------------------------------------- 13: bench, stdout


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--batch", "0"], "--batch"),
        (["--batch", "-5"], "--batch"),
        (["--batch", "1000000000000"], "--batch"),
        (["--threads", "0"], "--threads"),
        (["--threads", "1000000"], "--threads"),
        (["--repeat", "0"], "--repeat"),
        (["--repeat", "-1"], "--repeat"),
        (["--t-final", "nan"], "--t-final"),
        (["--t-final", "1e9"], "--t-final"),
        (["--reference-t-final", "-1"], "--reference-t-final"),
        (["--parts"], "--parts"),
    ],
)
def test_bench_flags_are_checked_before_any_work(argv, flag, capsys, monkeypatch):
    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    tic = time.perf_counter()
    assert main(["bench", *argv]) == 2
    assert time.perf_counter() - tic < 5.0
    assert flag in one_line(capsys)
    assert capsys.readouterr().out == ""


def test_bench_flags_that_are_not_integers_are_usage_errors(capsys):
    with pytest.raises(SystemExit) as info:
        main(["bench", "--batch", "1e12"])
    assert info.value.code == 2 and "--batch" in one_line(capsys)


def _robosmc(*argv: str, stdout) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "robosmc.cli", *argv],
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
@pytest.mark.parametrize("kind", ["scenario", "study"])
def test_a_full_stdout_is_one_line_and_a_failure(kind):
    with open("/dev/full", "w") as full:
        proc = _robosmc("schema", kind, stdout=full)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines() == [
        "robosmc: error: stdout: cannot write the output (No space left on device)"
    ]


def test_a_closed_pipe_is_one_line_and_a_failure():
    """``robosmc schema | head -1``: the reader gone before the output is written (its end
    of the pipe closed first, so that the pipe's buffer cannot hide the failure)."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = _robosmc("schema", stdout=write)
    finally:
        os.close(write)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines() == [
        "robosmc: error: stdout: cannot write the output (closed by its reader)"
    ]


def test_other_write_errors_are_not_taken_for_stdout(monkeypatch):
    """An OSError of a command's own files is not blamed on stdout: it propagates."""
    import robosmc.cli as cli

    def fails(args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli, "_cmd_schema", fails)
    saved = sys.stdout
    with pytest.raises(OSError):
        main(["schema"])
    assert sys.stdout is saved  # restored


# --------------------------------------------------------------------------- 14: the Python API


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("sim.dt", np.longdouble(1e-4)),
        ("sim.dt", np.float32(1e-4)),
        ("sim.control_every", np.int64(2)),
        ("robot.m2", np.float16(1.5)),
        ("initial.q0", np.array([1.0, 1.5])),
        ("initial.q0", np.array([1.0, 1.5], dtype=np.longdouble)),
        ("initial.q0", [np.float64(1.0), np.float32(1.5)]),
        ("initial.q0", (np.int64(1), np.float32(1.5))),
        ("sensing.encoder_counts", np.uint16(4096)),
        ("noise.seed", np.uint64(7)),
    ],
)
def test_numpy_values_are_taken_as_python_numbers(path, value):
    s = Scenario().replace(**{path: value})
    got = s.replace(**{path: value})
    section, key = path.split(".")
    stored = getattr(getattr(s, section), key)
    for v in np.ravel(stored).tolist():
        assert type(v) in (int, float)
    np.testing.assert_allclose(
        np.asarray(stored, dtype=float), np.asarray(value, dtype=float), rtol=1e-3
    )
    assert got == s


def test_paper_scenario_takes_a_numpy_start():
    from robosmc.experiments.paper import paper_scenario

    s = paper_scenario(q0=np.array([1.0, 1.5]))
    assert s == paper_scenario() and s.initial.q0 == (1.0, 1.5)
    assert paper_scenario(q0=(np.float32(0.2), np.float64(2.0))).initial.q0[1] == 2.0


@pytest.mark.parametrize(
    ("kwargs", "exc", "words"),
    [
        ({"overrides": {"robot.m2": 1.5}}, ConfigError, "overrides['robot.m2']: must be an array"),
        ({"overrides": {"robot.m2": np.float64(1.5)}}, ConfigError, "overrides['robot.m2']"),
        ({"overrides": {"controller.name": "smc"}}, ConfigError, "overrides['controller.name']"),
        ({"overrides": [("robot.m2", [1.5])]}, ConfigError, "overrides: must be a mapping"),
        ({"overrides": {"robot.m2": [1.5, 1.6], "robot.m1": [0.5]}}, ConfigError, "same length"),
        ({"overrides": {"robot.m2": [1.5]}, "progress": "no"}, TypeError, "progress must be"),
        ({"overrides": {"robot.m2": [1.5]}, "record_every": 2**64}, ValueError, "record_every"),
        ({"overrides": {"robot.m2": [1.5]}, "block": 2**64}, ValueError, "block"),
    ],
)
def test_simulate_batch_arguments_name_themselves(kwargs, exc, words):
    import robosmc

    base = robosmc.paper_scenario("smc").replace(**{"sim.t_final": 0.001})
    overrides = kwargs.pop("overrides")
    with pytest.raises(exc) as err:
        robosmc.simulate_batch(base, overrides, **kwargs)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_replace_refuses_what_is_not_a_mapping():
    from robosmc.config import with_overrides

    with pytest.raises(ConfigError) as err:
        with_overrides(Scenario(), [("robot.m2", 1.5)])
    _names(err.value, "overrides")

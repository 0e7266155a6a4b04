"""Careless and hostile input: one line naming the field, never a traceback, nothing hangs.

Size limits are refused at load time, in a time that does not grow with the study; a
scheduler address that is malformed (exit 2), or that is not a scheduler or has no worker
(exit 1), answers in one line within its timeouts; a sweep whose every worker dies stops
with its stored chunks kept, and the next run resumes. No test here simulates: the cluster
tests run a stand-in task that returns zeros.
"""

from __future__ import annotations

import http.server
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from _cli import one_line
from _dask import local_cluster, worker_process, zeros
from _studies import GOOD, STUDY, STUDY_TOML, URDF
from robosmc.cli import main
from robosmc.config import scenario_from_dict
from robosmc.errors import ConfigError
from robosmc.limits import (
    ALLOW_LARGE_ENV,
    MAX_STEPS,
    WORKER_TIMEOUT_ENV,
    check_memory,
    total_memory,
)
from robosmc.studies.spec import FULL_GRID_CHECK, StudySpec, study_from_dict


def _write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _study(**sections) -> dict:
    data = {k: dict(v) for k, v in STUDY.items()}
    for key, value in sections.items():
        data[key] = value
    return data


# --------------------------------------------------------------------------- size limits


@pytest.mark.parametrize(
    ("sim", "field"),
    [
        ({"t_final": 1e9}, "sim.t_final"),
        ({"dt": 1e-12}, "sim.dt"),
        ({"t_final": 2e4}, "sim.t_final"),
    ],
)
def test_runs_beyond_the_step_limit_are_refused_at_load(sim, field, monkeypatch):
    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    steps = sim.get("t_final", 20.0) / sim.get("dt", 1e-4)
    assert steps > MAX_STEPS
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"sim": sim})
    assert err.value.field == field
    assert "steps per run" in str(err.value) and ALLOW_LARGE_ENV in str(err.value)
    # The limit lifted: the same scenario loads (running it is the user's call).
    monkeypatch.setenv(ALLOW_LARGE_ENV, "1")
    if steps < 1e9:
        assert scenario_from_dict({"sim": sim}).sim.n_steps == round(steps)


def test_run_cli_refuses_a_huge_horizon_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    path = _write(tmp_path, "[sim]\nt_final = 1e9\n", "big.toml")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "sim.t_final" in one_line(capsys)
    assert not out.exists()
    assert os.environ.get(ALLOW_LARGE_ENV) is None


def test_run_cli_refuses_a_record_that_cannot_fit(tmp_path, capsys, monkeypatch):
    import robosmc.limits

    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    monkeypatch.setattr(robosmc.limits, "total_memory", lambda: 2**30)  # a 1 GiB machine
    path = _write(tmp_path, "[sim]\nt_final = 1000.0\n", "long.toml")  # 10^7 steps
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = one_line(capsys)
    assert "sim.t_final: recording 1 run(s)" in err and "GiB" in err
    assert not out.exists()


def test_paper_cli_refuses_records_that_cannot_fit(tmp_path, capsys, monkeypatch):
    import robosmc.limits

    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    monkeypatch.setattr(robosmc.limits, "total_memory", lambda: 2**30)  # a 1 GiB machine
    out = tmp_path / "out"
    # 10^6 steps per run is within the step limit; five records of them are not in 1 GiB.
    assert main(["paper", "--t-final", "100", "--no-refine", "--out", str(out)]) == 2
    err = one_line(capsys)
    assert err.startswith("robosmc: error: t_final: recording 5 runs") and "GiB" in err
    assert not out.exists()


def test_memory_beyond_the_machine_is_refused_even_when_large_is_allowed(monkeypatch):
    ram = total_memory()
    if ram is None:  # pragma: no cover - not POSIX
        pytest.skip("the system does not report its memory")
    for allowed in ("", "1"):
        monkeypatch.setenv(ALLOW_LARGE_ENV, allowed)
        with pytest.raises(ConfigError, match="memory"):
            check_memory("x", 2 * ram, "a thing")
        check_memory("x", ram / 4, "a thing")


@pytest.mark.parametrize(
    ("sections", "field"),
    [
        (
            {"random": {"samples": 10**9, "mass_scale": {"low": 0.8, "high": 1.2}}},
            "random.samples",
        ),
        # 10^9 grid points: nine paths of ten values
        (
            {
                "grid": {
                    path: [1.0 + j / 10 for j in range(10)]
                    for path in (
                        *("robot.m1", "robot.m2", "robot.m1_nominal", "robot.m2_nominal"),
                        *("robot.J1", "robot.J2", "noise.q_std", "noise.dq_std"),
                        "disturbance.amplitude_scale",
                    )
                },
                "random": {},
            },
            "grid",
        ),
        (
            {
                "random": {"samples": 10, "mass_scale": {"low": 0.8, "high": 1.2}},
                "tune": {"gains": {"k1": [0.5, 10.0]}, "population": 10**8},
            },
            "tune.population",
        ),
        (
            {
                "random": {"samples": 10, "mass_scale": {"low": 0.8, "high": 1.2}},
                "tune": {"gains": {"k1": [0.5, 10.0]}, "generations": 10**9},
            },
            "tune.generations",
        ),
        ({"base": {"sim": {"t_final": 1e9}}}, "base.sim.t_final"),
        ({"base": {"sim": {"dt": 1e-12}}}, "base.sim.dt"),
    ],
)
def test_huge_studies_are_refused_quickly(sections, field, monkeypatch):
    monkeypatch.delenv(ALLOW_LARGE_ENV, raising=False)
    tic = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        study_from_dict(_study(**sections))
    assert time.perf_counter() - tic < 1.0
    assert err.value.field == field
    assert "beyond the limit" in str(err.value)


def test_study_checks_draw_no_sample(monkeypatch):
    """The checks are O(parameters): no sample is drawn, a million samples load at once."""

    def no_draw(self, r):
        raise AssertionError("a sample was drawn while checking the study")

    monkeypatch.setattr(StudySpec, "draw", no_draw)
    tic = time.perf_counter()
    spec = study_from_dict(_study(random={**STUDY["random"], "samples": 10**6}))
    assert time.perf_counter() - tic < 1.0
    assert spec.n_rows == 10**6


def test_random_factors_are_checked_on_their_bounds():
    # A normal factor: mean ± z std for the study's draws, z growing with the draws.
    normal = {"samples": 100, "robot.m2": {"mean": 1.5, "std": 0.3}}
    with pytest.raises(ConfigError) as err:
        study_from_dict(_study(random=normal))
    assert err.value.field == "random.robot.m2" and "std" in str(err.value)
    narrow = {"samples": 100, "robot.m2": {"mean": 1.5, "std": 0.05}}
    assert study_from_dict(_study(random=narrow)).samples == 100
    # A choice of masses: every value checked, named by the factor.
    choice = {"samples": 4, "mass_scale": {"values": [1.0, -1.0]}}
    with pytest.raises(ConfigError, match=r"random\.mass_scale: gives robot\.m1 = -0\.5"):
        study_from_dict(_study(random=choice))
    with pytest.raises(ConfigError, match=r"random\.mass_scale\.values"):
        study_from_dict(_study(random={"samples": 4, "mass_scale": {"values": ["a"]}}))


def test_a_large_grid_checks_every_value_of_every_path():
    values = [1.0 + j for j in range(FULL_GRID_CHECK // 2 + 1)]
    ok = {"controller.k1": values, "robot.m2": [1.5, 1.6]}
    spec = study_from_dict(_study(grid=ok, random={}))
    assert spec.n_grid > FULL_GRID_CHECK  # checked on its axes, not point by point
    bad = {"controller.k1": values, "robot.m2": [1.5, -1.0]}
    with pytest.raises(ConfigError) as err:
        study_from_dict(_study(grid=bad, random={}))
    assert err.value.field == "grid.robot.m2"


def test_sweep_refuses_a_million_workers(tmp_path, capsys):
    study = _write(tmp_path, STUDY_TOML)
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--workers", "1000000"]) == 2
    assert "--workers" in one_line(capsys)
    assert not out.exists()


# --------------------------------------------------------------------------- the scheduler


@pytest.mark.parametrize(
    "address",
    [
        "notaurl",
        "http://127.0.0.1:8787",
        "https://example.org/status",
        "foo://127.0.0.1:8786",
        "tcp://127.0.0.1",
        "tcp://127.0.0.1:0",
        "tcp://127.0.0.1:99999",
        "tcp://:8786",
        "tcp://a b:8786",
        "tcp://127.0.0.1:8786\x00",
        "",
        pytest.param("x" * 5000, id="5000-characters"),
    ],
)
def test_malformed_scheduler_is_a_usage_error(address, tmp_path, capsys):
    pytest.importorskip("distributed")
    study = _write(tmp_path, STUDY_TOML)
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--scheduler", address]) == 2
    assert "--scheduler" in one_line(capsys)
    assert not out.exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Quiet(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):  # no request log on stderr
        pass


def test_scheduler_that_is_a_web_server(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import robosmc.studies.run as run

    monkeypatch.setattr(run, "CONNECT_TIMEOUT_S", 1.0)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", _free_port()), _Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        study = _write(tmp_path, STUDY_TOML)
        out = tmp_path / "out"
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        tic = time.perf_counter()
        assert main(["sweep", str(study), "--out", str(out), "--scheduler", address]) == 1
        assert time.perf_counter() - tic < 10.0
        assert "cannot reach a Dask scheduler" in one_line(capsys)
        assert not out.exists()
        # Nothing listening at all: the same, at once.
        closed = f"tcp://127.0.0.1:{_free_port()}"
        assert main(["sweep", str(study), "--out", str(out), "--scheduler", closed]) == 1
        assert "cannot reach a Dask scheduler" in one_line(capsys)
    finally:
        server.shutdown()
        server.server_close()


def test_scheduler_without_workers_and_its_dashboard(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    import robosmc.studies.run as run

    monkeypatch.setattr(run, "CONNECT_TIMEOUT_S", 1.0)
    study = _write(tmp_path, STUDY_TOML)
    with local_cluster() as cl:
        argv = ["sweep", str(study), "--out", str(tmp_path / "a"), "--quiet"]
        tic = time.perf_counter()
        code = main([*argv, "--scheduler", cl.scheduler_address, "--worker-timeout", "1"])
        assert code == 1 and time.perf_counter() - tic < 10.0
        assert "no Dask worker" in one_line(capsys)
        assert os.environ.get(WORKER_TIMEOUT_ENV) is None  # set for the command only
        link = cl.dashboard_link
        if link:
            port = link.split("//", 1)[1].split("/", 1)[0].rsplit(":", 1)[1]
            argv = ["sweep", str(study), "--out", str(tmp_path / "b"), "--quiet"]
            assert main([*argv, "--scheduler", f"tcp://127.0.0.1:{port}"]) == 1
            assert "cannot reach a Dask scheduler" in one_line(capsys)
            assert not (tmp_path / "b").exists()


# --------------------------------------------------------------------------- workers die


def test_every_worker_dies_then_the_sweep_stops_and_resumes(tmp_path, monkeypatch):
    """A real worker process, SIGKILLed once it has stored a chunk (no nanny restarts it):
    the sweep stops after the no-worker timeout with what was stored, and resumes."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from robosmc.studies.run import StudyError, run_study
    from robosmc.studies.store import ChunkStore

    spec = study_from_dict(STUDY)
    out = tmp_path / "study"
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "2")
    with local_cluster() as cl:
        with worker_process(cl.scheduler_address) as worker:

            def kill_the_worker(record) -> None:
                if worker.poll() is None:
                    worker.send_signal(signal.SIGKILL)
                    worker.wait()

            with pytest.raises(StudyError, match=r"no Dask worker .* for 2 s"):
                run_study(
                    spec,
                    out,
                    scheduler=cl.scheduler_address,
                    chunk_size=4,
                    evaluate=zeros(0.2),
                    on_chunk=kill_the_worker,
                    progress=False,
                    report=False,
                )
        stored = ChunkStore(out, spec).scan().n_done
        assert 4 <= stored < spec.n_rows  # what was stored before it died is kept
        # A worker again, and the same folder: only the rest is computed.
        cl.scale(1)
        again = run_study(
            spec,
            out,
            scheduler=cl.scheduler_address,
            chunk_size=4,
            evaluate=zeros(0.0),
            progress=False,
            report=False,
        )
    assert again.rows_reused == stored
    assert again.rows_computed == spec.n_rows - stored
    assert ChunkStore(out, spec).scan().n_done == spec.n_rows


def test_the_scheduler_dies_mid_sweep_then_one_line_and_results_kept(tmp_path, monkeypatch):
    """A real scheduler process, SIGKILLed once a chunk is stored: the sweep stops with one
    line (not Dask's tracebacks), and what was stored is kept."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from robosmc.studies.run import StudyError, run_study
    from robosmc.studies.store import ChunkStore

    spec = study_from_dict(STUDY)
    out = tmp_path / "study"
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "2")
    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    scheduler_argv = ["--host", "127.0.0.1", "--port", port, "--dashboard-address", ":0"]
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", *scheduler_argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with worker_process(address):

            def kill_the_scheduler(record) -> None:
                if scheduler.poll() is None:
                    scheduler.send_signal(signal.SIGKILL)
                    scheduler.wait()

            with pytest.raises(StudyError, match="Dask scheduler") as info:
                run_study(
                    spec,
                    out,
                    scheduler=address,
                    chunk_size=4,
                    evaluate=zeros(0.2),
                    on_chunk=kill_the_scheduler,
                    progress=False,
                    report=False,
                )
            assert "\n" not in str(info.value)
    finally:
        if scheduler.poll() is None:
            scheduler.kill()
            scheduler.wait()
    stored = ChunkStore(out, spec).scan().n_done
    assert 4 <= stored < spec.n_rows  # what was stored before it died is kept


# --------------------------------------------------------------------------- URDF files


def _urdf(tmp_path: Path, name: str = "arm.urdf", **changes) -> Path:
    path = tmp_path / name
    path.write_text(URDF.format(**{**GOOD, **changes}), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("changes", "link", "words"),
    [
        ({"m1": -1.0}, "link1", "mass -1 must be > 0"),
        ({"m2": 0.0}, "link2", "mass 0 with a nonzero inertia"),
        ({"ixx": -0.01}, "link1", "not positive semi-definite"),
        ({"ixx": 0.01, "iyy": 0.01, "izz": 0.05}, "link1", "triangle inequality"),
        ({"m1": "nan"}, "link1", "must be finite"),
        ({"m1": "heavy"}, "link1", "is not a number"),
    ],
)
def test_urdf_with_an_impossible_body_names_the_link(changes, link, words, tmp_path):
    pytest.importorskip("pinocchio")
    path = _urdf(tmp_path, **changes)
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"robot": {"kind": "urdf", "urdf": str(path)}})
    assert err.value.field == "robot.urdf"
    assert f"link {link!r}" in str(err.value) and words in str(err.value)


def test_urdf_joint_that_moves_no_mass(tmp_path):
    pytest.importorskip("pinocchio")
    from robosmc.robots.pinocchio_robot import PinocchioRobot

    text = URDF.format(**GOOD).replace(
        '<mass value="1.0"/>\n      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" '
        'izz="0.01"/>\n    </inertial>\n  </link>\n</robot>',
        '<mass value="0"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
        'izz="0"/>\n    </inertial>\n  </link>\n</robot>',
    )
    assert 'mass value="0"' in text  # link2, the last one, is a massless frame
    path = tmp_path / "massless.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"link 'link2': joint 'joint2' moves no mass"):
        PinocchioRobot.from_urdf(path)
    assert PinocchioRobot.from_urdf(_urdf(tmp_path)).n == 2  # the good arm loads


@pytest.mark.parametrize(
    "urdf", ["arm\\u0000.urdf", "x" * 300 + ".urdf", "/".join(["d"] * 3000), "a\\u0007b.urdf"]
)
def test_urdf_path_nobody_can_open_is_one_line(urdf, tmp_path, capsys):
    path = _write(tmp_path, f'[robot]\nkind = "urdf"\nurdf = "{urdf}"\n', "s.toml")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "robot.urdf" in one_line(capsys)
    assert not out.exists()


def test_urdf_study_is_checked_before_any_work(tmp_path, capsys):
    pytest.importorskip("pinocchio")
    urdf = _urdf(tmp_path, m1=-2.0)
    _write(tmp_path, f'[robot]\nkind = "urdf"\nurdf = "{urdf.name}"\n', "base.toml")
    study = _write(tmp_path, '[study]\nbase = "base.toml"\n[random]\nsamples = 2\n')
    out = tmp_path / "out"
    tic = time.perf_counter()
    assert main(["sweep", str(study), "--out", str(out)]) == 2
    assert time.perf_counter() - tic < 10.0
    err = one_line(capsys)
    assert "study.base.robot.urdf" in err and "link 'link1'" in err
    assert not out.exists()

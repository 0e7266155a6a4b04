"""Results are never lost or mislabelled; an output folder belongs to one job.

Most cases need no simulation: a study folder is filled with chunk files of made-up
results through the store's own writer (valid files: right fingerprint, rows, checksum),
and each refusal is checked to leave the folder bit for bit as it was. One real
``robosmc run`` (a short horizon of the paper's scenario, the kernel other tests compile)
gives a run folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from _dask import NO_SCHEDULER
from _studies import TUNE, fake_result, filled, write_study
from robosmc._io import atomic_output_dir
from robosmc.cli import main
from robosmc.outdir import (
    LOCK,
    MANIFEST,
    Job,
    OutputDirError,
    check_before,
    check_owner,
    check_path,
    folder_lock,
    input_job,
    read_manifest,
    write_manifest,
)
from robosmc.studies.spec import load_study
from robosmc.studies.store import (
    ChunkStore,
    StoreError,
    open_study_folder,
    study_job,
)


def _listing(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` (hidden ones too) and a SHA-256 of its bytes."""
    if not folder.exists():
        return {}
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _refused(argv: list[str], capsys, *words: str) -> str:
    """``robosmc argv`` exits 2 with one line on stderr naming --out and ``words``."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def two(tmp_path):
    """A big study filled into D, and a smaller one of the same name."""
    src = tmp_path / "src"
    big = load_study(write_study(src, "big", samples=3))
    tiny = load_study(write_study(src / "tiny", "big", samples=1))
    out = tmp_path / "D"
    filled(big, out)
    return big, tiny, out


# --------------------------------------------------------------------------- 1. mismatched study


@pytest.mark.parametrize(
    "mode",
    [
        ["--report-only"],
        ["--export-sample", "0"],
        ["--no-report", *NO_SCHEDULER],  # resume: refused before Dask
        [],
    ],
)
def test_mismatched_study_refused_before_the_folder_is_touched(two, mode, capsys):
    big, tiny, out = two
    before = _listing(out)
    _refused(["sweep", str(tiny.source), "--out", str(out), "--quiet", *mode], capsys, "--out")
    assert _listing(out) == before
    assert not (out / "quarantine").exists()
    # ... and the folder's own study still finds every row valid.
    assert ChunkStore(out, big).scan(quarantine=False).n_done == big.n_rows


def test_tune_into_a_sweep_folder_refused_untouched(two, tmp_path, capsys):
    _, _, out = two
    tune = write_study(tmp_path / "t", "t", tune=TUNE)
    before = _listing(out)
    argv = ["tune", str(tune), "--out", str(out), *NO_SCHEDULER]
    _refused(argv, capsys, "sweep")
    assert _listing(out) == before


def test_report_only_of_a_folder_without_results_writes_nothing(tmp_path, capsys):
    spec = load_study(write_study(tmp_path / "src"))
    out = tmp_path / "none"
    _refused(["sweep", str(spec.source), "--out", str(out), "--report-only"], capsys, "sweep")
    assert not out.exists()


def test_reading_quarantines_nothing(two):
    big, _, out = two
    chunk = sorted((out / "chunks").glob("*.parquet"))[1]
    chunk.write_bytes(chunk.read_bytes()[:50])  # truncated
    tmp = out / "chunks" / ".rows-0000000000-0000000004.parquet.abc.tmp"
    tmp.write_bytes(b"a write in progress")
    before = _listing(out)
    store = ChunkStore(out, big)
    table = store.load(allow_partial=True)
    assert table.num_rows == big.n_rows - 4
    with pytest.raises(StoreError, match="missing"):
        store.load()
    assert _listing(out) == before  # nothing moved, the writer's temporary file kept


# --------------------------------------------------------------------------- 2. row meaning


def test_fingerprint_keeps_the_controllers_order(tmp_path, capsys):
    a = load_study(write_study(tmp_path / "a", controllers=("smc", "stismc")))
    b = load_study(write_study(tmp_path / "b", controllers=("stismc", "smc")))
    assert a.row_info(0)["controller"] != b.row_info(0)["controller"]
    assert a.fingerprint != b.fingerprint
    out = tmp_path / "D"
    filled(a, out)
    before = _listing(out)
    _refused(["sweep", str(b.source), "--out", str(out), "--no-report"], capsys, "another")
    assert _listing(out) == before


def test_chunk_whose_rows_mean_something_else_is_refused(tmp_path):
    spec = load_study(write_study(tmp_path / "src"))
    other = load_study(write_study(tmp_path / "src2", controllers=("stismc", "smc")))
    rpc = spec.rows_per_controller
    out = tmp_path / "D"
    with open_study_folder(spec, out) as store:
        good = store.write_chunk(0, 3, fake_result(3))
        # Valid Parquet, this study's fingerprint and rows, a matching checksum: but the
        # rows say they are another controller's (or another grid point's).
        infos = [other.row_info(r) for r in (3, 4, 5)]  # controller stismc, not smc
        wrong_c = store.write_chunk(3, 6, fake_result(3), infos=infos)
        infos = [spec.row_info(r) for r in (rpc + 3, rpc + 4, rpc + 5)]  # grid point 1
        for k, info in enumerate(infos):
            info["row"] = 6 + k
        wrong_g = store.write_chunk(6, 9, fake_result(3), infos=infos)
        read = store.scan(quarantine=False)
        assert read.n_done == 3 and {n for n, _ in read.bad} == {wrong_c.name, wrong_g.name}
        assert wrong_c.exists() and wrong_g.exists()  # reading moves nothing
        why = dict(read.bad)
        assert "controller 'stismc'" in why[wrong_c.name] and "'smc'" in why[wrong_c.name]
        assert "row 6 has grid 1, but the study says 0" in why[wrong_g.name]
        scan = store.scan()  # the writer quarantines them: their rows are computed again
    assert scan.chunks == ((0, 3),) and good.exists()
    assert not wrong_c.exists() and not wrong_g.exists()
    assert len(list((out / "quarantine").iterdir())) == 2


def test_row_identity_is_row_info(tmp_path):
    spec = load_study(write_study(tmp_path))
    ident = ChunkStore(tmp_path / "D", spec).row_identity(0, spec.n_rows)
    for r in range(spec.n_rows):
        info = spec.row_info(r)
        assert {k: v[r] for k, v in ident.items()} == {k: info[k] for k in ident}


# --------------------------------------------------------------------------- 3. one writer

HOLDER = """
import sys, time
from robosmc.outdir import folder_lock
with folder_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


def _hold(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_second_writer_refused_while_the_first_holds_the_lock(two, capsys):
    big, _, out = two
    before = _listing(out)
    proc = _hold(out)
    try:
        for mode in (["--report-only"], ["--export-sample", "1"], ["--no-report"]):
            argv = ["sweep", str(big.source), "--out", str(out), "--quiet", *mode]
            line = _refused(argv, capsys, "in use", f"pid {proc.pid}", "since")
            assert "-c" in line  # the holder's command
        with pytest.raises(OutputDirError, match=f"pid {proc.pid}"):
            with open_study_folder(big, out):
                pass
    finally:
        proc.kill()
        proc.wait()
    assert _listing(out) == {**before, LOCK: _listing(out)[LOCK]}
    # A killed holder's lock is free again: the OS released it.
    with folder_lock(out) as lock:
        assert lock.name == LOCK
    with open_study_folder(big, out) as store:
        assert store.scan().n_done == big.n_rows


def test_lock_released_on_error_and_refuses_other_processes(tmp_path):
    out = tmp_path / "D"
    out.mkdir()
    with pytest.raises(RuntimeError), folder_lock(out):
        raise RuntimeError
    with folder_lock(out):
        code = subprocess.run(
            [sys.executable, "-c", HOLDER.replace("time.sleep(120)", "pass"), str(out)],
            capture_output=True,
            text=True,
        )
    assert code.returncode != 0 and "in use" in code.stderr


SWEEP = """
import json, sys
from robosmc.studies.run import run_study
from robosmc.studies.spec import load_study

def made_up(delay):  # a task without a simulation (pickled by value: defined in __main__)
    def evaluate(task):
        import time
        import numpy as np
        time.sleep(delay if task.start else 0.0)  # rows 0-1 at once, then slowly
        B = task.stop - task.start
        return {"start": task.start, "stop": task.stop, "metrics": {"rms": np.ones((B, 2))},
                "status": np.zeros(B, dtype=int), "t_stop": np.full(B, np.nan),
                "reasons": [None] * B, "wall_s": 0.0, "host": "made-up"}
    return evaluate

res = run_study(load_study(sys.argv[1]), sys.argv[2], workers=1, chunk_size=2, progress=False,
                report=False, evaluate=made_up(float(sys.argv[3])),
                on_chunk=lambda rec: print("stored", flush=True))
print(json.dumps({"reused": res.rows_reused, "computed": res.rows_computed,
                  "bad": len(res.bad_chunks)}))
"""


def test_a_sweep_running_refuses_a_second_and_resumes_after_kill_9(tmp_path, capsys):
    pytest.importorskip("distributed")
    spec = load_study(write_study(tmp_path / "src", samples=2))  # 8 rows, chunks of 2
    out = tmp_path / "D"
    argv = [sys.executable, "-c", SWEEP, str(spec.source), str(out)]
    first = subprocess.Popen(  # its later chunks take 30 s each: it is killed long before
        [*argv, "30.0"], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert first.stdout.readline().strip() == "stored"  # it holds the lock, mid-study
        for mode in ([], ["--report-only"], ["--export-sample", "2"]):
            cmd = ["sweep", str(spec.source), "--out", str(out), "--quiet", *mode]
            _refused(cmd, capsys, "in use", f"pid {first.pid}")
    finally:
        os.killpg(first.pid, signal.SIGKILL)  # the driver and the workers it started
        first.wait()
    kept = sorted(p.name for p in (out / "chunks").glob("*.parquet"))
    assert kept
    again = subprocess.run([*argv, "0"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    res = json.loads(again.stdout.strip().splitlines()[-1])
    assert res == {"reused": 2 * len(kept), "computed": spec.n_rows - 2 * len(kept), "bad": 0}
    assert not (out / "quarantine").exists()


# --------------------------------------------------------------------------- 4. one job per folder


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A real ``robosmc run`` folder and its scenario file."""
    tmp = tmp_path_factory.mktemp("run")
    scenario = tmp / "scenario.toml"
    scenario.write_text("[sim]\nt_final = 0.05\n", encoding="utf-8")
    out = tmp / "R"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    return scenario, out


def test_run_folder_is_marked_and_rerun_allowed(run_folder):
    scenario, out = run_folder
    held = read_manifest(out)
    assert held["kind"] == "run" and held["identity"] == str(scenario.resolve())
    # A rerun of the same file is the same job (a refresh): allowed, before and at the end.
    assert check_before(out, input_job("run", scenario)) == out.resolve()
    with atomic_output_dir(out, input_job("run", scenario)) as stage:
        for name in held["files"]:  # a refresh writes the job's files again
            (stage / name).write_bytes((out / name).read_bytes())
        (stage / "report.md").write_text("refreshed", encoding="utf-8")
    assert (out / "report.md").read_text(encoding="utf-8") == "refreshed"
    assert read_manifest(out)["created"] == held["created"]


def test_other_jobs_refused_in_a_run_folder(run_folder, tmp_path, capsys):
    scenario, out = run_folder
    before = _listing(out)
    other = tmp_path / "other.toml"
    other.write_text(scenario.read_text(), encoding="utf-8")
    study = write_study(tmp_path / "src")
    cases = [
        (["run", str(other), "--out", str(out)], "another run"),
        (["run", str(out / "scenario.toml"), "--out", str(out)], "input"),
        (["sweep", str(study), "--out", str(out), "--no-report"], "robosmc run"),
        (["sweep", str(study), "--out", str(out), "--report-only"], "robosmc run"),
        (["paper", "--out", str(out), "--t-final", "0.05"], "robosmc run"),
    ]
    for argv, words in cases:
        _refused([*argv, "--quiet"], capsys, "--out", words)
    assert _listing(out) == before


def test_input_or_foreign_files_refused(tmp_path, capsys, monkeypatch):
    scenario = tmp_path / "scenario.toml"
    scenario.write_text("[sim]\nt_final = 0.05\n", encoding="utf-8")
    study = write_study(tmp_path / "src")
    monkeypatch.chdir(tmp_path)
    before = _listing(tmp_path)
    _refused(["run", "scenario.toml", "--out", ".", "--quiet"], capsys, "input")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    _refused(["run", "scenario.toml", "--out", "mine"], capsys, "not written by robosmc")
    _refused(["sweep", str(study), "--out", "mine"], capsys, "not written by robosmc")
    _refused(["sweep", str(study), "--out", str(study.parent)], capsys, "input")
    assert _listing(tmp_path) == {**before, "mine/notes.txt": _listing(mine)["notes.txt"]}
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_owner(empty, input_job("run", scenario)) == empty.resolve()


def test_sweep_folder_refuses_a_run_and_the_paper(two, tmp_path, capsys):
    _, _, out = two
    scenario = tmp_path / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.05\n", encoding="utf-8")
    before = _listing(out)
    _refused(["run", str(scenario), "--out", str(out)], capsys, "robosmc sweep")
    _refused(["paper", "--out", str(out), "--quiet"], capsys, "robosmc sweep")
    inside = out / "chunks" / "run"  # not the sweep's, but inside its folder
    _refused(["run", str(scenario), "--out", str(inside)], capsys, "lies inside", str(out))
    assert _listing(out) == before


def test_tune_folder_keeps_its_figures(tmp_path, capsys):
    tune_study = load_study(write_study(tmp_path / "src", "t", tune=TUNE))
    out = tmp_path / "T"
    with atomic_output_dir(out, study_job(tune_study, "tune")) as stage:
        (stage / "figures").mkdir()
        (stage / "figures" / "held_out.png").write_bytes(b"png")
    assert read_manifest(out)["kind"] == "tune"
    before = _listing(out)
    other = write_study(tmp_path / "src2", "t", tune=TUNE)
    _refused(["tune", str(other), "--out", str(out)], capsys, "another tune")
    _refused(["sweep", str(tune_study.source), "--out", str(out)], capsys, "robosmc tune")
    # A folder inside its figures/ (which the tune's refresh replaces whole): refused too.
    nested = out / "figures" / "run"
    _refused(["sweep", str(other), "--out", str(nested)], capsys, "lies inside")
    assert _listing(out) == before


def test_commit_rechecks_the_owner_under_the_lock(tmp_path):
    out = tmp_path / "O"
    mine = Job("run", "a", label="a")
    with pytest.raises(OutputDirError, match="robosmc sweep"):
        with atomic_output_dir(out, mine) as stage:
            (stage / "report.md").write_text("a's report")
            out.mkdir()  # meanwhile another job claimed the folder
            write_manifest(out, Job("sweep", "b", label="b"))
    assert sorted(p.name for p in out.iterdir()) == sorted([LOCK, MANIFEST])
    assert read_manifest(out)["kind"] == "sweep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["O"]  # no staging folder left


def test_input_hard_linked_into_the_folder_is_kept(tmp_path):
    src = tmp_path / "in.toml"
    src.write_text("input")
    out = tmp_path / "O"
    job = input_job("run", src)
    with atomic_output_dir(out, job) as stage:
        (stage / "report.md").write_text("1")
    os.link(src, out / "scenario.toml")
    with pytest.raises(OutputDirError, match="input"):
        with atomic_output_dir(out, job) as stage:
            (stage / "scenario.toml").write_text("overwritten")
    assert src.read_text() == "input"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["O", "in.toml"]


# --------------------------------------------------------------------------- 5. bad --out


def _bad_outs(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    broken = tmp_path / "broken"
    broken.symlink_to(tmp_path / "nowhere")
    linked_file = tmp_path / "linked_file"
    linked_file.symlink_to(a_file)
    (tmp_path / "loop_a").symlink_to(tmp_path / "loop_b")
    (tmp_path / "loop_b").symlink_to(tmp_path / "loop_a")
    return {
        "existing file": a_file,
        "below a file": a_file / "sub" / "out",
        "link to a file": linked_file,
        "broken link": broken,
        "proc": Path("/proc/robosmc-out"),
        "sys": Path("/sys/robosmc-out"),
        "dev": Path("/dev/robosmc-out"),
        "name too long": tmp_path / ("x" * 300),
        "a loop of links": tmp_path / "loop_a" / "out",
    }


@pytest.mark.parametrize("command", ["run", "sweep", "tune", "paper", "report-only"])
def test_bad_out_refused_before_running_no_staging_left(tmp_path, command, capsys):
    inputs = tmp_path / "inputs"
    study = write_study(inputs, "t", tune=TUNE)
    scenario = inputs / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.05\n", encoding="utf-8")
    argv = {
        "run": ["run", str(scenario)],
        "sweep": ["sweep", str(study), *NO_SCHEDULER],
        "report-only": ["sweep", str(study), "--report-only"],
        "tune": ["tune", str(study), *NO_SCHEDULER],
        "paper": ["paper", "--t-final", "0.05"],
    }[command]
    outs = _bad_outs(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    for what, out in outs.items():
        _refused([*argv, "--out", str(out), "--quiet"], capsys, "--out", str(out))
        assert sorted(p.name for p in tmp_path.iterdir()) == before, what
    assert (tmp_path / "a_file").read_text() == "x"


def test_check_path_accepts_folders_and_new_paths(tmp_path):
    assert check_path(tmp_path) == tmp_path.resolve()
    assert check_path(tmp_path / "new" / "deeper") == (tmp_path / "new" / "deeper").resolve()
    assert not (tmp_path / "new").exists()


def test_unwritable_parent_refused(tmp_path, monkeypatch):
    import robosmc.outdir

    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    # The permission as the OS reports it (root may write anywhere, so ask os.access).
    real_access = os.access
    monkeypatch.setattr(
        robosmc.outdir.os,
        "access",
        lambda path, mode: False if Path(path) == ro else real_access(path, mode),
    )
    with pytest.raises(OutputDirError, match="not writable"):
        check_path(ro / "out")
    with pytest.raises(OutputDirError, match="not writable"):
        check_path(ro)


def test_a_killed_writer_leaves_the_folder_free(tmp_path):
    out = tmp_path / "D"
    out.mkdir()
    proc = _hold(out)
    with pytest.raises(OutputDirError, match="in use"):
        with folder_lock(out):
            pass
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with folder_lock(out, wait_s=5.0):
        pass

"""Nothing lost, second round: links, odd folder contents, every output path, leftovers.

Each class of case ends cleanly: nothing outside ``--out`` touched, inputs intact, stale
or foreign results never presented as new, a bad input one line naming the field with
exit 2 and nothing written, no hang, no traceback. Most cases need no simulation (study
folders hold made-up results through the store's own writer; a run folder is staged by
hand); the few real runs use the plain-Python engine on a 0.01 s horizon.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from _dask import NO_SCHEDULER
from _studies import TUNE, fake_result, filled, write_study
from robosmc._io import atomic_output_dir, atomic_write_text
from robosmc.cli import main
from robosmc.errors import ConfigError
from robosmc.limits import WORKER_TIMEOUT_ENV
from robosmc.outdir import (
    LOCK,
    MANIFEST,
    STAGE_MARK,
    Job,
    OutputDirError,
    check_before,
    check_output_file,
    claim,
    folder_lock,
    input_job,
    read_manifest,
    stage_dir,
    write_file,
)
from robosmc.studies.spec import load_study
from robosmc.studies.store import ChunkStore, open_study_folder

# Two samples: a study of eight rows, two chunks of four.
_study = functools.partial(write_study, samples=2)


def _tree(folder: Path) -> dict[str, object]:
    """Every entry below ``folder`` (links not followed): bytes of files, kind of others."""
    if not folder.exists():
        return {}
    out: dict[str, object] = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            st = os.lstat(p)
            key = str(p.relative_to(folder))
            if stat.S_ISREG(st.st_mode):
                out[key] = p.read_bytes()
            elif stat.S_ISLNK(st.st_mode):
                out[key] = ("link", os.readlink(p))
            else:
                out[key] = ("dir" if stat.S_ISDIR(st.st_mode) else "other",)
    return out


def _refused(argv: list[str], capsys, *words: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def sweep(tmp_path):
    """A filled study folder D, its study file outside it."""
    spec = load_study(_study(tmp_path / "src"))
    out = tmp_path / "D"
    filled(spec, out)
    return spec, out


@pytest.fixture
def run_dir(tmp_path):
    """A run folder R staged by hand (no simulation) for the scenario file sc.toml."""
    scenario = tmp_path / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.01\n", encoding="utf-8")
    out = tmp_path / "R"
    with atomic_output_dir(out, input_job("run", scenario)) as stage:
        (stage / "report.md").write_text("report", encoding="utf-8")
        (stage / "metrics.json").write_text("{}", encoding="utf-8")
    return scenario, out


@pytest.fixture
def no_simulation(monkeypatch):
    """Any simulation fails the test: what is refused is refused before any run."""

    def boom(*args, **kwargs):
        raise AssertionError("a simulation ran before the refusal")

    import robosmc.experiments.single as single

    monkeypatch.setattr(single, "simulate", boom)


@pytest.fixture
def python_engine(monkeypatch):
    """``robosmc run`` on the plain-Python engine (no kernel to compile)."""
    import robosmc.experiments.single as single
    from robosmc.sim.simulate import simulate

    monkeypatch.setattr(single, "simulate", functools.partial(simulate, backend="python"))


# --------------------------------------------------------------------------- 1. links, locks


def _plant_lock(out: Path, kind: str, elsewhere: Path) -> None:
    lock = out / LOCK
    if lock.is_dir() and not lock.is_symlink():
        lock.rmdir()
    elif lock.exists() or lock.is_symlink():
        lock.unlink()
    if kind == "link to a file":
        lock.symlink_to(elsewhere)
    elif kind == "broken link":
        lock.symlink_to(elsewhere.parent / "nowhere")
    elif kind == "hard link":
        os.link(elsewhere, lock)
    elif kind == "folder":
        lock.mkdir()
    elif kind == "fifo":
        os.mkfifo(lock)
    elif kind == "foreign file":
        lock.write_text("my notes, not a lock\n")


LOCK_KINDS = ["link to a file", "broken link", "hard link", "folder", "fifo", "foreign file"]


@pytest.mark.parametrize("kind", LOCK_KINDS)
def test_a_lock_that_is_not_robosmcs_is_refused_and_nothing_truncated(
    sweep, run_dir, tmp_path, kind, capsys, no_simulation
):
    spec, out = sweep
    scenario, rdir = run_dir
    elsewhere = tmp_path / "precious.txt"
    elsewhere.write_text("precious content")
    for folder, argv in [
        (out, ["sweep", str(spec.source), "--out", str(out), "--report-only"]),
        (out, ["sweep", str(spec.source), "--out", str(out), "--export-sample", "1"]),
        (out, ["sweep", str(spec.source), "--out", str(out), *NO_SCHEDULER]),
        (rdir, ["run", str(scenario), "--out", str(rdir)]),
    ]:
        _plant_lock(folder, kind, elsewhere)
        before = _tree(folder)
        _refused([*argv, "--quiet"], capsys, "--out", LOCK)
        assert _tree(folder) == before
        assert elsewhere.read_text() == "precious content"
    with pytest.raises(OutputDirError, match="lock"):
        with folder_lock(out):
            pass
    assert elsewhere.read_text() == "precious content"
    with pytest.raises(OutputDirError, match="lock"):
        with open_study_folder(spec, out):
            pass


def test_a_manifest_link_is_refused(sweep, tmp_path, capsys):
    spec, out = sweep
    real = tmp_path / "elsewhere.json"
    (out / MANIFEST).rename(real)
    (out / MANIFEST).symlink_to(real)
    before = _tree(out)
    _refused(["sweep", str(spec.source), "--out", str(out), "--report-only"], capsys, MANIFEST)
    assert _tree(out) == before


def test_results_replace_links_rather_than_write_through_them(run_dir, tmp_path):
    scenario, out = run_dir
    elsewhere = tmp_path / "precious.txt"
    elsewhere.write_text("precious content")
    (out / "report.md").unlink()
    (out / "report.md").symlink_to(elsewhere)
    with atomic_output_dir(out, input_job("run", scenario)) as stage:
        (stage / "report.md").write_text("new report")
    assert elsewhere.read_text() == "precious content"
    assert not (out / "report.md").is_symlink()
    assert (out / "report.md").read_text() == "new report"
    # atomic_write_text (the summary's, the hardware report's) and a sweep's files alike
    link = tmp_path / "summary.csv"
    link.symlink_to(elsewhere)
    atomic_write_text(link, "a,b\n")
    assert elsewhere.read_text() == "precious content" and not link.is_symlink()


def test_a_staged_folder_replaces_a_link_or_a_file_of_its_name(run_dir, tmp_path):
    scenario, out = run_dir
    job = input_job("run", scenario)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "mine.png").write_text("mine")
    with atomic_output_dir(out, job) as stage:
        (stage / "figures").mkdir()
        (stage / "figures" / "a.png").write_text("a")
    for planted in ("link", "file"):
        shutil.rmtree(out / "figures")
        if planted == "link":
            (out / "figures").symlink_to(elsewhere)
        else:
            (out / "figures").write_text("x")
        with atomic_output_dir(out, job) as stage:
            (stage / "figures").mkdir()
            (stage / "figures" / "b.png").write_text("b")
        assert sorted(p.name for p in (out / "figures").iterdir()) == ["b.png"]
        assert not (out / "figures").is_symlink()
        assert sorted(p.name for p in elsewhere.iterdir()) == ["mine.png"]


def test_a_claim_refused_under_the_lock_leaves_no_folder(tmp_path):
    out = tmp_path / "new"

    def refuse():
        raise OutputDirError("another writer came first")

    with pytest.raises(OutputDirError, match="first"):
        with claim(out, Job("sweep", "x"), verify=refuse):
            pass
    assert not out.exists()


# --------------------------------------------------------------------------- 12, 9. odd contents


def _odd(out: Path, tmp_path: Path, case: str) -> None:
    other = tmp_path / "other_dir"
    other.mkdir(exist_ok=True)
    if case == "chunks is a file":
        (out / "chunks").rename(tmp_path / "chunks_moved")
        (out / "chunks").write_text("x")
    elif case == "chunks is a link":
        (out / "chunks").rename(other / "chunks")
        (out / "chunks").symlink_to(other / "chunks")
    elif case == "quarantine is a file":
        (out / "quarantine").write_text("x")
    elif case == "figures is a file":
        (out / "figures").write_text("x")
    elif case == "summary.csv is a folder":
        (out / "summary.csv").mkdir()
    elif case == "report.md is a link":
        (out / "report.md").symlink_to(tmp_path / "precious.txt")
    elif case == "samples is a file":
        (out / "samples").write_text("x")
    elif case == "study.json is a folder":
        (out / "study.json").rename(tmp_path / "study_moved.json")
        (out / "study.json").mkdir()


ODD = [
    "chunks is a file",
    "chunks is a link",
    "quarantine is a file",
    "figures is a file",
    "summary.csv is a folder",
    "report.md is a link",
    "samples is a file",
    "study.json is a folder",
]


@pytest.mark.parametrize("case", ODD)
@pytest.mark.parametrize("mode", [NO_SCHEDULER, ["--report-only"], ["--export-sample", "0"]])
def test_odd_study_folder_contents_refused_before_any_work(sweep, tmp_path, case, mode, capsys):
    spec, out = sweep
    (tmp_path / "precious.txt").write_text("precious content")
    _odd(out, tmp_path, case)
    before, around = _tree(out), _tree(tmp_path / "other_dir")
    _refused(["sweep", str(spec.source), "--out", str(out), "--quiet", *mode], capsys, "--out")
    assert _tree(out) == before and _tree(tmp_path / "other_dir") == around
    assert (tmp_path / "precious.txt").read_text() == "precious content"


class _Alarm:
    """Fail instead of hanging: SIGALRM after ``seconds`` raises in the main thread."""

    def __init__(self, seconds: int):
        self.seconds = seconds

    def __enter__(self):
        def ring(signum, frame):
            raise TimeoutError("hung")

        self.saved = signal.signal(signal.SIGALRM, ring)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.saved)


@pytest.mark.parametrize("kind", ["fifo", "folder", "link to a chunk", "broken link"])
def test_odd_chunk_entries_are_not_read_and_their_rows_recomputed(sweep, tmp_path, kind):
    spec, out = sweep
    chunks = out / "chunks"
    victim = sorted(chunks.glob("*.parquet"))[0]
    keep = tmp_path / "kept.parquet"
    victim.rename(keep)
    if kind == "fifo":
        os.mkfifo(victim)
    elif kind == "folder":
        victim.mkdir()
    elif kind == "link to a chunk":
        victim.symlink_to(keep)
    else:
        victim.symlink_to(tmp_path / "nowhere")
    store = ChunkStore(out, spec)
    with _Alarm(20):
        read = store.scan(quarantine=False)  # a reader moves nothing, blocks on nothing
        assert read.n_done == spec.n_rows - 4
        assert [name for name, _ in read.bad] == [victim.name]
        assert "not a regular file" in read.bad[0][1]
        table = store.load(allow_partial=True)
        assert table.num_rows == spec.n_rows - 4
        with open_study_folder(spec, out) as writer:  # the writer quarantines it
            scan = writer.scan()
            assert scan.n_done == spec.n_rows - 4
            writer.write_chunk(0, 4, fake_result(4))
    assert store.scan(quarantine=False).n_done == spec.n_rows
    assert len(list((out / "quarantine").iterdir())) == 1
    assert keep.is_file()  # what a link pointed at is left alone


def test_export_over_a_folder_is_refused_before_writing(sweep, capsys):
    spec, out = sweep
    (out / "samples").mkdir()
    (out / "samples" / "3.toml").mkdir()
    before = _tree(out)
    argv = ["sweep", str(spec.source), "--out", str(out), "--export-sample", "1", "3"]
    _refused(argv, capsys, "--out", "3.toml")
    assert _tree(out) == before  # not even 1.toml


# --------------------------------------------------------------------------- 2. --rerun FILE


def _rerun_cases(tmp_path: Path, scenario: Path, other_job: Path) -> dict[str, Path]:
    folder = tmp_path / "a_folder"
    folder.mkdir()
    fifo = tmp_path / "a_fifo"
    os.mkfifo(fifo)
    hard = tmp_path / "hard.rrd"
    os.link(scenario, hard)
    link = tmp_path / "link.rrd"
    link.symlink_to(tmp_path / "precious.txt")
    notes = tmp_path / "notes.rrd"
    notes.write_text("my notes")
    return {
        "the input": scenario,
        "the input by a hard link": hard,
        "another job's result": other_job / "metrics.json",
        "inside another job's folder": other_job / "x.rrd",
        "under /proc": Path("/proc/self/robosmc.rrd"),
        "/dev/full": Path("/dev/full"),
        "a folder": folder,
        "a missing folder": tmp_path / "missing" / "x.rrd",
        "below a file": tmp_path / "precious.txt" / "x.rrd",
        "a fifo": fifo,
        "a link": link,
        "a file not a recording": notes,
        "one of the run's own names": tmp_path / "O" / "metrics.json",
        "deeper in the run's folder": tmp_path / "O" / "sub" / "x.rrd",
        "its lock": tmp_path / "O" / LOCK,
    }


def test_rerun_paths_are_checked_before_any_run(tmp_path, run_dir, capsys, no_simulation):
    pytest.importorskip("rerun")
    scenario, other_job = run_dir
    (tmp_path / "precious.txt").write_text("precious content")
    cases = _rerun_cases(tmp_path, scenario, other_job)
    before = _tree(tmp_path)
    for what, path in cases.items():
        argv = ["run", str(scenario), "--out", str(tmp_path / "O"), "--rerun", str(path)]
        _refused([*argv, "--quiet"], capsys, "--rerun")
        assert _tree(tmp_path) == before, what


def test_check_output_file_accepts_new_files_and_recordings(tmp_path):
    (tmp_path / "old.rrd").write_bytes(b"RRF2\x00rest")
    for name in ("new.rrd", "old.rrd"):
        path = check_output_file(tmp_path / name, "--rerun", magic=b"RRF")
        assert path == (tmp_path / name).resolve()
    own = tmp_path / "O"
    assert check_output_file(own / "run.rrd", "--rerun", out=own) == own.resolve() / "run.rrd"
    with pytest.raises(ConfigError, match="--rerun"):
        check_output_file(own / "metrics.json", "--rerun", out=own, taken=("metrics.json",))


@pytest.mark.slow
def test_rerun_recording_beside_or_inside_the_run_folder(tmp_path, python_engine, capsys):
    pytest.importorskip("rerun")
    scenario = tmp_path / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.01\n", encoding="utf-8")
    out = tmp_path / "O"
    inside = out / "run.rrd"
    assert main(["run", str(scenario), "--out", str(out), "--rerun", str(inside), "--quiet"]) == 0
    assert inside.read_bytes()[:3] == b"RRF"
    assert "run.rrd" in read_manifest(out)["files"]
    beside = tmp_path / "rec.rrd"
    beside.write_bytes(b"RRF2 an older recording")
    assert main(["run", str(scenario), "--out", str(out), "--rerun", str(beside), "--quiet"]) == 0
    assert beside.read_bytes()[:3] == b"RRF" and len(beside.read_bytes()) > 30
    assert not inside.exists()  # the latest run wrote no recording into its folder
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []
    capsys.readouterr()


# --------------------------------------------------------------------------- 4. stale files


def test_a_refresh_removes_what_the_previous_job_wrote_and_this_one_did_not(run_dir):
    scenario, out = run_dir
    job = input_job("run", scenario)
    with atomic_output_dir(out, job) as stage:
        for name in ("report.md", "estimate.png", "animation.gif"):
            (stage / name).write_text(name)
        (stage / "figures").mkdir()
        (stage / "figures" / "a.png").write_text("a")
    assert set(read_manifest(out)["files"]) == {
        "report.md",
        "estimate.png",
        "animation.gif",
        "figures",
    }
    with atomic_output_dir(out, job) as stage:
        (stage / "report.md").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == sorted([LOCK, MANIFEST, "report.md"])
    assert read_manifest(out)["files"] == ["report.md"]


def test_a_file_robosmc_did_not_write_is_refused_and_kept(run_dir, capsys, no_simulation):
    scenario, out = run_dir
    (out / "notes.txt").write_text("mine")
    before = _tree(out)
    _refused(["run", str(scenario), "--out", str(out), "--quiet"], capsys, "notes.txt")
    assert _tree(out) == before


def test_a_folder_of_an_older_manifest_is_refreshed_whole(run_dir):
    scenario, out = run_dir
    held = read_manifest(out)
    del held["files"]  # as written before manifests listed their files
    (out / MANIFEST).write_text(json.dumps(held))
    (out / "estimate.png").write_text("stale")
    with atomic_output_dir(out, input_job("run", scenario)) as stage:
        (stage / "report.md").write_text("new")
    assert not (out / "estimate.png").exists() and not (out / "metrics.json").exists()


def test_a_figures_folder_holds_only_the_latest_figures(tmp_path):
    out = tmp_path / "figures"
    with atomic_output_dir(out, prune=True) as stage:
        (stage / "grid.png").write_text("1")
        (stage / "worst_case.png").write_text("1")
    with atomic_output_dir(out, prune=True) as stage:
        (stage / "grid.png").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["grid.png"]


@pytest.mark.slow
def test_run_after_changing_the_law_keeps_no_stale_figure(tmp_path, python_engine, capsys):
    scenario = tmp_path / "sc.toml"
    out = tmp_path / "O"
    scenario.write_text('[sim]\nt_final = 0.01\n[controller]\nname = "stismc"\n')
    argv = ["run", str(scenario), "--out", str(out), "--quiet"]
    assert main([*argv, "--animate", "--animate-frames", "2"]) == 0
    assert (out / "estimate.png").is_file() and (out / "animation.gif").is_file()
    scenario.write_text('[sim]\nt_final = 0.01\n[controller]\nname = "smc"\n')
    assert main(argv) == 0
    report = (out / "report.md").read_text()
    names = {p.name for p in out.iterdir()} - {LOCK, MANIFEST}
    assert "estimate.png" not in names and "animation.gif" not in names
    for name in names - {"report.md", "metrics.json", "metrics.csv", "scenario.toml"}:
        assert f"]({name})" in report  # every figure left is the latest report's
    capsys.readouterr()


# --------------------------------------------------------------------------- 5. other inputs


def test_a_study_base_inside_the_output_folder_is_refused(tmp_path, capsys):
    ta = tmp_path / "TA"
    ta.mkdir()
    base = ta / "tuned.toml"
    base.write_text("[sim]\nt_final = 0.05\n")
    study = _study(tmp_path / "src", "t", base='base = "../TA/tuned.toml"', tune=TUNE)
    _refused(["tune", str(study), "--out", str(ta), *NO_SCHEDULER], capsys, "input", "tuned.toml")
    plain = _study(tmp_path / "src", "p", base='base = "../TA/tuned.toml"')
    before = _tree(tmp_path)
    _refused(["sweep", str(plain), "--out", str(ta), *NO_SCHEDULER], capsys, "input")
    assert _tree(tmp_path) == before


def test_a_urdf_inside_the_run_folder_is_refused(tmp_path, capsys, no_simulation):
    from robosmc.robots.pinocchio_robot import two_link_urdf_path

    out = tmp_path / "R"
    out.mkdir()
    urdf = out / "arm.urdf"
    urdf.write_bytes(Path(two_link_urdf_path()).read_bytes())
    scenario = tmp_path / "sc.toml"
    scenario.write_text('[sim]\nt_final = 0.01\n[robot]\nkind = "urdf"\nurdf = "R/arm.urdf"\n')
    before = _tree(tmp_path)
    _refused(["run", str(scenario), "--out", str(out), "--quiet"], capsys, "input", "arm.urdf")
    assert _tree(tmp_path) == before


def test_the_hardware_study_file_inside_its_folder_is_refused(tmp_path, capsys):
    from robosmc.experiments.hardware import study_path

    hw = tmp_path / "hw"
    hw.mkdir()
    study = hw / "study.toml"
    study.write_bytes(study_path().read_bytes())
    before = _tree(tmp_path)
    argv = ["hardware", "--study", str(study), "--out", str(hw), "--quiet", "--workers", "1"]
    _refused(argv, capsys, "--out", "input", "study.toml")
    assert _tree(tmp_path) == before


# --------------------------------------------------------------------------- 6. leftovers

STAGER = """
import sys, time
from robosmc.outdir import stage_dir
stage, mark = stage_dir(sys.argv[1])
(stage / "report.md").write_text("half")
print(stage, flush=True)
time.sleep(120)
"""


def _stager(out: Path) -> tuple[subprocess.Popen, Path]:
    proc = subprocess.Popen(
        [sys.executable, "-c", STAGER, str(out)], stdout=subprocess.PIPE, text=True
    )
    return proc, Path(proc.stdout.readline().strip())


def test_a_killed_writers_staging_is_removed_and_a_live_ones_kept(run_dir):
    scenario, out = run_dir
    dead, dead_stage = _stager(out)
    dead.kill()
    dead.wait()
    live, live_stage = _stager(out)
    try:
        assert dead_stage.is_dir() and (dead_stage / STAGE_MARK).is_file()
        with atomic_output_dir(out, input_job("run", scenario)) as stage:
            (stage / "report.md").write_text("resumed")
        assert not dead_stage.exists()
        assert live_stage.is_dir()  # another process is filling it
    finally:
        live.kill()
        live.wait()
    assert (out / "report.md").read_text() == "resumed"
    assert STAGE_MARK not in [p.name for p in out.iterdir()]


def test_a_killed_hardware_report_resumes(tmp_path, capsys):
    from robosmc.experiments.hardware import check_out, hardware_job

    hw = tmp_path / "hw"
    with claim(hw, hardware_job()):
        pass
    proc, stage = _stager(hw / "figures")  # the report's figures, half written
    proc.kill()
    proc.wait()
    tmp = hw / ".report.md.abcd1234.robosmc-tmp"
    tmp.write_text("half")
    assert check_out(hw) == hw.resolve()  # the leftovers are robosmc's own: accepted
    with claim(hw, hardware_job()):  # and removed by the next writer
        pass
    assert not stage.exists() and not tmp.exists()
    (hw / "mine.txt").write_text("mine")
    with pytest.raises(ConfigError, match=r"mine\.txt"):
        check_out(hw)


# --------------------------------------------------------------------------- 16. refuse first


def test_hardware_refusals_write_nothing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "hw"
    argv = ["hardware", "--out", str(out), "--quiet", "--t-final", "0.01"]
    _refused([*argv, "--workers", "1000000"], capsys, "--workers")
    assert not out.exists()
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "abc")
    _refused([*argv, "--workers", "1"], capsys, WORKER_TIMEOUT_ENV)
    assert not out.exists()


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_bad_worker_timeout_is_refused_before_the_folder(tmp_path, command, capsys, monkeypatch):
    study = _study(tmp_path / "src", "t", tune=TUNE if command == "tune" else "")
    out = tmp_path / "D"
    monkeypatch.setenv(WORKER_TIMEOUT_ENV, "abc")
    _refused([command, str(study), "--out", str(out), "--quiet"], capsys, WORKER_TIMEOUT_ENV)
    assert not out.exists()
    spec = load_study(study)
    if command == "sweep":
        from robosmc.studies.run import run_study

        with pytest.raises(ConfigError, match=WORKER_TIMEOUT_ENV):
            run_study(spec, out, workers=1, progress=False)
        assert not out.exists()


# --------------------------------------------------------------------------- 17. folder rules


def test_nested_folders_where_the_outer_job_leaves_room(sweep, tmp_path, capsys):
    spec, mc = sweep
    scenario = tmp_path / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.01\n")
    # docs/studies.md: a run of an exported row inside the sweep's samples/
    (mc / "samples").mkdir()
    exported = mc / "samples" / "1234.toml"
    exported.write_text("[sim]\nt_final = 0.01\n")
    inside = mc / "samples" / "1234"
    assert check_before(inside, input_job("run", exported)) == inside.resolve()
    with atomic_output_dir(inside, input_job("run", exported)) as stage:
        (stage / "report.md").write_text("row 1234")
    assert read_manifest(inside)["kind"] == "run"
    with open_study_folder(spec, mc) as store:  # the sweep is unaffected
        assert store.scan().n_done == spec.n_rows
    # elsewhere in the sweep's folder, or another kind in samples/: refused
    _refused(["run", str(scenario), "--out", str(mc / "figures" / "r")], capsys, "lies inside")
    other = _study(tmp_path / "src2", "o")
    _refused(["sweep", str(other), "--out", str(mc / "samples" / "x")], capsys, "lies inside")


def test_a_hardware_folder_holds_its_sweeps_and_nothing_else(tmp_path, capsys, no_simulation):
    from robosmc.experiments.hardware import hardware_job

    hw = tmp_path / "hw"
    with claim(hw, hardware_job()):
        pass
    spec = load_study(_study(tmp_path / "src"))
    filled(spec, hw / "grid")  # a sweep folder of its own: accepted
    assert read_manifest(hw / "grid")["kind"] == "sweep"
    scenario = tmp_path / "sc.toml"
    scenario.write_text("[sim]\nt_final = 0.01\n")
    for where in (hw / "figures" / "run", hw / "grid" / "chunks" / "run", hw / "other"):
        _refused(["run", str(scenario), "--out", str(where), "--quiet"], capsys, "lies inside")
        assert not where.exists()


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_every_output_takes_the_umasks_mode(tmp_path, umask, sweep):
    spec, _ = sweep
    saved = os.umask(umask)
    try:
        want_file, want_dir = 0o666 & ~umask, 0o777 & ~umask
        atomic_write_text(tmp_path / "hardware.json", "{}")
        write_file(tmp_path / "manifest.json", "{}")
        with atomic_output_dir(tmp_path / "figures") as stage:  # moved whole: a new folder
            (stage / "rates.png").write_bytes(b"png")
        out = tmp_path / "D2"
        with open_study_folder(spec, out) as store:
            chunk = store.write_chunk(0, 4, fake_result(4))
        with atomic_output_dir(tmp_path / "R2", Job("run", "x")) as stage:
            (stage / "report.md").write_text("r")
        modes = {
            p: stat.S_IMODE(os.stat(p).st_mode)
            for p in (
                tmp_path / "hardware.json",
                tmp_path / "manifest.json",
                tmp_path / "figures" / "rates.png",
                chunk,
                out / "study.json",
                out / MANIFEST,
                tmp_path / "R2" / "report.md",
            )
        }
        assert modes == dict.fromkeys(modes, want_file)
        for folder in (tmp_path / "figures", out, out / "chunks", tmp_path / "R2"):
            assert stat.S_IMODE(os.stat(folder).st_mode) == want_dir, folder
    finally:
        os.umask(saved)


def test_a_stage_of_another_folder_is_never_taken_for_ours(tmp_path):
    a, b = tmp_path / "a", tmp_path / "a.tmp-x"  # b's stages start like a's
    stage, mark = stage_dir(b)
    mark.close()  # its process ended: a dead stage, but of b
    with atomic_output_dir(a) as new:
        (new / "f").write_text("1")
    assert stage.is_dir()

"""Studies on Dask: study files, seeds, the chunk store, and reliability on a real cluster.

The cluster tests run against a real ``LocalCluster`` on loopback (two single-threaded
worker processes) with short horizons, so the whole file takes well under a minute.
"""

from __future__ import annotations

import functools
import itertools
import json
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from robosmc.cli import main
from robosmc.errors import ConfigError
from robosmc.sim.simulate import simulate_batch
from robosmc.studies.spec import load_study, study_from_dict
from robosmc.studies.store import ChunkStore, StoreError, column_array

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

STUDY = """
[study]
name = "reliability"
controllers = ["smc", "stismc"]
seed = 42

[base]
sim.t_final = 0.05

[grid]
controller.k1 = [1.0, 2.1]
"robot.m2" = [1.5]                 # a 2 × 1 grid: the report draws heat maps

[random]
samples = 6
mass_scale = { low = 0.8, high = 1.25 }
"disturbance.amplitude_scale" = { low = 0.5, high = 2.0 }
"noise.q_std" = { low = 0.0, high = 1e-4 }
q0_offset = { std = 0.05 }
"""  # 2 controllers × 2 grid points × 6 samples = 24 rows


def _write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_study(_write(tmp_path_factory.mktemp("spec"), STUDY))


@pytest.fixture(scope="module")
def reference(spec):
    """Every row's metrics, computed directly on the batched engine in this process."""
    out = {}
    for c in spec.controllers:
        rows = [r for r in range(spec.n_rows) if spec.row_info(r)["controller"] == c]
        res = simulate_batch([spec.sample_scenario(r) for r in rows], threads=1)
        for i, r in enumerate(rows):
            out[r] = {m: v[i] for m, v in res.metrics.items()}
    return out


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
        silence_logs=50,
    ) as cl:
        yield cl


def _assert_matches(spec, out: Path, reference) -> None:
    table = ChunkStore(out, spec).load()
    rows = column_array(table, "row")
    assert np.array_equal(rows, np.arange(spec.n_rows))
    for k, r in enumerate(rows):
        for m, want in reference[int(r)].items():
            got = np.array([column_array(table, f"{m}_j{j + 1}")[k] for j in range(2)])
            assert np.array_equal(got, want, equal_nan=True), (r, m)


def _sweep(spec, out, cluster, **kw):
    from robosmc.studies.run import run_study

    kw.setdefault("report", False)
    kw.setdefault("progress", False)
    return run_study(spec, out, scheduler=cluster.scheduler_address, **kw)


# --------------------------------------------------------------------------- study files


def test_examples_load():
    for name in ("study_mc.toml", "study_grid.toml", "tune_stismc.toml"):
        spec = load_study(EXAMPLES / name)
        assert spec.n_rows > 0
    assert load_study(EXAMPLES / "tune_stismc.toml").tune is not None


def test_layout_and_seeds(spec):
    assert (spec.n_grid, spec.n_samples, spec.n_rows) == (2, 6, 24)
    assert spec.locate(13) == (1, 0, 1)
    children = np.random.SeedSequence(42).spawn(6)
    for r in range(6):
        assert np.array_equal(spec.sample_seed(r).generate_state(4), children[r].generate_state(4))
    # Sample r does not depend on how many samples the study has, nor on the grid point.
    bigger = spec.with_changes(samples=50)
    assert spec.draw(3) == bigger.draw(3)
    info_a, info_b = spec.row_info(3), spec.row_info(12 + 6 + 3)
    assert info_a["overrides"]["noise.seed"] == info_b["overrides"]["noise.seed"]
    assert info_a["overrides"]["controller.k1"] != info_b["overrides"]["controller.k1"]
    # mass_scale scales the true masses only.
    s = spec.sample_scenario(3)
    scale = info_a["factors"]["mass_scale"]
    assert s.robot.m1 == pytest.approx(0.5 * scale) and s.robot.m2 == pytest.approx(1.5 * scale)
    assert (s.robot.m1_nominal, s.robot.m2_nominal) == (0.4, 1.2)


@pytest.mark.parametrize(
    ("grid", "points"),
    [
        ({"sim.control_every": [1, 2], "controller.k1": [1.0, 2.0, 3.0]}, 3),
        ({"controller.k1": [1.0, 2.0, 3.0], "sim.control_every": [1, 2]}, 1),
        ({"robot.m2": [1.0, 2.0], "sim.control_every": [1, 2], "controller.k1": [1.0]}, 1),
        ({"controller.k1": [1.0, 2.0, 3.0], "robot.m2": [1.0, 2.0]}, 6),
    ],
)
def test_a_batch_takes_every_grid_point_that_shares_its_time_grid(grid, points):
    """A chunk holds the consecutive grid points (of one controller) that share every field
    a batch must share, and no more; the tasks take the controllers in turn."""
    from robosmc.studies.run import make_tasks

    data = {
        "study": {"seed": 1, "controllers": ["smc", "ntsmc", "stismc"]},
        "base": {"sim": {"t_final": 0.01}},
        "grid": grid,
        "random": {"samples": 2, "mass_scale": {"low": 0.8, "high": 1.2}},
    }
    spec = study_from_dict(data)
    groups = spec.groups()
    assert all(b - a == points * spec.n_samples for a, b in groups)
    assert groups[0][0] == 0 and groups[-1][1] == spec.n_rows
    assert all(a == b for (_, a), (b, _) in itertools.pairwise(groups))
    for a, b in groups:
        infos = [spec.row_info(r) for r in range(a, b)]
        assert len({i["controller"] for i in infos}) == 1
        assert len({i["overrides"].get("sim.control_every") for i in infos}) == 1
    tasks = make_tasks(spec, groups, chunk_size=10**6)
    assert [t.infos[0]["controller"] for t in tasks[:3]] == ["smc", "ntsmc", "stismc"]
    assert sorted((t.start, t.stop) for t in tasks) == groups


@pytest.mark.parametrize(
    ("patch", "field", "words"),
    [
        ({"grid": {"controller.kk1": [1.0]}}, "grid.controller.kk1", "controller.k1"),
        ({"grid": {"robt.m2": [1.0]}}, "grid.robt.m2", "robot.m2"),
        ({"grid": {"controller.k1": []}}, "grid.controller.k1", "empty grid"),
        (
            {"random": {"samples": 4, "mass_scale": {"low": 1.2, "high": 0.8}}},
            "mass_scale",
            "bad bounds",
        ),
        ({"random": {"samples": 4, "noise.q_std": {"std": -1.0}}}, "noise.q_std", ">= 0"),
        (
            {"random": {"samples": 4, "mass_scale": {"low": -1.0, "high": 0.5}}},
            "mass_scale",
            "robot.m",
        ),
        ({"random": {"mass_scale": {"low": 0.8, "high": 1.2}}}, "random.samples", ">= 1"),
        ({"random": {"samples": 2, "sim.dt": {"low": 1e-4, "high": 2e-4}}}, "sim.dt", "grid"),
        ({"study": {"controllers": ["stsmc"]}}, "study.controllers", "stismc"),
        (
            {"grid": {"controller.k2": [1.0]}, "study": {"controllers": ["ctc"]}},
            "grid.controller.k2",
            "unknown parameter path",
        ),
    ],
)
def test_bad_study_fails_early(patch, field, words):
    data = {"study": {"seed": 1}}
    for key, value in patch.items():
        data.setdefault(key, {}).update(value)
    with pytest.raises(ConfigError) as err:
        study_from_dict(data)
    assert field in str(err.value) and words in str(err.value)


def test_bad_study_cli_before_any_work(tmp_path, capsys):
    bad = _write(tmp_path, '[study]\nseed = 1\n[grid]\n"controller.kk1" = [1.0]\n')
    out = tmp_path / "out"
    # An unreachable scheduler: a validation error must come first, and nothing is written.
    code = main(["sweep", str(bad), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert code == 2
    assert "grid.controller.kk1" in err and "did you mean 'controller.k1'" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


# --------------------------------------------------------------------------- the store


def _fake_result(n_rows: int) -> dict:
    metrics = {"rms": np.arange(2.0 * n_rows).reshape(n_rows, 2)}
    return {
        "metrics": metrics,
        "status": np.zeros(n_rows, dtype=int),
        "t_stop": np.full(n_rows, np.nan),
        "reasons": [None] * n_rows,
    }


def test_store_detects_corruption(spec, tmp_path):
    store = ChunkStore(tmp_path / "s", spec)
    store.open()
    paths = [store.write_chunk(a, a + 4, _fake_result(4)) for a in (0, 4, 8, 12)]
    assert store.scan().n_done == 16
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 2])  # partial: cut in the middle
    flipped = bytearray(paths[2].read_bytes())
    flipped[len(flipped) // 3] ^= 0xFF  # one flipped byte inside the data
    paths[2].write_bytes(bytes(flipped))
    (store.chunk_dir / ".rows-x.parquet.abc.tmp").write_bytes(b"half a write")
    scan = store.scan()
    assert {name for name, _ in scan.bad} == {paths[1].name, paths[2].name}
    assert scan.n_done == 8 and not paths[1].exists()
    assert len(list(store.quarantine_dir.iterdir())) == 2
    assert not (store.chunk_dir / ".rows-x.parquet.abc.tmp").exists()
    assert scan.missing_ranges(spec.groups()) == [(4, 12), (16, 24)]


def test_store_refuses_another_study(spec, tmp_path):
    ChunkStore(tmp_path, spec).open()
    with pytest.raises(StoreError, match="another study"):
        ChunkStore(tmp_path, spec.with_changes(seed=43)).open()


# --------------------------------------------------------------------------- on a cluster


def test_sweep_identical_whatever_the_chunking(spec, reference, cluster, tmp_path):
    from robosmc.studies.run import run_study

    a = _sweep(spec, tmp_path / "a", cluster, chunk_size=5)
    assert (a.rows_computed, a.chunks_computed) == (24, 6)  # 5+5+2 per controller
    _assert_matches(spec, tmp_path / "a", reference)
    # Its own LocalCluster of one worker, chunks of 7, and the summary.
    b = run_study(spec, tmp_path / "b", workers=1, chunk_size=7, progress=False, report=True)
    _assert_matches(spec, tmp_path / "b", reference)
    assert b.report is not None and b.report.is_file()
    text = b.report.read_text(encoding="utf-8")
    assert "median" in text and "figures/distributions.png" in text
    for name in ("distributions", "grid", "sensitivity", "worst_case"):
        assert (tmp_path / "b" / "figures" / f"{name}.png").is_file()
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert all(w["agree"] for w in summary["worst"])  # the replayed worst cases
    table = ChunkStore(tmp_path / "b", spec).load()
    smc = column_array(table, "controller") == "smc"
    rms1 = column_array(table, "rms_j1")[smc]
    key = ("smc", "rms", 1)
    entry = next(
        e for e in summary["summary"] if (e["controller"], e["metric"], e["joint"]) == key
    )
    assert entry["median"] == np.median(rms1) and entry["worst"] == rms1.max()
    assert entry["p95"] == np.percentile(rms1, 95) and entry["n"] == 12


def test_rerun_one_sample_alone(spec, cluster, tmp_path):
    from robosmc.experiments.single import run_scenario_file

    out = tmp_path / "study"
    args = ["sweep", str(spec.source), "--out", str(out), "--quiet", "--no-report"]
    assert main([*args, "--scheduler", cluster.scheduler_address]) == 0
    row = 17
    assert main(["sweep", str(spec.source), "--out", str(out), "--export-sample", str(row)]) == 0
    rerun = run_scenario_file(out / "samples" / f"{row}.toml", tmp_path / "run", progress=False)
    table = ChunkStore(out, spec).load()
    for m, values in rerun["metrics"].items():
        stored = [column_array(table, f"{m}_j{j + 1}")[row] for j in range(2)]
        assert [None if np.isnan(x) else x for x in stored] == values, m


def test_interrupted_study_resumes(spec, reference, cluster, tmp_path):
    out = tmp_path / "study"

    def stop_after_two(record, seen=[]):  # noqa: B006
        seen.append(record)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _sweep(spec, out, cluster, chunk_size=3, on_chunk=stop_after_two)
    first = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("*.parquet")}
    assert len(first) == 2
    again = _sweep(spec, out, cluster, chunk_size=3)
    assert again.rows_reused == 3 * len(first)
    assert again.rows_computed == spec.n_rows - again.rows_reused
    for name, mtime in first.items():  # nothing that finished was computed again
        assert (out / "chunks" / name).stat().st_mtime_ns == mtime
    _assert_matches(spec, out, reference)
    done = _sweep(spec, out, cluster)  # a third run has nothing left to do
    assert done.rows_computed == 0 and done.rows_reused == spec.n_rows


def test_corrupt_chunk_recomputed(spec, reference, cluster, tmp_path):
    out = tmp_path / "study"
    _sweep(spec, out, cluster, chunk_size=4)
    files = sorted((out / "chunks").glob("*.parquet"))
    files[0].write_bytes(files[0].read_bytes()[:100])  # truncated
    files[3].write_bytes(b"PAR1 not really")  # garbage
    again = _sweep(spec, out, cluster, chunk_size=4)
    assert {n for n, _ in again.bad_chunks} == {files[0].name, files[3].name}
    assert again.rows_computed == 8 and again.rows_reused == spec.n_rows - 8
    _assert_matches(spec, out, reference)


def test_worker_killed_mid_study(spec, reference, cluster, tmp_path):
    out = tmp_path / "study"
    marker = tmp_path / "killed-once"
    crash = functools.partial(_crash_once(), str(marker))
    pids_before = set(_worker_pids(cluster))
    result = _sweep(spec, out, cluster, chunk_size=4, evaluate=crash)
    assert marker.exists()  # a worker process died in the middle of a task ...
    assert result.rows_computed == spec.n_rows  # ... and no result was lost
    _assert_matches(spec, out, reference)
    assert set(_worker_pids(cluster)) != pids_before  # the nanny restarted it


def test_task_given_up_by_scheduler_is_resubmitted(spec, reference, tmp_path):
    import dask
    from distributed import LocalCluster

    marker = tmp_path / "killed-once"
    crash = functools.partial(_crash_once(), str(marker))
    # A scheduler that gives up on a task at its first lost worker (KilledWorker).
    config = {"distributed.scheduler.allowed-failures": 0}
    options = {"host": "127.0.0.1", "dashboard_address": ":0", "silence_logs": 50}
    with dask.config.set(config), LocalCluster(n_workers=2, threads_per_worker=1, **options) as cl:
        result = _sweep(spec, tmp_path / "study", cl, chunk_size=4, evaluate=crash)
    assert marker.exists() and result.resubmitted >= 1
    _assert_matches(spec, tmp_path / "study", reference)


def _crash_once():
    """A task that kills its worker process the first time (pickled by value: a closure)."""

    def crash_once(marker, task):
        from robosmc.studies.run import run_chunk

        if task.start == 8 and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)
        return run_chunk(task)

    return crash_once


def _worker_pids(cluster):
    from distributed import Client

    with Client(cluster.scheduler_address) as client:
        client.wait_for_workers(2, timeout=60)
        return client.run(os.getpid).values()


def test_tune_improves_on_training_and_reports_held_out(cluster, tmp_path):
    pytest.importorskip("cmaes")
    from robosmc.studies.tune import run_tune

    path = _write(
        tmp_path,
        """
        [study]
        name = "tune-test"
        seed = 3
        [base]
        sim.t_final = 0.1
        noise.q_std = 1e-5              # the loop features of STUDY's runs: no new kernel
        [random]
        samples = 4
        mass_scale = { low = 0.8, high = 1.25 }
        [tune]
        controller = "smc"
        generations = 2
        population = 4
        held_out = 3
        [tune.gains]
        alpha = [1.0, 30.0]
        k2 = [0.5, 20.0]
        [tune.cost]
        tracking = 1.0
        effort = 1e-3
        """,
    )
    spec = load_study(path)
    res = run_tune(spec, tmp_path / "out", scheduler=cluster.scheduler_address, progress=False)
    assert res.train_cost[1] <= res.train_cost[0]
    assert res.evaluations == 4 + 2 * 4 * 4 + 2 * 3
    assert set(res.tuned) == {"alpha", "k2"}
    for name in ("report.md", "tune_log.csv", "held_out.csv", "tuned.toml", "tune.json"):
        assert (tmp_path / "out" / name).is_file()
    from robosmc.config import load_scenario

    sc = load_scenario(tmp_path / "out" / "tuned.toml")  # a valid scenario: robosmc run it
    assert sc.controller.gains.alpha == pytest.approx(res.tuned["alpha"])

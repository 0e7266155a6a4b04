"""Animations of a run: the kinematics they draw, the frames they keep, the files and reports."""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc.animate import (
    AnimationOptions,
    animate_run,
    frame_indices,
    mp4_available,
    record_rerun,
    report_lines,
    rerun_available,
    two_link_points,
    two_link_skeleton,
    urdf_skeleton,
)
from robosmc.cli import main
from robosmc.errors import ConfigError
from robosmc.experiments.paper import paper_toml_path
from robosmc.plots import label_of
from robosmc.robots.two_link import TwoLinkParams
from robosmc.sim.simulate import simulate

Image = pytest.importorskip("PIL.Image")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
T_SHORT = 0.2  # [s]
MAX_BYTES = 2_000_000  # small enough to embed in a report


def _copy_with(tmp_path, source, replacements: dict[str, str], name: str = "scenario.toml"):
    """A copy of a shipped scenario file with whole lines replaced (``key = …``)."""
    text = source.read_text(encoding="utf-8")
    for key, line in replacements.items():
        text, n = re.subn(rf"(?m)^{re.escape(key)} = .*$", line, text)
        assert n == 1, key
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def no_figures(monkeypatch):
    """Commands without their PNG figures (test_run_command's and test_paper_run's subject)."""
    import robosmc.plots

    monkeypatch.setattr(robosmc.plots, "plot_run", lambda results: {})
    monkeypatch.setattr(robosmc.plots, "paper_figures", lambda results: {})


@pytest.fixture(scope="module")
def short_run():
    sc = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": T_SHORT})
    return robosmc.simulate(sc)


# --------------------------------------------------------------------------- kinematics


def test_two_link_points_known_answers():
    p = TwoLinkParams()
    l1, l2 = p.l1, p.l2
    cases = {
        (0.0, 0.0): [(l1, 0.0), (l1 + l2, 0.0)],  # stretched out along x
        (math.pi / 2, 0.0): [(0.0, l1), (0.0, l1 + l2)],  # straight up
        (0.0, math.pi / 2): [(l1, 0.0), (l1, l2)],  # forearm up
        (0.0, math.pi): [(l1, 0.0), (l1 - l2, 0.0)],  # folded back
    }
    for q, (elbow, tip) in cases.items():
        pts = two_link_points(p, np.array(q))
        np.testing.assert_allclose(pts[0], 0.0, atol=1e-15)
        np.testing.assert_allclose(pts[1], elbow, atol=1e-12)
        np.testing.assert_allclose(pts[2], tip, atol=1e-12)


def test_two_link_points_keep_the_link_lengths():
    p = TwoLinkParams(l1=0.7, l2=1.3)
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (50, 2))
    pts = two_link_skeleton(p).positions(q)
    assert pts.shape == (50, 3, 2)
    np.testing.assert_allclose(np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1), p.l1)
    np.testing.assert_allclose(np.linalg.norm(pts[:, 2] - pts[:, 1], axis=1), p.l2)


@pytest.mark.parametrize("params", [TwoLinkParams(), TwoLinkParams(l1=0.7, l2=1.3)])
def test_two_link_points_equal_pinocchio_on_the_shipped_urdf(params):
    pytest.importorskip("pinocchio")
    from robosmc.robots.pinocchio_robot import paper_two_link

    sk = urdf_skeleton(paper_two_link(params))
    q = np.random.default_rng(1).uniform(-math.pi, math.pi, (20, 2))
    pts = sk.positions(q)  # world origin, joint 1, joint 2, tip (the point mass m2)
    assert pts.shape == (20, 4, 3) and sk.parents == (-1, 0, 1, 2) and sk.tip == 3
    planar = two_link_points(params, q)
    # The URDF's arm moves in the world's x-z plane (base y is world z, up).
    np.testing.assert_allclose(pts[:, 1:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(pts[:, 1:, [0, 2]], planar, atol=1e-12)


def test_urdf_skeleton_of_the_panda_ends_at_its_tool_frame():
    pin = pytest.importorskip("pinocchio")
    from robosmc.robots.pinocchio_robot import PANDA_FINGERS, PinocchioRobot

    robot = PinocchioRobot.from_example("panda", lock_joints=PANDA_FINGERS)
    sk = urdf_skeleton(robot)
    q = np.random.default_rng(2).uniform(-1.0, 1.0, (3, robot.n))
    pts = sk.positions(q)
    model = robot.model
    data = model.createData()
    tcp = model.getFrameId("panda_hand_tcp")
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[k])
        np.testing.assert_allclose(pts[k, sk.tip], data.oMf[tcp].translation, atol=1e-12)
        for i in range(1, model.njoints):  # every joint a vertex, joined to its parent
            np.testing.assert_allclose(pts[k, i], data.oMi[i].translation, atol=1e-12)
            assert sk.parents[i] == model.parents[i]


# --------------------------------------------------------------------------- frames


def test_frames_every_one_over_fps_seconds_when_they_fit():
    dt = 1e-4
    t = np.arange(2001) * dt  # 0.2 s
    idx = frame_indices(t, fps=50.0, max_frames=150)
    assert idx.tolist() == list(range(0, 2001, 200))  # one frame per 0.02 s, both ends


def test_frames_capped_and_evenly_spread():
    t = np.arange(200_001) * 1e-4  # the paper's 20 s
    idx = frame_indices(t, fps=10.0, max_frames=150)
    assert len(idx) == 150 and idx[0] == 0 and idx[-1] == 200_000
    steps = np.diff(t[idx])
    np.testing.assert_allclose(steps, 20.0 / 149, atol=1e-4)


def test_bad_options_name_their_field():
    cases = {
        "animate.fps": {"fps": 0.0},
        "animate.max_frames": {"max_frames": 1},
        "animate.format": {"format": "avi"},
        "animate.size": {"size": 0.1},
        "animate.dpi": {"dpi": 1000},
    }
    for field, kwargs in cases.items():
        with pytest.raises(ConfigError) as err:
            AnimationOptions(**kwargs)
        assert err.value.field == field
    with pytest.raises(ConfigError, match=r"animate\.fps"):
        AnimationOptions(fps=float("nan"))


@pytest.mark.skipif(mp4_available(), reason="ffmpeg is installed")
def test_mp4_without_ffmpeg_is_refused():
    with pytest.raises(ConfigError, match="ffmpeg"):
        AnimationOptions(format="mp4")


# --------------------------------------------------------------------------- files


def test_gif_has_the_frames_and_the_size_asked_for(short_run, tmp_path):
    opts = AnimationOptions(fps=25.0, max_frames=150, size=3.0, dpi=60)
    anim = animate_run(short_run, tmp_path / opts.filename, opts)
    n = math.floor(T_SHORT * opts.fps + 1e-9) + 1
    assert anim.n_frames == n and anim.laws == ("stismc",)
    assert anim.frame_step == pytest.approx(1.0 / opts.fps) and anim.speed == pytest.approx(1.0)
    with Image.open(anim.path) as im:
        assert im.format == "GIF" and im.n_frames == n
        assert im.size == (round(opts.size * opts.dpi),) * 2
        assert im.info["duration"] == round(1000 / opts.fps)
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=int)
        im.seek(n - 1)
        last = np.asarray(im.convert("RGB"), dtype=int)
    assert np.abs(first - last).sum() > 0  # the arm moves
    assert anim.path.stat().st_size < MAX_BYTES


def test_capped_gif_plays_faster_and_says_so(short_run, tmp_path):
    opts = AnimationOptions(fps=50.0, max_frames=4)
    anim = animate_run([short_run], tmp_path / opts.filename, opts)
    assert anim.n_frames == 4
    assert anim.speed == pytest.approx(T_SHORT / 3 * opts.fps)
    lines = report_lines(anim)
    assert lines[0] == f"![animation: ST-ISMC (proposed)]({opts.filename})"
    assert f"{anim.speed:.3g}× real time" in lines[2]


def test_runs_that_do_not_share_a_robot_are_refused(short_run, tmp_path):
    other = robosmc.simulate(short_run.scenario.replace(**{"robot.l1": 0.9}))
    with pytest.raises(ValueError, match="robot"):
        animate_run([short_run, other], tmp_path / "a.gif")
    assert not (tmp_path / "a.gif").exists()


# --------------------------------------------------------------------------- commands


def test_run_animate_writes_and_embeds_the_gif(tmp_path, no_figures):
    scenario = _copy_with(tmp_path, paper_toml_path(), {"t_final": f"t_final = {T_SHORT}"})
    out = tmp_path / "out"
    args = ["run", str(scenario), "--out", str(out), "--quiet", "--animate-fps", "20"]
    rrd = tmp_path / "run.rrd"
    if rerun_available():  # the same run also writes a Rerun recording
        args += ["--rerun", str(rrd)]
    assert main(args) == 0  # an --animate-* knob implies --animate
    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == math.floor(T_SHORT * 20 + 1e-9) + 1
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## Animation" in report and "(animation.gif)" in report
    assert rrd.is_file() == rerun_available()


def test_rerun_without_rerun_sdk_exits_2_before_running(tmp_path, capsys, monkeypatch):
    import robosmc.animate

    monkeypatch.setattr(robosmc.animate, "rerun_available", lambda: False)
    scenario = _copy_with(tmp_path, paper_toml_path(), {"t_final": f"t_final = {T_SHORT}"})
    out, rrd = tmp_path / "out", tmp_path / "run.rrd"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--rerun", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert "rerun:" in err and "pip install rerun-sdk" in err
    assert not out.exists() and not rrd.exists()


def _rerun_columns(path) -> dict[str, tuple[np.ndarray, list]]:
    """Entity path -> (times [s], values) of a recording, read back with Rerun's reader."""
    chunk = pytest.importorskip("rerun.chunk", reason="this rerun-sdk has no RrdReader")
    out = {}
    for c in chunk.RrdReader(path).stream():
        batch = c.to_record_batch()
        if "t" in batch.schema.names:
            t = np.asarray(batch.column("t").cast("int64")) * 1e-9
            out[c.entity_path] = (t, batch.column(batch.schema.names[-1]).to_pylist())
    return out


def test_rerun_recording_holds_the_signals_and_the_poses(short_run, tmp_path):
    pytest.importorskip("rerun")
    path = record_rerun(short_run, tmp_path / "run.rrd", fps=25.0, max_samples=50)
    columns = _rerun_columns(path)
    n = short_run.q.shape[1]
    for name in ("q", "tau", "d_hat"):
        for j in range(n):
            t, values = columns[f"/signals/stismc/{name}/joint{j + 1}"]
            assert 40 <= len(t) <= 50 and t[0] == 0.0 and t[-1] == pytest.approx(T_SHORT)
            k = np.rint(t / short_run.dt).astype(int)  # the samples recorded
            np.testing.assert_array_equal(np.ravel(values), getattr(short_run, name)[k, j])
    t, strips = columns["/robot/stismc/links"]
    assert len(t) == math.floor(T_SHORT * 25 + 1e-9) + 1
    k = np.rint(t / short_run.dt).astype(int)
    pts = two_link_points(TwoLinkParams(), short_run.q[k])  # the arm in the x-z plane
    for row, pose in zip(strips, pts, strict=True):
        (base, elbow), (elbow2, tip) = np.asarray(row[0]), np.asarray(row[1])
        assert base.tolist() == [0.0, 0.0, 0.0]
        np.testing.assert_allclose(elbow, elbow2)
        np.testing.assert_allclose(tip[[0, 2]], pose[2], atol=1e-6)  # float32 in the file
        assert tip[1] == 0.0


@pytest.mark.parametrize(
    ("flag", "field"),
    [("--animate-fps=0", "animate.fps"), ("--animate-frames=1", "animate.max_frames")],
)
def test_bad_knob_exits_2_before_running(tmp_path, capsys, flag, field):
    scenario = _copy_with(tmp_path, paper_toml_path(), {"t_final": f"t_final = {T_SHORT}"})
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", flag]) == 2
    err = capsys.readouterr().err
    assert field in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_run_animate_on_the_panda(tmp_path, monkeypatch, no_figures):
    pytest.importorskip("pinocchio")
    from robosmc.experiments import single
    from robosmc.robots.pinocchio_robot import MissingDependencyError, example_urdf_path

    try:
        example_urdf_path("panda")
    except MissingDependencyError as exc:
        pytest.skip(str(exc))
    # The readable loop (held equal to the compiled one by test_pinocchio): no compile here.
    monkeypatch.setattr(single, "simulate", functools.partial(simulate, backend="python"))
    scenario = _copy_with(tmp_path, EXAMPLES / "panda.toml", {"t_final": "t_final = 0.02"})
    out = tmp_path / "out"
    args = ["run", str(scenario), "--out", str(out), "--quiet", "--animate-fps", "50"]
    assert main(args) == 0
    with Image.open(out / "animation.gif") as im:
        assert im.format == "GIF" and im.n_frames == 2  # 0 and 0.02 s at 50 frames/s
    section = (out / "report.md").read_text(encoding="utf-8").split("## Animation", 1)[1]
    assert "(animation.gif)" in section
    for law in ("ctc", "smc", "ntsmc", "stismc"):  # every law of [compare], one arm each
        assert label_of(law) in section


def test_paper_animate_embeds_the_proposed_law(tmp_path, no_figures):
    out = tmp_path / "p"
    args = ["paper", "--out", str(out), "--t-final", "0.3", "--no-refine", "--quiet"]
    assert main([*args, "--animate"]) == 0
    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == 4  # 0, 0.1, 0.2, 0.3 s
    report = (out / "report.md").read_text(encoding="utf-8")
    section = report.split("## Animation", 1)[1]
    assert "(animation.gif)" in section and "ST-ISMC" in section

"""MuJoCo plants as first-class plants: the hardware stages, engine errors, joints by name,
and ``robosmc run --animate`` / ``--rerun`` on a MuJoCo scenario.

The stages are those of every other plant (:mod:`robosmc.sim.stages`), split at the
controller: with the external torque off (the one thing MuJoCo holds over a step that the
loop's RK4 does not), the shipped ``two_link.xml`` under MuJoCo's RK4 and the analytic arm
are the same plant to rounding, so every stage but friction must change the two runs alike.
"""

from __future__ import annotations

import ctypes
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc.cli import main
from robosmc.errors import ConfigError, SimulationDiverged
from robosmc.robots.build import build_robots
from robosmc.robots.mujoco_robot import mujoco_module, two_link_mjcf, two_link_mjcf_path
from robosmc.sim import mujoco_guard
from robosmc.sim.loop import STATUS_ENGINE
from robosmc.sim.mujoco_loop import (
    ReorderedNominal,
    match_nominal,
    mujoco_functions,
    mujoco_library,
    simulate_mujoco,
)

mujoco = mujoco_module()
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
Image = pytest.importorskip("PIL.Image")

# Every stage of the sensor and the actuator on (docs/hardware.md), the torque limit loose.
STAGES = {
    "noise.q_std": 1e-4,
    "noise.dq_std": 1e-3,
    "noise.seed": 5,
    "sensing.encoder_counts": 1 << 16,
    "sensing.delay": 1,
    "sensing.dq_estimator": "filtered",
    "actuation.delay": 1,
    "actuation.rate_limit": 2e4,
    "actuation.motor_tc": 0.005,
}


def _arm(**fields) -> robosmc.Scenario:
    """The paper's run, short, without the external torque, the stages ``fields`` on."""
    base = {"sim.t_final": 0.05, "sim.control_every": 2, "disturbance.amplitude_scale": 0.0}
    return robosmc.paper_scenario("stismc").replace(**{**base, **fields})


def _on_mujoco(s: robosmc.Scenario) -> robosmc.Scenario:
    return s.replace(**{"robot.kind": "mujoco", "robot.integrator": "RK4"})


# --------------------------------------------------------------------------- the stages


def test_the_stages_change_a_mujoco_run_as_they_change_the_analytic_arms():
    """With noise, encoder, delays, the dq estimator, the motor lag and the rate limit on,
    the MuJoCo plant of the paper's arm and the analytic arm agree to rounding, as they do
    without; and the stages do change the run (beyond that rounding a thousandfold)."""
    bare, hw = _arm(), _arm(**STAGES)
    runs = {}
    for name, s in (("bare", bare), ("hw", hw)):
        runs[name] = (robosmc.simulate(s), simulate_mujoco(_on_mujoco(s)))
    for name, (theirs, ours) in runs.items():
        assert ours.status == theirs.status == 0, name
        assert np.max(np.abs(ours.q - theirs.q)) <= 1e-9, name
        assert np.max(np.abs(ours.tau - theirs.tau)) <= 1e-6, name
        np.testing.assert_allclose(ours.loop_metrics["rms"], theirs.loop_metrics["rms"], 1e-6)
    effect = np.max(np.abs(runs["hw"][1].q - runs["bare"][1].q))
    assert effect > 1e3 * 1e-9


def test_friction_acts_on_a_mujoco_plant_as_on_the_analytic_arm():
    """Friction held over the sample (MuJoCo) against friction at each RK4 stage (the
    loop): a difference of first order in dt (halving dt at least halves it), a hundredth
    of what friction itself changes at dt = 1e-4."""
    fr = {"friction.viscous": 0.5, "friction.coulomb": 1.0}
    diffs = []
    for dt in (1e-4, 5e-5):
        with_friction = _arm(**fr, **{"sim.dt": dt})
        theirs = robosmc.simulate(with_friction)
        ours = simulate_mujoco(_on_mujoco(with_friction))
        assert ours.status == 0
        diffs.append(np.max(np.abs(ours.q - theirs.q)))
        # At t_0 both apply tau - tau_f(dq0): the disturbance d of the first sample agrees.
        np.testing.assert_allclose(ours.d[0], theirs.d[0], rtol=1e-9, atol=1e-9)
        if dt == 1e-4:
            without = simulate_mujoco(_on_mujoco(_arm(**{"sim.dt": dt})))
            effect = np.max(np.abs(ours.q - without.q))
    assert 0.0 < diffs[0] <= 1e-2 * effect, (diffs, effect)
    assert diffs[0] / diffs[1] > 1.8, diffs


def test_compiled_and_python_driven_loops_agree_with_every_stage():
    """Bit for bit, with the stages and friction on, for an mj_inverse nominal (an MJCF
    alone) and a Pinocchio one."""
    s = _on_mujoco(_arm(**STAGES, **{"friction.viscous": 0.2, "sim.t_final": 0.01}))
    for extra in ({}, {"robot.mjcf": str(two_link_mjcf_path())}):
        sc = s.replace(**extra)
        plant, nominal = build_robots(sc.robot)
        a, b = (simulate_mujoco(sc, plant, nominal, compiled=c) for c in (True, False))
        for field in ("q", "dq", "tau", "s", "d_hat", "d"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (extra, field)


# --------------------------------------------------------------------------- engine errors


def _walled_arm_xml(memory: str) -> str:
    """The paper's arm beside a wall to collide with, with ``memory`` for MuJoCo's stack."""
    xml = two_link_mjcf().replace("<compiler", f'<size memory="{memory}"/>\n  <compiler')
    wall = '    <geom name="wall" type="box" pos="0.64 0 0.81" size="0.005 0.2 0.1"/>\n'
    return xml.replace("  <worldbody>\n", "  <worldbody>\n" + wall)


def _fails(memory: int, q0, stage: str) -> bool:
    """Whether the walled arm with ``memory`` bytes fails to compile (``"compile"``), in
    ``mj_forward`` at ``q0`` (``"forward"``) or in the RK4 step after it (``"rk4"``)."""
    try:
        m = mujoco.MjModel.from_xml_string(_walled_arm_xml(str(memory)))
    except ValueError:
        return True
    if stage == "compile":
        return False
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    try:
        mujoco.mj_forward(m, d)
    except mujoco.FatalError:
        return True
    if stage == "forward":
        return False
    try:
        mujoco.mj_RungeKutta(m, d, 4)
    except mujoco.FatalError:
        return True
    return False


@functools.cache
def _least_memory(stage: str, q0: tuple[float, ...]) -> int:
    """The fewest bytes with which the walled arm gets past ``stage`` (bisected: more memory
    never fails where less passes). The sizes differ between MuJoCo releases."""
    low, high = 0, 1 << 22
    while high - low > 8:
        mid = (low + high) // 2
        low, high = (mid, high) if _fails(mid, q0, stage) else (low, mid)
    return high


def _memory_failing_in(stage: str, q0) -> int | None:
    """Bytes of memory with which the walled arm compiles and passes every stage before
    ``stage`` (``"forward"`` or ``"rk4"``) at ``q0``, then fails in ``stage``; None if this
    MuJoCo has no such size."""
    before = {"forward": "compile", "rk4": "forward"}[stage]
    memory = _least_memory(before, tuple(q0))
    ok = _fails(memory, q0, stage) and not _fails(memory, q0, before)
    return memory if ok else None


def _starved_arm(tmp_path, memory: int | None = None) -> robosmc.Scenario:
    """That arm with too little MuJoCo memory for collision detection at the initial state,
    so that mj_forward raises MuJoCo's engine error (mj_stackAlloc)."""
    q0 = robosmc.paper_scenario().initial.q0
    memory = _memory_failing_in("forward", q0) if memory is None else memory
    if memory is None:
        pytest.skip("no memory size with which this MuJoCo compiles and fails in mj_forward")
    path = tmp_path / "starved.xml"
    path.write_text(_walled_arm_xml(str(memory)), encoding="utf-8")
    return robosmc.paper_scenario("stismc").replace(
        **{"robot.kind": "mujoco", "robot.mjcf": str(path), "sim.t_final": 0.01}
    )


@pytest.mark.parametrize("compiled", [True, False])
def test_an_engine_error_in_the_step_keeps_the_sample_before(tmp_path, compiled):
    """MuJoCo fails in the integrator from t_0: the run stops at t_1, sample 0 recorded."""
    q0 = robosmc.paper_scenario().initial.q0
    memory = _memory_failing_in("rk4", q0)
    if memory is None:
        pytest.skip("no memory size with which this MuJoCo fails in RK4 alone")
    if compiled and mujoco_functions() is None:
        pytest.skip("no libmujoco of the bindings' version: no compiled loop")
    s = _starved_arm(tmp_path, memory).replace(**{"robot.integrator": "RK4"})
    res = simulate_mujoco(s, compiled=compiled)
    assert res.status == STATUS_ENGINE and res.t_stop == pytest.approx(s.sim.dt)
    assert res.q.shape == (1, 2) and np.array_equal(res.q[0], q0)
    assert "mj_stackAlloc" in res.divergence.reason


@pytest.mark.parametrize("compiled", [True, False])
def test_an_engine_error_is_a_divergence_with_mujocos_message(tmp_path, compiled):
    s = _starved_arm(tmp_path)
    if compiled and mujoco_functions() is None:
        pytest.skip("no libmujoco of the bindings' version: no compiled loop")
    res = simulate_mujoco(s, compiled=compiled)
    assert res.diverged and res.status == STATUS_ENGINE and res.t_stop == 0.0
    assert "MuJoCo: mj_stackAlloc: out of memory" in res.divergence.reason
    assert "\n" not in str(res.divergence)
    with pytest.raises(SimulationDiverged, match="mj_stackAlloc"):
        simulate_mujoco(s, compiled=compiled, on_divergence="raise")
    # The process goes on: MuJoCo's own handler is back, and a sound run runs.
    if compiled:
        guard = mujoco_guard.engine_guard(mujoco_library())
        slot = ctypes.c_void_p.in_dll(ctypes.CDLL(mujoco_library()), "mju_user_error")
        assert slot.value != guard.handler
    ok = simulate_mujoco(_on_mujoco(_arm(**{"sim.t_final": 0.005})), compiled=compiled)
    assert not ok.diverged


class _FailingNominal:
    """The nominal model, raising MuJoCo's engine error from its call ``fail_at`` on."""

    def __init__(self, robot, fail_at: int):
        self.n, self._robot, self._fail_at, self.calls = robot.n, robot, fail_at, 0

    def inverse_dynamics_into(self, q, dq, ddq, out):
        self.calls += 1
        if self.calls >= self._fail_at:
            raise mujoco.FatalError("mj_inverse: a nominal model's engine error")
        self._robot.inverse_dynamics_into(q, dq, ddq, out)


def test_a_nominal_models_engine_error_is_a_divergence_too():
    s = _on_mujoco(_arm(**{"sim.t_final": 0.01}))
    plant, nominal = build_robots(s.robot)
    runs = [simulate_mujoco(s, plant, _FailingNominal(nominal, 8), compiled=c) for c in (1, 0)]
    for res in runs:
        assert res.diverged and res.status == STATUS_ENGINE and res.t_stop > 0.0
        assert "MuJoCo: mj_inverse: a nominal model's engine error" in res.divergence.reason
    assert runs[0].t_stop == runs[1].t_stop and np.array_equal(runs[0].q, runs[1].q)


def test_robosmc_run_of_an_engine_error_exits_with_the_divergence(tmp_path, capsys):
    s = _starved_arm(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text(robosmc.config.dump_toml(s.to_dict()), encoding="utf-8")
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code != 0 and "mj_stackAlloc" in err and not out.exists()


def test_a_divergence_gives_the_warnings_mujoco_counted():
    """MuJoCo's warnings of the run (``mjData.warning``), in its words, after the reason."""
    from robosmc.sim.mujoco_loop import _stop_reason, mujoco_warnings

    plant = build_robots(_on_mujoco(_arm()).robot)[0]
    data = mujoco.MjData(plant.model)
    assert mujoco_warnings(data) == ""
    stat = data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
    stat.number, stat.lastinfo = 3, 1
    reason = _stop_reason(1, 1e3, "", data)
    assert reason.startswith("state became non-finite; MuJoCo warned: ")
    assert "QACC at DOF 1" in reason and "(3 times)" in reason


def test_compiled_runs_in_threads_give_the_serial_numbers():
    """The compiled loop's engine guard is one per process: runs from several threads
    take turns and give the numbers of the same runs one after another."""
    from concurrent.futures import ThreadPoolExecutor

    s = _on_mujoco(_arm(**{"sim.t_final": 0.005}))
    scenarios = [s.replace(**{"initial.q0": [1.0 + 0.1 * i, 1.5]}) for i in range(4)]
    serial = [simulate_mujoco(sc, compiled=True) for sc in scenarios]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda sc: simulate_mujoco(sc, compiled=True), scenarios))
    for a, b in zip(serial, threaded, strict=True):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)


# --------------------------------------------------------------------------- joints by name


class _Reversed:
    """The paper arm's nominal model with its joints named and stored in reverse order."""

    def __init__(self, robot):
        self.n, self._robot = robot.n, robot
        self.joint_names = tuple(reversed(robot.joint_names))

    def inverse_dynamics_into(self, q, dq, ddq, out):
        tau = np.empty(self.n)
        self._robot.inverse_dynamics_into(q[::-1].copy(), dq[::-1].copy(), ddq[::-1].copy(), tau)
        out[:] = tau[::-1]


class _Plain:
    """The same model in the plant's order, known by ``inverse_dynamics_into`` alone."""

    def __init__(self, robot):
        self.n, self._robot = robot.n, robot

    def inverse_dynamics_into(self, q, dq, ddq, out):
        self._robot.inverse_dynamics_into(q, dq, ddq, out)


def test_a_nominal_model_in_another_joint_order_is_mapped_by_name():
    s = _on_mujoco(_arm(**{"sim.t_final": 0.01}))
    plant, nominal = build_robots(s.robot)
    assert plant.joint_names == nominal.joint_names == ("joint1", "joint2")
    reversed_nominal = _Reversed(nominal)
    mapped = match_nominal(plant, reversed_nominal)
    assert isinstance(mapped, ReorderedNominal) and mapped.joint_names == plant.joint_names
    ours = simulate_mujoco(s, plant, reversed_nominal)
    want = simulate_mujoco(s, plant, _Plain(nominal))
    assert np.array_equal(ours.q, want.q) and np.array_equal(ours.tau, want.tau)


def test_a_nominal_model_with_other_joints_is_refused_naming_them():
    s = _on_mujoco(_arm(**{"sim.t_final": 0.01}))
    plant, nominal = build_robots(s.robot)
    other = _Plain(nominal)
    other.joint_names = ("shoulder", "joint2")
    with pytest.raises(ConfigError) as err:
        simulate_mujoco(s, plant, other)
    message = str(err.value)
    assert err.value.field == "robot" and "shoulder" in message and "joint1" in message


def test_a_scenarios_nominal_urdf_with_other_joints_is_refused_naming_them(tmp_path):
    from robosmc.robots.pinocchio_robot import two_link_urdf_path

    text = two_link_urdf_path().read_text(encoding="utf-8").replace('"joint1"', '"shoulder"')
    urdf = tmp_path / "renamed.urdf"
    urdf.write_text(text, encoding="utf-8")
    s = robosmc.paper_scenario().replace(
        **{
            "robot.kind": "mujoco",
            "robot.mjcf": str(two_link_mjcf_path()),
            "robot.nominal_urdf": str(urdf),
        }
    )
    with pytest.raises(ConfigError) as err:
        robosmc.simulate(s)
    assert err.value.field == "robot.nominal_urdf"
    assert "shoulder" in str(err.value) and "joint1" in str(err.value)


# --------------------------------------------------------------------------- run --animate


def _example_copy(tmp_path, t_final: float) -> Path:
    text = (EXAMPLES / "mujoco_panda.toml").read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^t_final = .*$", f"t_final = {t_final}", text)
    assert n == 1
    path = tmp_path / "mujoco_panda.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def no_figures(monkeypatch):
    import robosmc.plots

    monkeypatch.setattr(robosmc.plots, "plot_run", lambda results: {})


def test_run_the_mujoco_example_with_animate_and_rerun(tmp_path, no_figures):
    pytest.importorskip("pinocchio")
    pytest.importorskip("rerun")
    scenario = _example_copy(tmp_path, 0.02)
    out, rrd = tmp_path / "out", tmp_path / "run.rrd"
    args = ["run", str(scenario), "--out", str(out), "--quiet", "--animate-fps", "50"]
    assert main([*args, "--rerun", str(rrd)]) == 0
    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == math.floor(0.02 * 50 + 1e-9) + 1  # 0 and 0.02 s
    section = (out / "report.md").read_text(encoding="utf-8").split("## Animation", 1)[1]
    assert "(animation.gif)" in section
    assert rrd.is_file() and rrd.stat().st_size > 0


@pytest.mark.parametrize(
    ("rerun", "words"),
    [
        ("missing/run.rrd", "does not exist"),
        ("run.txt", ".rrd"),
        ("folder.rrd", "is a folder"),
    ],
)
def test_a_bad_rerun_path_fails_before_the_run(tmp_path, capsys, monkeypatch, rerun, words):
    from robosmc.experiments import single

    def no_run(*args, **kwargs):
        raise AssertionError("the scenario ran")

    monkeypatch.setattr(single, "simulate", no_run)
    (tmp_path / "folder.rrd").mkdir()
    scenario = _example_copy(tmp_path, 0.002)
    out = tmp_path / "out"
    code = main(
        ["run", str(scenario), "--out", str(out), "--quiet", "--rerun", str(tmp_path / rerun)]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "rerun" in err and words in err and len(err.splitlines()) == 1
    assert not out.exists() and not (tmp_path / "missing").exists()


def test_a_recording_may_go_into_the_output_folder_before_it_exists(tmp_path):
    from robosmc.animate import check_rerun_path

    out = tmp_path / "out"
    assert check_rerun_path(out / "run.rrd", out) == out / "run.rrd"
    with pytest.raises(ConfigError, match="does not exist"):
        check_rerun_path(out / "run.rrd")


def test_a_robot_that_cannot_be_drawn_fails_before_the_run(tmp_path, capsys, monkeypatch):
    import robosmc.experiments.single as single

    def no_run(*args, **kwargs):
        raise AssertionError("the scenario ran")

    def undrawable(robot):
        raise ConfigError("robot.mjcf", "cannot be drawn")

    monkeypatch.setattr(single, "simulate", no_run)
    monkeypatch.setattr(single, "skeleton_of", undrawable)
    scenario = _example_copy(tmp_path, 0.002)
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--animate"]) == 2
    assert "robot.mjcf" in capsys.readouterr().err and not out.exists()


def test_the_mujoco_figure_of_the_paper_arm_is_the_analytic_one():
    """Drawn from MuJoCo's own kinematics: the joints' anchors and the point mass at l2 are
    the analytic arm's elbow and tip, in the x-z plane."""
    from robosmc.animate import skeleton_of, two_link_points
    from robosmc.robots.two_link import TwoLinkParams

    cfg = _on_mujoco(_arm()).robot
    sk = skeleton_of(cfg)
    q = np.array([[0.3, -0.4], [1.0, 1.5], [-2.0, 0.7]])
    pts = sk.positions(q)
    want = two_link_points(TwoLinkParams.paper_true(), q)  # base, elbow, tip (x, up)
    np.testing.assert_allclose(pts[:, 1:][:, :, [0, 2]], want, atol=1e-12)
    np.testing.assert_allclose(pts[:, :, 1], 0.0, atol=1e-12)
    assert sk.dim == 3 and sk.tip == pts.shape[1] - 1

"""MuJoCo as the plant: the model against Pinocchio, the loop against the project's own.

MuJoCo is part of the ``[dev]`` extra, so these run in CI. The cross-checks:

* forward dynamics: ``mj_forward`` equals Pinocchio's ``aba`` on the same URDF at 100 random
  states (the paper's arm and the Panda; contacts, limits, damping off);
* the closed loop: the paper's 20 s run with a MuJoCo-RK4 plant against the analytic arm,
  and the Panda under each law against the Pinocchio plant, within a bound derived from
  the one difference between them — MuJoCo holds the external torque over a step where the
  loop's RK4 evaluates it at its stages.

And the model's loading: the MuJoCo release (every call robosmc makes; ``mj_fullM``'s
form), the mass matrix against the analytic arm and ``mj_inverse``, an MJCF's own gravity
and ``robot.gravity`` against the analytic arm, ``mujoco_from_urdf``, and the models and
files refused in one line.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc.config import load_run_file, load_scenario, with_controller
from robosmc.control.laws import LAW_NAMES
from robosmc.errors import ConfigError
from robosmc.robots.build import build_robots
from robosmc.robots.mujoco_robot import (
    MujocoModel,
    mujoco_module,
    two_link_mjcf,
    two_link_mjcf_path,
)
from robosmc.robots.pinocchio_robot import (
    PANDA_FINGERS,
    MissingDependencyError,
    PinocchioRobot,
    paper_two_link,
)
from robosmc.robots.two_link import TwoLinkParams
from robosmc.robots.uncertainty import scale_inertia
from robosmc.sim.control_step import ControlStep
from robosmc.sim.mujoco_loop import MujocoTimings, run_loop_mujoco, simulate_mujoco

mujoco = mujoco_module()
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
IDEAL = ["contact", "limit", "damping", "frictionloss"]  # what Pinocchio's aba has not
PANDA_G = 9.81


@pytest.fixture(scope="module")
def panda_pair() -> tuple[MujocoModel, PinocchioRobot]:
    gravity = (0.0, 0.0, -PANDA_G)
    mj = MujocoModel.from_example("panda", lock_joints=PANDA_FINGERS, gravity=gravity)
    pin = PinocchioRobot.from_example("panda", lock_joints=PANDA_FINGERS, gravity=gravity)
    return mj, pin


def _random_states(rng, n, count=100):
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-20, 20, n)


def _worst_relative(mj: MujocoModel, pin, rng) -> float:
    worst = 0.0
    for q, dq, tau in _random_states(rng, pin.n):
        a_mj, a_pin = mj.forward_dynamics(q, dq, tau), pin.forward_dynamics(q, dq, tau)
        worst = max(worst, np.max(np.abs(a_mj - a_pin)) / np.max(np.abs(a_pin)))
        t_mj = mj.inverse_dynamics(q, dq, a_pin)
        worst = max(worst, np.max(np.abs(t_mj - tau)) / np.max(np.abs(tau)))
    return worst


# --------------------------------------------------------------------------- the models


def test_shipped_mjcf_is_written_from_table_1():
    assert two_link_mjcf_path().read_text(encoding="utf-8") == two_link_mjcf(
        TwoLinkParams.paper_true()
    )


def test_paper_arm_forward_dynamics_equal_aba():
    params = TwoLinkParams.paper_true()
    mj = MujocoModel.paper_two_link().rigid_body()
    pin = paper_two_link(params)
    assert mj.joint_names == pin.joint_names
    assert np.array_equal(mj.model.opt.gravity, [0.0, 0.0, -params.g])
    assert _worst_relative(mj, pin, np.random.default_rng(1)) <= 1e-9


def test_panda_forward_dynamics_equal_aba(panda_pair):
    mj, pin = panda_pair
    assert mj.n == pin.n == 7 and mj.joint_names == pin.joint_names
    assert _worst_relative(mj.rigid_body(), pin, np.random.default_rng(2)) <= 1e-9


def test_panda_damping_is_in_the_plant(panda_pair):
    """MuJoCo's joint damping (the URDF's ``damping``) acts: aba of ``tau - b dq``."""
    mj, pin = panda_pair
    plant = mj.copy_with(flags=("mjDSBL_CONTACT", "mjDSBL_LIMIT"))
    b = np.array(plant.model.dof_damping)
    assert np.all(b > 0.0)
    for q, dq, tau in _random_states(np.random.default_rng(3), 7, count=10):
        want = pin.forward_dynamics(q, dq, tau - b * dq)
        assert np.allclose(plant.forward_dynamics(q, dq, tau), want, rtol=1e-9, atol=1e-9)


def test_mjcf_only_nominal_is_mj_inverse_of_the_scaled_masses():
    """Without a URDF the nominal model is mj_inverse of a copy with the masses x 0.8:
    the paper's arm so built equals Pinocchio's scaled model (Table 1's m̂)."""
    cfg = robosmc.paper_scenario().replace(
        **{"robot.kind": "mujoco", "robot.mjcf": str(two_link_mjcf_path())}
    )
    plant, nominal = build_robots(cfg.robot)
    assert isinstance(nominal, MujocoModel) and isinstance(plant, MujocoModel)
    want = scale_inertia(paper_two_link(), cfg.robot.mass_scale_nominal)
    table_1 = TwoLinkParams.paper_nominal()
    assert np.allclose(want.masses, [table_1.m1, table_1.m2])
    for q, dq, ddq in _random_states(np.random.default_rng(4), 2, count=20):
        got, ref = nominal.inverse_dynamics(q, dq, ddq), want.inverse_dynamics(q, dq, ddq)
        assert np.max(np.abs(got - ref)) <= 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("integrator", ["RK4", "Euler", "implicit", "implicitfast"])
def test_forward_then_integrator_is_mj_step(integrator, panda_pair):
    """The loop's two calls per sample make exactly mj_step's computation."""
    from robosmc.sim.mujoco_loop import _integrator

    base = panda_pair[0].copy_with(integrator=integrator, timestep=1e-3)
    runs = []
    for split in (False, True):
        robot = base.__copy__()
        m, d = robot.model, robot.data
        d.qpos[:] = np.linspace(-0.5, 0.5, 7)
        step = _integrator(mujoco, m)
        for k in range(20):
            d.qfrc_applied[:] = np.sin(np.arange(7) + k)
            if split:
                mujoco.mj_forward(m, d)
                step(m, d)
            else:
                mujoco.mj_step(m, d)
        runs.append((d.qpos.copy(), d.qvel.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


# --------------------------------------------------------------------------- configuration


def test_scenario_file_with_a_relative_mjcf(tmp_path):
    (tmp_path / "arm.xml").write_text(two_link_mjcf(), encoding="utf-8")
    path = tmp_path / "s.toml"
    path.write_text('[robot]\nkind = "mujoco"\nmjcf = "arm.xml"\n', encoding="utf-8")
    s = load_scenario(path)
    assert s.robot.mjcf == str((tmp_path / "arm.xml").resolve())
    assert robosmc.config.scenario_from_dict(s.to_dict()) == s


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"robot.mjcf": "x.xml", "robot.example": "panda"}, "robot.example"),
        ({"robot.mjcf": "/nonexistent/arm.xml"}, "robot.mjcf"),
        ({"robot.nominal_urdf": "a.urdf"}, "robot.nominal_urdf"),
        ({"robot.lock_joints": ["joint3"]}, "robot.lock_joints"),
        ({"robot.integrator": "Verlet"}, "robot.integrator"),
        ({"robot.disable": ["gravity"]}, "robot.disable[0]"),
    ],
)
def test_bad_mujoco_sections_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as err:
        robosmc.paper_scenario().replace(**{"robot.kind": "mujoco", **overrides})
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_without_mujoco_one_line_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco then fails
    with pytest.raises(MissingDependencyError) as err:
        mujoco_module()
    assert "robosmc[mujoco]" in str(err.value) and "\n" not in str(err.value)


def test_cli_without_mujoco_exits_2_with_one_line(monkeypatch, tmp_path, capsys):
    from robosmc.cli import main

    monkeypatch.setitem(sys.modules, "mujoco", None)
    path = tmp_path / "s.toml"  # a gravity of its own: no plant of an earlier test is reused
    path.write_text('[robot]\nkind = "mujoco"\ng = 9.7\n', encoding="utf-8")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "robosmc[mujoco]" in err and len(err.splitlines()) == 1
    assert not out.exists()


# --------------------------------------------------------------------------- closed loops


def _hold_torque_bound(scenario, mass_min, gain):
    """Per-joint bound (size n) on the external torque's hold error as the plant feels it.

    The held ``tau_ext(t_k)`` is ``tau_ext(t - dt/2) + O(dt²)`` on average over a step: a
    term ``A sin(ω t + φ)`` becomes a torque error of amplitude ``(dt/2) A ω`` at ω. Through
    ``1 / M`` (``|M^-1| <= 1 / mass_min``) and the closed loop's error dynamics
    ``gain(ω)`` (the response of q to an acceleration at ω), it moves q by at most
    ``(dt/2) A ω gain(ω) / mass_min`` per term.
    """
    dt = scenario.sim.dt
    terms = np.array(scenario.disturbance.terms)  # (n, K, 3): amplitude, ω, phase
    amp, omega = np.abs(terms[..., 0]), np.abs(terms[..., 1])
    return np.sum(0.5 * dt * amp * omega * gain(omega), axis=1) / mass_min


@pytest.mark.slow
def test_paper_run_with_a_mujoco_rk4_plant_agrees_with_the_analytic_arm():
    """The paper's CTC run, 20 s: MuJoCo-RK4 plant against the analytic arm (RK4).

    The one difference of any size is the held external torque (module docstring): at most
    first order in dt, a torque error ``(dt/2) tau_ext'``. CTC closes ``ë + Kv ė + Kp e`` through
    ``M^-1 M0``, whose eigenvalues lie in [0.8, 1] (the nominal masses are 0.8 of the true
    ones, the motor inertias exact), so q responds to an acceleration at ω with at most
    ``1 / |c Kp - ω² + i c Kv ω|`` with c = 0.8; and ``|M^-1| <= 1 / J`` since the links add
    a positive semidefinite part to ``diag(J1, J2)``.
    """
    base = robosmc.paper_scenario("ctc")
    params = TwoLinkParams.paper_true()
    s = base.replace(**{"robot.kind": "mujoco", "robot.integrator": "RK4"})
    ours, theirs = simulate_mujoco(s, record_every=100), robosmc.simulate(base)
    gains = base.controller.gains
    c = base.robot.m1_nominal / base.robot.m1

    def gain(w):
        return 1.0 / np.abs(c * gains.kp - w**2 + 1j * c * gains.kv * w)

    bound = _hold_torque_bound(base, min(params.J1, params.J2), gain)
    err = np.max(np.abs(ours.q - theirs.q[::100]), axis=0)
    assert ours.status == 0 and ours.q.shape == theirs.q[::100].shape
    assert np.all(err <= np.linalg.norm(bound)), (err, bound)
    assert np.all(err > 0.0)  # the hold is there: the plants are not the same by accident
    rms = ours.loop_metrics["rms"]
    assert np.allclose(rms, theirs.loop_metrics["rms"], rtol=1e-4)


def _panda_scenarios(t_final: float, dt: float = 1e-4):
    rf = load_run_file(EXAMPLES / "panda.toml")
    base = rf.scenario.replace(**{"sim.t_final": t_final, "sim.dt": dt})
    for law, gains in rf.compare.items():
        pin = with_controller(base, law, gains)
        mj = pin.replace(
            **{
                "robot.kind": "mujoco",
                "robot.example": pin.robot.example,
                "robot.lock_joints": list(pin.robot.lock_joints),
                "robot.g": pin.robot.g,
                "robot.integrator": "RK4",
                "robot.disable": IDEAL,
            }
        )
        yield law, pin, mj


def test_panda_under_each_law_mujoco_plant_agrees_with_pinocchio(panda_pair):
    """0.05 s of the Panda example under each law: MuJoCo-RK4 plant against Pinocchio's.

    Over so short a horizon the feedback has not acted yet (bandwidth 10 rad/s), so the
    hold error integrates open loop: a slow term (ω T << 1) moves q by at most
    ``(dt/2) A ω T² / 2 / λ_min(M)``, a fast one by ``2 (dt/2) A / ω / λ_min(M)``; twice
    that allows M to change along the 0.02 rad the arm moves.
    """
    _, pin = panda_pair
    seen = set()
    for law, s_pin, s_mj in _panda_scenarios(0.05):
        t_final = s_pin.sim.t_final
        mass_min = np.min(np.linalg.eigvalsh(pin.mass_matrix(np.array(s_pin.initial.q0))))

        def gain(w, t_final=t_final):
            return np.minimum(0.5 * t_final**2, 2.0 / w**2)

        bound = 2.0 * np.linalg.norm(_hold_torque_bound(s_pin, mass_min, gain))
        a, b = robosmc.simulate(s_pin, backend="python"), robosmc.simulate(s_mj)
        err = np.max(np.abs(a.q - b.q))
        assert a.status == b.status == 0
        assert 0.0 < err <= bound, (law, err, bound)
        # At t_0 both plants see the same state, torque and tau_ext(t_0): d agrees exactly.
        assert np.allclose(a.d[0], b.d[0], rtol=1e-10, atol=1e-10)
        assert np.allclose(a.tau[0], b.tau[0], rtol=1e-12, atol=1e-12)
        seen.add(law)
    assert seen == set(LAW_NAMES)


def test_the_hold_error_vanishes_at_least_as_fast_as_dt():
    """Halving dt at least halves the MuJoCo-Pinocchio difference (order 1 or better).

    Per step the hold changes the velocity by ``-(dt²/2) M^-1 tau_ext'`` + O(dt³); summed,
    that telescopes to ``-(dt/2) M^-1 (tau_ext(t) - tau_ext(0))``: first order and bounded,
    which is what the bounds above assume. (For the Panda's signals the difference in fact
    falls nearly as dt².)
    """
    errs = []
    for dt in (2e-4, 1e-4):
        _, s_pin, s_mj = next(iter(_panda_scenarios(0.04, dt)))
        a, b = robosmc.simulate(s_pin, backend="python"), robosmc.simulate(s_mj)
        errs.append(np.max(np.abs(a.q - b.q)))
    assert errs[0] / errs[1] > 1.8, errs


@pytest.mark.parametrize("control_every", [1, 5])
def test_without_the_disturbance_the_plants_agree_to_rounding(control_every):
    """With tau_ext = 0 nothing is held but the torque, as in the loop: equal to 1e-12,
    also with a control period of several samples."""
    _, s_pin, s_mj = next(iter(_panda_scenarios(0.02)))
    off = {"disturbance.amplitude_scale": 0.0, "sim.control_every": control_every}
    a = robosmc.simulate(s_pin.replace(**off), backend="python")
    b = robosmc.simulate(s_mj.replace(**off))
    assert np.max(np.abs(a.q - b.q)) <= 1e-12 and np.max(np.abs(a.dq - b.dq)) <= 1e-12
    assert np.allclose(a.tau, b.tau, rtol=0.0, atol=1e-10)


def test_front_door_batch_and_timings():
    """simulate, simulate_batch and simulate_mujoco give the same numbers; timings fill."""
    s = robosmc.paper_scenario("stismc").replace(**{"robot.kind": "mujoco", "sim.t_final": 0.02})
    timings = MujocoTimings()
    one = simulate_mujoco(s, timings=timings)
    front = robosmc.simulate(s)
    batch = robosmc.simulate_batch([s, s], record_every=1)
    assert np.array_equal(one.q, front.q)
    assert np.array_equal(batch.traces["q"][1], one.q)
    assert np.array_equal(batch.metrics["rms"][0], one.loop_metrics["rms"])
    assert one.t[-1] == pytest.approx(s.sim.t_final) and one.d_hat is not None
    assert timings.n_steps == s.sim.n_steps and timings.ratio >= 1.0


def test_a_run_that_leaves_the_bound_stops_where_the_loop_stops():
    """Divergence is the loop's: the same stop time and reason as the analytic arm."""
    base = robosmc.paper_scenario("ctc").replace(
        **{"sim.t_final": 0.5, "sim.state_bound": 1.6}  # q2 climbs from 1.5 towards 2.0
    )
    mj = base.replace(**{"robot.kind": "mujoco", "robot.integrator": "RK4"})
    theirs, ours = robosmc.simulate(base), robosmc.simulate(mj)
    assert ours.diverged and theirs.diverged and ours.status == theirs.status
    assert ours.t_stop == theirs.t_stop
    assert ours.q.shape == theirs.q.shape
    assert np.max(np.abs(ours.q - theirs.q)) <= 1e-6
    with pytest.raises(robosmc.errors.SimulationDiverged):
        robosmc.simulate(mj, on_divergence="raise")


# --------------------------------------------------------------------------- the compiled loop


def _same_run(a, b) -> None:
    """Two results bit for bit equal: every trace, the metrics, the stop."""
    for field in ("t", "q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d"):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None and y is None) or np.array_equal(x, y), field
    assert a.loop_metrics.keys() == b.loop_metrics.keys()
    for key, value in a.loop_metrics.items():
        assert np.array_equal(value, b.loop_metrics[key], equal_nan=True), key
    assert a.status == b.status and np.array_equal(a.t_stop, b.t_stop, equal_nan=True)


def test_compiled_loop_equals_the_python_driven_loop():
    """The compiled loop (MuJoCo called by address) gives the Python-driven loop's numbers
    bit for bit, for each way of running the nominal model: Pinocchio's rnea between two
    calls (the Panda, every law, a control period of 2, a sparse record), mj_inverse in the
    kernel (an MJCF alone), the analytic arm compiled in; and where the run stops early."""
    from robosmc.robots.two_link import TwoLinkArm

    seen = set()
    for law, _, s_mj in _panda_scenarios(0.004):
        plant, nominal = build_robots(s_mj.robot)
        s = s_mj.replace(**{"sim.control_every": 2}) if law == "stismc" else s_mj
        runs = [simulate_mujoco(s, plant, nominal, compiled=c, record_every=3) for c in (1, 0)]
        _same_run(*runs)
        seen.add(law)
    assert seen == set(LAW_NAMES)
    arm = robosmc.paper_scenario("stismc").replace(
        **{"robot.kind": "mujoco", "robot.mjcf": str(two_link_mjcf_path()), "sim.t_final": 0.01}
    )
    plant, nominal = build_robots(arm.robot)
    assert isinstance(nominal, MujocoModel)
    _same_run(*(simulate_mujoco(arm, plant, nominal, compiled=c) for c in (True, False)))
    analytic = robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 0.01})
    outs = []
    for compiled in (True, False):
        control = ControlStep(analytic, build_robots(analytic.robot)[1])
        assert isinstance(control.nominal, TwoLinkArm) and control.compiled_in
        outs.append(run_loop_mujoco(analytic, plant, control, compiled=compiled))
    assert np.array_equal(outs[0].rec, outs[1].rec) and np.array_equal(outs[0].acc, outs[1].acc)
    assert np.any(outs[0].rec != 0.0) and outs[0].k_next == outs[1].k_next
    far = arm.replace(**{"controller.name": "ctc", "sim.t_final": 0.5, "sim.state_bound": 1.6})
    runs = [simulate_mujoco(far, plant, nominal, compiled=c) for c in (True, False)]
    assert runs[0].diverged
    _same_run(*runs)


class _PythonNominal:
    """A nominal robot known only by ``n`` and ``inverse_dynamics_into`` (Pinocchio's
    inside), that raises from its call number ``fail_at`` on."""

    def __init__(self, robot, fail_at: int | None = None, error: type = RuntimeError):
        self.n, self._robot, self._fail_at, self.calls = robot.n, robot, fail_at, 0
        self._error = error

    def inverse_dynamics_into(self, q, dq, ddq, out):
        self.calls += 1
        if self._fail_at is not None and self.calls >= self._fail_at:
            raise self._error(f"nominal model failed at call {self.calls}")
        self._robot.inverse_dynamics_into(q, dq, ddq, out)


def test_a_controller_returns_the_torques_of_a_mujoco_run_bit_for_bit():
    """:class:`robosmc.Controller`, stepped on the states a MuJoCo run recorded at its
    control samples, returns the torques (and w, s, d_hat) the run applied, bit for bit:
    the loop's control side is the Controller's, in the compiled loop and the loop driven
    from Python, for the analytic arm compiled in and for mj_inverse of an MJCF."""
    from robosmc.robots.two_link import TwoLinkArm

    short = {"sim.t_final": 0.02, "sim.control_every": 2}
    analytic = robosmc.paper_scenario("stismc").replace(**short)
    mjcf = analytic.replace(
        **{"robot.kind": "mujoco", "robot.mjcf": str(two_link_mjcf_path())},
        **{"robot.integrator": "RK4"},
    )
    plant, mjcf_nominal = build_robots(mjcf.robot)
    assert isinstance(mjcf_nominal, MujocoModel)
    for s, nominal in ((analytic, None), (mjcf, mjcf_nominal)):
        ctrl = robosmc.Controller(s, nominal=nominal)
        assert isinstance(ctrl.nominal, TwoLinkArm) == (nominal is None)
        for compiled in (True, False):
            res = simulate_mujoco(s, plant, ctrl.nominal, compiled=compiled)
            assert not res.diverged and np.any(res.tau != 0.0)
            ctrl.reset(0.0, res.q[0], res.dq[0])
            for k in range(0, res.t.shape[0], s.sim.control_every):
                tau = ctrl.step(k * s.sim.dt, res.q[k], res.dq[k])
                assert np.array_equal(tau, res.tau[k]), (s.robot.kind, compiled, k)
                for name in ("w", "s", "d_hat"):
                    assert np.array_equal(getattr(ctrl, name), getattr(res, name)[k]), name


def test_compiled_loop_calls_a_python_nominal_and_raises_what_it_raises():
    """A Python nominal model is called from the compiled loop once per control sample,
    with the numbers of the Python-driven loop; what it raises comes out as it is."""
    s = robosmc.paper_scenario("stismc").replace(**{"robot.kind": "mujoco", "sim.t_final": 0.01})
    plant, nominal = build_robots(s.robot)
    runs = []
    for compiled in (True, False):
        python_nominal = _PythonNominal(nominal)
        runs.append(simulate_mujoco(s, plant, python_nominal, compiled=compiled))
        assert python_nominal.calls >= s.sim.n_steps + 1
    _same_run(*runs)
    for compiled in (True, False):
        failing = _PythonNominal(nominal, fail_at=5)
        with pytest.raises(RuntimeError, match="failed at call 5") as err:
            simulate_mujoco(s, plant, failing, compiled=compiled)
        assert err.traceback[-1].name == "inverse_dynamics_into" and failing.calls == 5
    with pytest.raises(KeyboardInterrupt):  # not swallowed by the callback
        simulate_mujoco(s, plant, _PythonNominal(nominal, 5, KeyboardInterrupt), compiled=True)


def test_compiled_loop_timings_count_mujoco_inside():
    """With timings the compiled loop reads a clock around each MuJoCo call: a share of
    the loop's time, over the samples run."""
    s = robosmc.paper_scenario("stismc").replace(**{"robot.kind": "mujoco", "sim.t_final": 0.02})
    timings = MujocoTimings()
    simulate_mujoco(s, timings=timings, compiled=True)
    assert timings.n_steps == s.sim.n_steps
    assert 0.0 < timings.mujoco_s < timings.loop_s and timings.ratio > 1.0


def test_without_libmujoco_the_python_driven_loop_runs(monkeypatch):
    """No libmujoco of the bindings' version found: the default runs the loop from Python
    (timed from Python), and ``compiled=True`` says why it cannot."""
    from robosmc.sim import mujoco_loop

    s = robosmc.paper_scenario("stismc").replace(**{"robot.kind": "mujoco", "sim.t_final": 0.005})
    want = simulate_mujoco(s)
    monkeypatch.setattr(mujoco_loop, "mujoco_functions", lambda: None)
    timings = MujocoTimings()
    _same_run(simulate_mujoco(s, timings=timings), want)
    assert timings.n_steps == s.sim.n_steps and 0.0 < timings.mujoco_s < timings.loop_s
    with pytest.raises(RuntimeError, match="library"):
        simulate_mujoco(s, compiled=True)


# --------------------------------------------------------------------------- MuJoCo 3 and 4


def test_the_installed_mujoco_has_every_call_robosmc_makes():
    """The compat layer's list is complete for this MuJoCo, and mj_fullM has the one form
    robosmc calls: a renamed or reshaped call fails here, by name."""
    from robosmc.robots import _mujoco_compat

    assert _mujoco_compat.missing_api(mujoco) == []
    assert _mujoco_compat.unsupported(mujoco) is None
    assert _mujoco_compat.fullm_takes_data(mujoco)
    assert _mujoco_compat.version_tuple(mujoco.__version__) >= (3, 14)
    assert mujoco.mj_versionString() == mujoco.__version__


@pytest.mark.parametrize(
    ("version", "drop", "words"),
    [("3.10.0", None, "older than 3.14"), ("4.9.0", "mj_fullM", "lacks mj_fullM")],
)
def test_a_mujoco_robosmc_cannot_use_is_refused_in_one_line(monkeypatch, version, drop, words):
    """Too old (it builds another Panda), or without a call robosmc makes: one line."""
    import types

    fake = types.ModuleType("mujoco")
    for name in dir(mujoco):
        if not name.startswith("__") and name != drop:
            setattr(fake, name, getattr(mujoco, name))
    fake.__version__ = version
    monkeypatch.setitem(sys.modules, "mujoco", fake)
    with pytest.raises(MissingDependencyError) as err:
        mujoco_module()
    message = str(err.value)
    assert words in message and f"mujoco {version}" in message
    assert "robosmc[mujoco]" in message and "\n" not in message


def _mass_matrix_by_columns(robot: MujocoModel, q) -> np.ndarray:
    """M(q) column by column with mj_mulM (M e_j): independent of mj_fullM's form."""
    d = robot._set_state(q, np.zeros(robot.n))
    mujoco.mj_forward(robot.model, d)
    out, column = np.zeros((robot.n, robot.n)), np.zeros(robot.n)
    for j in range(robot.n):
        mujoco.mj_mulM(robot.model, d, column, np.eye(robot.n)[j])
        out[:, j] = column
    return out


def test_mass_matrix_of_the_shipped_arm_is_the_analytic_one():
    """M(q) of two_link.xml: symmetric positive definite, equal to the analytic arm's
    (eq. 17) and to Pinocchio's crba on two_link.urdf (the point inertias add 2e-14)."""
    from robosmc.robots.two_link import TwoLinkArm

    params = TwoLinkParams.paper_true()
    mj, analytic, pin = MujocoModel.paper_two_link(), TwoLinkArm(params), paper_two_link(params)
    rng = np.random.default_rng(5)
    for q, _, _ in _random_states(rng, 2, count=20):
        m = mj.mass_matrix(q)
        assert np.array_equal(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0.0)
        assert np.allclose(m, analytic.mass_matrix(q), rtol=1e-12, atol=1e-12)
        assert np.allclose(m, pin.mass_matrix(q), rtol=1e-12, atol=1e-12)
        assert np.allclose(m, _mass_matrix_by_columns(mj, q), rtol=1e-14, atol=1e-14)


def test_mass_matrix_and_bias_make_mj_inverse(panda_pair):
    """M(q) ddq + C dq + G = tau of mj_inverse (rigid body), the paper's arm and the Panda."""
    for robot in (MujocoModel.paper_two_link().rigid_body(), panda_pair[0].rigid_body()):
        for q, dq, ddq in _random_states(np.random.default_rng(6), robot.n, count=20):
            m = robot.mass_matrix(q)
            assert np.array_equal(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0.0)
            want = robot.inverse_dynamics(q, dq, ddq)
            got = m @ ddq + robot.bias_torque(q, dq)
            assert np.max(np.abs(got - want)) <= 1e-10 * np.max(np.abs(want))


def test_tau_d_hat_of_an_mjcf_only_stismc_run():
    """SimResult.tau_d_hat with the MJCF-only nominal (mj_inverse, masses x 0.8): M0(q) d̂
    with M0 the analytic arm's of Table 1's nominal masses."""
    from robosmc.robots.two_link import TwoLinkArm

    s = robosmc.paper_scenario("stismc").replace(
        **{"robot.kind": "mujoco", "robot.mjcf": str(two_link_mjcf_path()), "sim.t_final": 0.01}
    )
    result = robosmc.simulate(s)
    nominal = TwoLinkArm(TwoLinkParams.paper_nominal())
    want = np.array(
        [nominal.mass_matrix(q) @ d for q, d in zip(result.q, result.d_hat, strict=True)]
    )
    got = result.tau_d_hat
    assert got.shape == result.d_hat.shape and np.any(got != 0.0)
    assert np.allclose(got, want, rtol=1e-10, atol=1e-10 * np.max(np.abs(want)))


# --------------------------------------------------------------------------- gravity


def _planar_arm(tmp_path: Path, gravity: str = "0 -9.8 0") -> Path:
    """The paper's arm in the x–y plane of the world (no upright turn), gravity along -y:
    the height of a point is its y, so the analytic arm's G holds as it is."""
    text = two_link_mjcf()
    text = re.sub(r'<body name="base" quat="[^"]*">', '<body name="base">', text)
    text = re.sub(r'<option gravity="[^"]*"', f'<option gravity="{gravity}"', text)
    path = tmp_path / "planar_arm.xml"
    path.write_text(text, encoding="utf-8")
    return path


def _ctc_bound(base) -> float:
    """The hold bound of the paper's CTC run (see the 20 s test above) for ``base``."""
    params = TwoLinkParams.paper_true()
    gains = base.controller.gains
    c = base.robot.m1_nominal / base.robot.m1

    def gain(w):
        return 1.0 / np.abs(c * gains.kp - w**2 + 1j * c * gains.kv * w)

    return float(np.linalg.norm(_hold_torque_bound(base, min(params.J1, params.J2), gain)))


def test_an_mjcf_keeps_its_own_gravity(tmp_path):
    """An arm in the x–y plane with gravity along -y (MJCF-only, mj_inverse nominal)
    follows the analytic arm over 2 s within the hold bound; it is the gravity that
    makes the run (without it the two differ by orders of magnitude more)."""
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 2.0})
    mj = base.replace(
        **{
            "robot.kind": "mujoco",
            "robot.mjcf": str(_planar_arm(tmp_path)),
            "robot.integrator": "RK4",
        }
    )
    plant, nominal = build_robots(mj.robot)
    assert np.array_equal(plant.model.opt.gravity, [0.0, -9.8, 0.0])
    assert np.array_equal(nominal.model.opt.gravity, [0.0, -9.8, 0.0])
    ours, theirs = robosmc.simulate(mj), robosmc.simulate(base)
    weightless = robosmc.simulate(base.replace(**{"robot.g": 0.0}))
    bound = _ctc_bound(base)
    err = np.max(np.abs(ours.q - theirs.q))
    assert ours.status == 0 and 0.0 < err <= bound, (err, bound)
    assert np.max(np.abs(weightless.q - theirs.q)) > 100 * bound


def test_a_scenario_gravity_replaces_the_mjcf_s(tmp_path):
    """robot.gravity along the joints' axes (z) leaves the planar arm weightless: it then
    follows the analytic arm with g = 0, plant and MJCF-only nominal alike."""
    base = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 2.0, "robot.g": 0.0})
    mj = base.replace(
        **{
            "robot.kind": "mujoco",
            "robot.mjcf": str(_planar_arm(tmp_path)),
            "robot.integrator": "RK4",
            "robot.gravity": [0.0, 0.0, -9.8],
        }
    )
    plant, nominal = build_robots(mj.robot)
    assert np.array_equal(plant.model.opt.gravity, [0.0, 0.0, -9.8])
    assert np.array_equal(nominal.model.opt.gravity, [0.0, 0.0, -9.8])
    ours, theirs = robosmc.simulate(mj), robosmc.simulate(base)
    err = np.max(np.abs(ours.q - theirs.q))
    assert ours.status == 0 and 0.0 < err <= _ctc_bound(base), err


def test_the_pinocchio_nominal_takes_the_plant_s_gravity():
    """With nominal_urdf the nominal model's gravity is the plant's (here robot.gravity):
    its G is 0.8 of the plant's (the masses x 0.8, the motors carry none)."""
    s = robosmc.paper_scenario().replace(
        **{
            "robot.kind": "mujoco",
            "robot.mjcf": str(two_link_mjcf_path()),
            "robot.nominal_urdf": str(robosmc.robots.pinocchio_robot.two_link_urdf_path()),
            "robot.gravity": [0.0, 0.0, -9.7],
        }
    )
    plant, nominal = build_robots(s.robot)
    assert isinstance(nominal, PinocchioRobot)
    for q, _, _ in _random_states(np.random.default_rng(7), 2, count=10):
        want = 0.8 * plant.gravity_torque(q)
        assert np.allclose(nominal.gravity_torque(q), want, rtol=1e-9, atol=1e-12)
        assert np.allclose(
            plant.gravity_torque(q), paper_two_link(TwoLinkParams(g=9.7)).gravity_torque(q)
        )


def test_g_beside_an_mjcf_is_refused_not_ignored(tmp_path):
    with pytest.raises(ConfigError) as err:
        robosmc.paper_scenario().replace(
            **{"robot.kind": "mujoco", "robot.mjcf": str(_planar_arm(tmp_path)), "robot.g": 9.81}
        )
    assert err.value.field == "robot.g" and "robot.gravity" in str(err.value)
    assert "[0.0, -9.8, 0.0]" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("gravity", [[0.0, -9.8], [0.0, 0.0, float("inf")]])
def test_a_bad_gravity_names_the_field(gravity):
    with pytest.raises(ConfigError) as err:
        robosmc.paper_scenario().replace(**{"robot.kind": "mujoco", "robot.gravity": gravity})
    assert err.value.field == "robot.gravity" and "\n" not in str(err.value)


def test_gravity_in_the_schema_and_back_from_a_file(tmp_path):
    schema = robosmc.config.scenario_json_schema()["$defs"]["MujocoRobot"]["properties"]
    assert (
        schema["gravity"]["anyOf"][0]["minItems"] == schema["gravity"]["anyOf"][0]["maxItems"] == 3
    )
    path = tmp_path / "s.toml"
    path.write_text('[robot]\nkind = "mujoco"\ngravity = [0, -9.8, 0]\n', encoding="utf-8")
    s = load_scenario(path)
    assert s.robot.gravity == (0.0, -9.8, 0.0)
    assert robosmc.config.scenario_from_dict(s.to_dict()) == s


def test_the_run_report_and_metrics_name_the_gravity(tmp_path):
    import json

    from robosmc.experiments.single import run_scenario_file

    _planar_arm(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text(
        '[robot]\nkind = "mujoco"\nmjcf = "planar_arm.xml"\n[sim]\nt_final = 0.01\n',
        encoding="utf-8",
    )
    run_scenario_file(path, tmp_path / "out", progress=False)
    data = json.loads((tmp_path / "out" / "metrics.json").read_text(encoding="utf-8"))
    assert data["gravity"] == [0.0, -9.8, 0.0]
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "gravity (0, -9.8, 0) m/s²" in report


# --------------------------------------------------------------------------- URDF into MuJoCo


def _binary_stl(path: Path) -> None:
    """A tetrahedron as binary STL (what MuJoCo reads)."""
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=np.float32)
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    out = bytearray(b"\0" * 80) + np.uint32(len(faces)).tobytes()
    for f in faces:
        normal = np.cross(v[f[1]] - v[f[0]], v[f[2]] - v[f[0]])
        out += np.concatenate([normal, *v[list(f)]]).astype(np.float32).tobytes() + b"\0\0"
    path.write_bytes(bytes(out))


_PACKAGE_URDF = """<robot name="one">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0.5 0 0"/><mass value="1.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="package://mypkg/meshes/tip.stl"/></geometry>
    </collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
</robot>
"""


def test_mujoco_from_urdf_resolves_package_meshes(tmp_path):
    """A user's URDF with a package:// mesh: MuJoCo gets the file (the mesh is there and
    collides); the model steps in a plain mj_step loop."""
    from robosmc.robots import mujoco_from_urdf

    (tmp_path / "mypkg" / "urdf").mkdir(parents=True)
    (tmp_path / "mypkg" / "meshes").mkdir()
    _binary_stl(tmp_path / "mypkg" / "meshes" / "tip.stl")
    urdf = tmp_path / "mypkg" / "urdf" / "one.urdf"
    urdf.write_text(_PACKAGE_URDF, encoding="utf-8")
    model = mujoco_from_urdf(urdf, gravity=(0.0, -9.8, 0.0), armature=[0.1])
    assert model.nv == 1 and model.nmesh == 1 and model.ngeom == 1
    assert np.array_equal(model.opt.gravity, [0.0, -9.8, 0.0])
    assert model.dof_armature[0] == 0.1
    data = mujoco.MjData(model)
    for _ in range(10):
        mujoco.mj_step(model, data)
    assert data.qpos[0] < 0.0  # the arm falls towards -y


def test_mujoco_from_urdf_is_the_plant_robosmc_runs(panda_pair):
    """The Panda from mujoco_from_urdf: the same dynamics as the plant of
    ``kind = "mujoco"``, ``example = "panda"``, bit for bit; MuJoCo's default gravity."""
    from robosmc.robots import mujoco_from_urdf

    model = mujoco_from_urdf(example="panda", lock_joints=PANDA_FINGERS)
    assert np.array_equal(model.opt.gravity, [0.0, 0.0, -9.81]) and model.nmesh > 0
    model.opt.gravity[:] = (0.0, 0.0, -PANDA_G)
    plant = panda_pair[0]
    data = mujoco.MjData(model)
    for q, dq, tau in _random_states(np.random.default_rng(8), 7, count=5):
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, dq, tau
        mujoco.mj_forward(model, data)
        assert np.array_equal(data.qacc, plant.forward_dynamics(q, dq, tau))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({}, "urdf"),
        ({"urdf": "a.urdf", "example": "panda"}, "urdf"),
        ({"example": "solo12"}, "example"),
        ({"example": "panda", "gravity": (0.0, 9.8)}, "gravity"),
        ({"example": "panda", "armature": [0.1]}, "armature"),
        ({"urdf": "/nonexistent/arm.urdf"}, "urdf"),
    ],
)
def test_mujoco_from_urdf_refuses_in_one_line(kwargs, field):
    from robosmc.robots import mujoco_from_urdf

    with pytest.raises(ConfigError) as err:
        mujoco_from_urdf(**kwargs)
    assert err.value.field == field and "\n" not in str(err.value)


# --------------------------------------------------------------------------- refused models


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ('mass="0.5"', 'mass="inf"', ("link1", "mass", "inf")),
        ('armature="5.0"', 'armature="nan"', ("joint1", "armature", "nan")),
        ('armature="5.0"', 'armature="5.0" damping="nan"', ("joint1", "damping", "nan")),
        ('armature="5.0"', 'armature="-1"', ("joint1", "armature", ">= 0")),
        ('armature="5.0"', 'armature="5.0" damping="-0.5"', ("joint1", "damping", ">= 0")),
        ('armature="5.0"', 'armature="5.0" frictionloss="-1"', ("joint1", "frictionloss", ">= 0")),
        ('armature="5.0"', 'armature="5.0" stiffness="-2"', ("joint1", "stiffness", ">= 0")),
        ('armature="5.0"', 'armature="5.0" stiffness="inf"', ("joint1", "stiffness", "inf")),
    ],
)
def test_non_finite_or_unphysical_parameters_are_refused(tmp_path, monkeypatch, old, new, names):
    monkeypatch.chdir(tmp_path)  # MuJoCo's warning about the NaN goes to ./MUJOCO_LOG.TXT
    path = tmp_path / "arm.xml"
    path.write_text(two_link_mjcf().replace(old, new, 1), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        robosmc.paper_scenario().replace(**{"robot.kind": "mujoco", "robot.mjcf": str(path)})
    message = str(err.value)
    assert err.value.field == "robot.mjcf" and "\n" not in message
    assert str(path) in message and all(name in message for name in names), message


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
@pytest.mark.parametrize("case", ["include", "mesh", "main", "folder", "device", "urdf_mesh"])
def test_files_that_are_not_regular_are_refused_before_mujoco_opens_them(tmp_path, case):
    """A FIFO (MuJoCo would wait on it for ever), a folder or a device as the model, an
    include or a mesh: one line naming it, before MuJoCo reads anything."""
    arm = two_link_mjcf()
    field, path = "robot.mjcf", tmp_path / "arm.xml"
    if case == "include":
        bad = _fifo(tmp_path / "part.xml")
        arm = arm.replace("<worldbody>", '<include file="part.xml"/>\n  <worldbody>')
    elif case == "mesh":
        (tmp_path / "meshes").mkdir()
        bad = _fifo(tmp_path / "meshes" / "link.stl")
        arm = arm.replace(
            "<worldbody>",
            '<compiler meshdir="meshes"/>\n  <asset><mesh name="link" file="link.stl"/></asset>'
            "\n  <worldbody>",
        )
    elif case == "device":
        bad = Path(os.devnull)
        arm = arm.replace(
            "<worldbody>", f'<asset><mesh name="m" file="{bad}"/></asset>\n  <worldbody>'
        )
    if case == "main":
        bad = path = _fifo(path)
    elif case == "folder":
        bad = path = tmp_path / "arm_folder.xml"
        path.mkdir()
    elif case == "urdf_mesh":
        field = "robot.urdf"
        (tmp_path / "mypkg" / "meshes").mkdir(parents=True)
        bad = _fifo(tmp_path / "mypkg" / "meshes" / "tip.stl")
        path = tmp_path / "mypkg" / "one.urdf"
        path.write_text(_PACKAGE_URDF, encoding="utf-8")
    else:
        path.write_text(arm, encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        robosmc.paper_scenario().replace(**{"robot.kind": "mujoco", field: str(path)})
    message = str(err.value)
    assert err.value.field == field and "\n" not in message
    assert str(bad) in message and "not a regular file" in message, message

"""Torque-level laws (docs/laws.md): the nominal terms the drivers hand a law, and a law
that returns the torque running in every driver.

``ctc_torque`` (tests/_plugin_torque.py) is the paper's CTC written at the torque level,
``M0 (ddq_ref - Kp e - Kv de) + c0 + g0``: every driver must give the built-in CTC's run
to rounding (M0 is formed from inverse-dynamics differences, so the torques agree to a
few ulps, not bit for bit).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import _plugin_torque  # noqa: F401  (registers ctc_torque and pdg_plugin)
import robosmc
from robosmc.config import with_controller
from robosmc.control import Gains, GainValue, LawError, register_law
from robosmc.control.laws import LAWS, default_gains, law, law_id
from robosmc.robots.dispatch import nominal_terms
from robosmc.robots.two_link import TwoLinkArm

TOL = 1e-9  # [rad], [N m]: the torque level's rounding, far below any run's scale


def _short(name: str = "ctc", t_final: float = 0.05, **fields) -> robosmc.Scenario:
    return robosmc.paper_scenario(name).replace(
        **{"sim.t_final": t_final, "noise.q_std": 1e-4, "noise.seed": 3, **fields}
    )


def _torque(sc: robosmc.Scenario, name: str = "ctc_torque") -> robosmc.Scenario:
    return with_controller(sc, name, default_gains(name))


def _close(a, b, tol: float = TOL) -> None:
    for name in ("q", "dq", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=tol)


def test_the_nominal_terms_rebuild_the_inverse_dynamics_and_the_mass_matrix():
    """M0, c0 = C0 dq and g0 from n + 2 inverse-dynamics calls: M0 is the analytic arm's
    mass matrix, g0 its gravity, and M0 ddq + c0 + g0 its inverse dynamics."""
    arm = TwoLinkArm()
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, dq, ddq = rng.normal(size=(3, 2))
        M, c, g = np.zeros((2, 2)), np.zeros(2), np.zeros(2)
        nominal_terms(arm.packed, q, dq, np.zeros((3, 2)), M, c, g)
        np.testing.assert_allclose(M, arm.mass_matrix(q), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g, arm.gravity_torque(q), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12)
        tau = M @ ddq + c + g
        np.testing.assert_allclose(tau, arm.inverse_dynamics(q, dq, ddq), rtol=1e-12)


def test_a_torque_level_law_is_registered_with_its_level():
    assert law("ctc_torque").level == "torque"
    assert law("ctc").level == "acceleration"
    assert law_id("ctc_torque") == law("ctc_torque").id  # checked: it compiles, finite


def test_a_torque_level_ctc_gives_the_builtin_ctc_s_run_on_both_paths():
    """Each backend gives the built-in CTC's run to rounding, and the compiled path the
    readable one's to 1e-12."""
    base = _short()
    runs = {}
    for backend in ("python", "jit"):
        ours = robosmc.simulate(base, backend=backend)
        runs[backend] = robosmc.simulate(_torque(base), backend=backend)
        _close(runs[backend], ours)
    _close(runs["jit"], runs["python"], 1e-12)
    assert runs["jit"].controller == "ctc_torque"
    np.testing.assert_array_equal(runs["jit"].w, 0.0)  # a torque-level law has no w


def test_pd_with_gravity_compensation_holds_the_arm_where_the_model_is_exact():
    """An analytic answer: with the nominal model exact, no disturbance and a constant
    reference at the initial state, tau = G(q0) holds the arm at rest."""
    q0 = (0.4, -0.7)
    sc = robosmc.paper_scenario("ctc").replace(
        **{
            "sim.t_final": 0.2,
            "robot.m1_nominal": robosmc.paper_scenario("ctc").robot.m1,
            "robot.m2_nominal": robosmc.paper_scenario("ctc").robot.m2,
            "reference.kind": "sinusoid",
            "reference.offset": q0,
            "reference.terms": (((0.0, 1.0, 0.0),), ((0.0, 1.0, 0.0),)),
            "disturbance.amplitude_scale": 0.0,
            "initial.q0": q0,
            "initial.dq0": (0.0, 0.0),
        }
    )
    run = robosmc.simulate(_torque(sc, "pdg_plugin"), backend="python")
    np.testing.assert_allclose(run.q, np.broadcast_to(q0, run.q.shape), rtol=0, atol=1e-12)
    g = TwoLinkArm().gravity_torque(np.array(q0))
    np.testing.assert_allclose(run.tau, np.broadcast_to(g, run.tau.shape), rtol=1e-12)


def test_a_torque_level_law_runs_through_the_hardware_stages():
    """Encoder, measurement delay, Levant's dq, motor lag, transport delay, rate limit,
    saturation and friction: the torque-level CTC gives the built-in CTC's run."""
    base = _short(
        t_final=0.1,
        **{
            "sensing.encoder_counts": 4096,
            "sensing.delay": 1,
            "sensing.dq_estimator": "levant",
            "actuation.delay": 1,
            "actuation.motor_tc": 0.002,
            "actuation.rate_limit": 5000.0,
            "sim.tau_max": (200.0, 100.0),
            "friction.viscous": 0.5,
            "friction.coulomb": 0.3,
        },
    )
    _close(
        robosmc.simulate(_torque(base), backend="python"),
        robosmc.simulate(base, backend="python"),
    )


def test_a_torque_level_law_runs_in_the_controller():
    base = _short()
    ours, theirs = robosmc.Controller(base), robosmc.Controller(_torque(base))
    q, dq = np.array([0.1, -0.2]), np.array([0.3, 0.05])
    ours.reset(0.0, q, dq)
    theirs.reset(0.0, q, dq)
    for k in range(1, 6):
        t = 0.001 * k
        qk, dqk = q + 0.01 * k, dq - 0.02 * k
        np.testing.assert_allclose(theirs.step(t, qk, dqk), ours.step(t, qk, dqk), atol=TOL)
    snapshot = theirs.state
    tau = theirs.step(0.01, q, dq).copy()
    theirs.set_state(snapshot)
    np.testing.assert_array_equal(theirs.step(0.01, q, dq), tau)


@pytest.mark.slow
def test_a_torque_level_law_runs_in_a_batch():
    """The batched engine's per-scenario kernel gives each scenario's single run (whose
    kernel the CTC test above compiled). Its SIMD lanes run the same ``advance``:
    ``python benchmarks/lanes_probe.py`` reads a torque-level law's lanes, vectorized (a
    lanes kernel of its own would cost this suite some 100 s of compiling)."""
    base = _short()
    scenarios = [_torque(base), _torque(base.replace(**{"noise.seed": 4}))]
    batch = robosmc.simulate_batch(scenarios, lanes=False)
    for b, sc in enumerate(scenarios):
        one = robosmc.simulate(sc).loop_metrics
        for key in ("rms", "iae", "tau_rms", "tau_max"):
            np.testing.assert_allclose(batch.metrics[key][b], one[key], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_a_torque_level_law_runs_on_urdf_and_mujoco_plants():
    """The URDF door loop (the nominal terms' calls are doors), the controller on a
    Pinocchio nominal, and the MuJoCo loop (compiled and driven from Python)."""
    pytest.importorskip("pinocchio")
    pytest.importorskip("mujoco")
    from robosmc.robots.build import build_robots
    from robosmc.robots.pinocchio_robot import paper_two_link
    from robosmc.robots.uncertainty import scale_inertia
    from robosmc.sim.doors import single
    from robosmc.sim.mujoco_loop import simulate_mujoco

    base = _short(t_final=0.02)
    true = paper_two_link()
    nominal = scale_inertia(true, 0.8)
    _close(
        single.simulate_robot(_torque(base), true, nominal),
        single.simulate_robot(base, true, nominal),
    )
    ours = robosmc.Controller(base, nominal=nominal)
    theirs = robosmc.Controller(_torque(base), nominal=nominal)
    q, dq = np.array([0.1, -0.2]), np.array([0.3, 0.05])
    ours.reset(0.0, q, dq)
    theirs.reset(0.0, q, dq)
    np.testing.assert_allclose(theirs.step(0.001, q, dq), ours.step(0.001, q, dq), atol=TOL)
    arm = base.replace(**{"robot.kind": "mujoco", "robot.integrator": "RK4"})
    plant, nom = build_robots(arm.robot)
    for compiled in (True, False):
        _close(
            simulate_mujoco(_torque(arm), plant, nom, compiled=compiled),
            simulate_mujoco(arm, plant, nom, compiled=compiled),
        )


@dataclasses.dataclass(frozen=True)
class _OneGain(Gains):
    k: GainValue = 1.0


def _init(P, t, q, dq, ref, z):
    for i in range(z.shape[0]):
        z[i, 0] = 0.0


def _step_nan(P, z, t, q, dq, ref, M0, c0, g0, dt, tau, z_next, aux):
    for i in range(q.shape[0]):
        tau[i] = np.nan
        z_next[i, 0] = 0.0
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0


def test_a_torque_level_law_that_writes_non_finite_torque_is_refused_naming_it():
    register_law("nan_torque", gains=_OneGain, init=_init, step=_step_nan, level="torque")
    with pytest.raises(LawError) as info:
        law_id("nan_torque")
    text = str(info.value)
    assert "\n" not in text and "'nan_torque'" in text and "step (_step_nan)" in text
    assert "non-finite tau" in text


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"level": "jerk"}, "level must be one of"),
        ({"init": lambda P, e, de, z: None}, "init .* must take 6"),
        ({"step": lambda P, z, e, de, dt, w, z_next, aux: None}, "step .* must take 13"),
    ],
)
def test_a_bad_torque_level_registration_is_refused_naming_the_law(kwargs, match):
    args = {"gains": _OneGain, "init": _init, "step": _step_nan, "level": "torque", **kwargs}
    with pytest.raises(LawError, match=f"'fine_torque'.*{match}"):
        register_law("fine_torque", **args)
    assert "fine_torque" not in LAWS


def test_the_acceleration_level_kernels_compile_the_loop_without_the_torque_branch():
    """The same source, the torque-level branch folded away (what a kernel of the paper's
    laws types), the acceleration-level branch kept."""
    from robosmc.sim.loop import advance, advance_acceleration

    torque = {"nominal_terms", "law_torque_sample"}
    assert torque <= set(advance.__code__.co_names)
    assert not torque & set(advance_acceleration.__code__.co_names)
    assert {"law_sample", "robot_inverse_dynamics"} <= set(advance_acceleration.__code__.co_names)

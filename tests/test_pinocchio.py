"""URDF robots through Pinocchio: identities, the paper's arm as a URDF, uncertainty, refusals.

Needs the ``[robots]`` extra (Pinocchio, example-robot-data); skipped on a core-only install.
"""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from robosmc.cli import main  # noqa: E402
from robosmc.config import (  # noqa: E402
    ControllerConfig,
    DisturbanceConfig,
    ExampleRobot,
    InitialConfig,
    ReferenceConfig,
    Scenario,
    SimConfig,
    scenario_from_dict,
    with_controller,
)
from robosmc.control.laws import LAW_NAMES, default_gains  # noqa: E402
from robosmc.errors import ConfigError  # noqa: E402
from robosmc.experiments.paper import paper_scenario  # noqa: E402
from robosmc.robots.base import RobotModel  # noqa: E402
from robosmc.robots.build import build_robots, robot_dof  # noqa: E402
from robosmc.robots.pinocchio_robot import (  # noqa: E402
    PANDA_FINGERS,
    MissingDependencyError,
    PinocchioRobot,
    paper_two_link,
    two_link_urdf_path,
)
from robosmc.robots.two_link import TwoLinkArm, TwoLinkParams  # noqa: E402
from robosmc.robots.uncertainty import (  # noqa: E402
    draw_factors,
    random_perturbation,
    scale_inertia,
)
from robosmc.sim.doors import derive, single  # noqa: E402
from robosmc.sim.simulate import simulate  # noqa: E402

RNG = np.random.default_rng(20240601)


@pytest.fixture(scope="module")
def panda() -> PinocchioRobot:
    return PinocchioRobot.from_example("panda", lock_joints=PANDA_FINGERS)


def _panda_scenario(law: str = "stismc", t_final: float = 0.02):
    q_ready = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
    terms = tuple(((0.3, 1.0 + 0.1 * i, 0.0),) for i in range(7))
    dist = tuple(((0.5, 1.0, 0.1 * i), (0.1, 200 * math.pi, 0.0)) for i in range(7))
    return Scenario(
        name="panda-test",
        robot=ExampleRobot(example="panda", lock_joints=PANDA_FINGERS, g=9.81),
        controller=ControllerConfig(law, default_gains(law)),
        reference=ReferenceConfig("sinusoid", q_ready, terms),
        disturbance=DisturbanceConfig(terms=dist),
        initial=InitialConfig(tuple(x + 0.05 for x in q_ready), (0.0,) * 7),
        sim=SimConfig(t_final=t_final, dt=1e-4),
    )


def _write(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


ONE_JOINT = """\
<robot name="one">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0.5 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="j" type="{kind}">
    <parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>{limit}
  </joint>
</robot>
"""
LIMIT = '<limit lower="-3" upper="3" effort="10" velocity="10"/>'


# --------------------------------------------------------------------------- the paper's arm


def test_two_link_urdf_matches_the_analytic_model_at_100_states():
    urdf, arm = paper_two_link(), TwoLinkArm(TwoLinkParams(), "physical")
    assert isinstance(urdf, RobotModel) and urdf.n == 2
    for _ in range(100):
        q, dq, ddq = RNG.uniform(-math.pi, math.pi, (3, 2)) * np.array([1.0, 3.0, 3.0])[:, None]
        np.testing.assert_allclose(urdf.mass_matrix(q), arm.mass_matrix(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            urdf.coriolis_matrix(q, dq) @ dq, arm.coriolis_matrix(q, dq) @ dq, atol=1e-10
        )
        np.testing.assert_allclose(urdf.gravity_torque(q), arm.gravity_torque(q), atol=1e-10)
        np.testing.assert_allclose(urdf.bias_torque(q, dq), arm.bias_torque(q, dq), atol=1e-10)
        np.testing.assert_allclose(
            urdf.inverse_dynamics(q, dq, ddq), arm.inverse_dynamics(q, dq, ddq), atol=1e-10
        )
        tau = arm.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(urdf.forward_dynamics(q, dq, tau), ddq, atol=1e-10)


def test_shipped_urdf_holds_table_1_and_armature_carries_the_motor_inertias():
    raw = PinocchioRobot.from_urdf(two_link_urdf_path())
    np.testing.assert_allclose(raw.masses, [0.5, 1.5])
    np.testing.assert_allclose(raw.armature, [0.0, 0.0])
    arm = paper_two_link()
    np.testing.assert_allclose(arm.armature, [5.0, 5.0])
    np.testing.assert_allclose(arm.gravity, [0.0, 0.0, -9.8])
    q = np.array([0.3, -0.7])
    # J1, J2 enter only the diagonal of M.
    np.testing.assert_allclose(
        arm.mass_matrix(q)
        - PinocchioRobot.from_urdf(two_link_urdf_path(), gravity=(0, 0, -9.8)).mass_matrix(q),
        np.diag([5.0, 5.0]),
        atol=1e-12,
    )


@pytest.mark.parametrize("law", LAW_NAMES)
def test_closed_loop_urdf_plant_and_model_agree_with_the_analytic_arm(law):
    scenario = paper_scenario(controller=law).replace(**{"sim.t_final": 0.2})
    reference = simulate(scenario)
    true = paper_two_link()
    nominal = scale_inertia(true, 0.8)  # m̂ = 0.8 m: Table 1's (0.4, 1.2)
    result = single.simulate_robot(scenario, true, nominal)
    for name in ("q", "dq", "tau", "w", "d"):
        np.testing.assert_allclose(
            getattr(result, name), getattr(reference, name), rtol=0, atol=1e-9, err_msg=name
        )
    if reference.d_hat is not None:
        np.testing.assert_allclose(result.d_hat, reference.d_hat, atol=1e-9)


def test_fast_backend_equals_the_readable_loop(panda):
    scenario = _panda_scenario("stismc", t_final=0.02)
    nominal = scale_inertia(panda, 0.8)
    fast = single.simulate_robot(scenario, panda, nominal, backend="jit")
    slow = single.simulate_robot(scenario, panda, nominal, backend="python")
    for name in ("q", "dq", "tau", "w", "s", "d_hat", "d"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), atol=1e-12)
    for key, value in fast.loop_metrics.items():
        np.testing.assert_allclose(value, slow.loop_metrics[key], rtol=1e-12, atol=1e-12)


def test_door_loop_is_derived_from_the_one_loop():
    source = derive.door_source()
    assert "robot_forward_dynamics" not in source and "robot_inverse_dynamics" not in source
    assert source.count(f"yield {derive.DOOR_ABA_TRUE}") == 4
    # The acceleration-level command's inverse dynamics, and a torque-level law's nominal
    # terms (robots.dispatch.nominal_terms, inlined): gravity, bias, a column of M0 per joint.
    assert source.count(f"yield {derive.DOOR_RNEA_NOM}") == 1 + 3
    assert "nominal_terms(" not in source


def test_timings_count_every_pinocchio_call(panda):
    scenario = _panda_scenario("ctc", t_final=0.01)
    timings = single.DoorTimings()
    single.simulate_robot(scenario, panda, panda, timings=timings)
    n_steps = scenario.sim.n_steps
    assert timings.n_rnea == n_steps + 1 and timings.n_aba == 4 * n_steps + 1
    assert 0 < timings.pinocchio_s < timings.loop_s


def test_batch_equals_one_run_at_a_time(panda):
    from robosmc.sim.doors.batch import simulate_lock_step

    base = _panda_scenario("smc", t_final=0.01)
    nominal = scale_inertia(panda, 0.8)
    scenarios = [
        with_controller(base, "smc", default_gains("smc").__class__(k1=k)) for k in (2, 5)
    ]
    scenarios.append(with_controller(base, "stismc", default_gains("stismc")))
    batch = simulate_lock_step(scenarios, panda, nominal, threads=2)
    for sc, res in zip(scenarios, batch, strict=True):
        one = single.simulate_robot(sc, panda, nominal)
        np.testing.assert_allclose(res.q, one.q, atol=1e-12)
        np.testing.assert_allclose(res.tau, one.tau, atol=1e-9)


# --------------------------------------------------------------------------- identities


def test_panda_identities(panda):
    n = panda.n
    assert isinstance(panda, RobotModel) and n == 7
    for _ in range(10):
        q, dq, ddq = RNG.uniform(-1.5, 1.5, (3, n))
        m = panda.mass_matrix(q)
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0.0
        bias = panda.bias_torque(q, dq)
        np.testing.assert_allclose(bias, panda.inverse_dynamics(q, dq, np.zeros(n)), atol=1e-12)
        np.testing.assert_allclose(
            panda.gravity_torque(q),
            panda.inverse_dynamics(q, np.zeros(n), np.zeros(n)),
            atol=1e-12,
        )
        np.testing.assert_allclose(
            panda.coriolis_matrix(q, dq) @ dq + panda.gravity_torque(q), bias, atol=1e-10
        )
        tau = panda.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(m @ ddq + bias, tau, atol=1e-10)
        np.testing.assert_allclose(panda.forward_dynamics(q, dq, tau), ddq, atol=1e-9)
        # P2: dM/dt - 2C is skew-symmetric (dM/dt by central differences along dq).
        h = 1e-6
        dm = (panda.mass_matrix(q + h * dq) - panda.mass_matrix(q - h * dq)) / (2 * h)
        n_mat = dm - 2.0 * panda.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n_mat + n_mat.T, 0.0, atol=1e-6)


def test_into_methods_write_what_the_methods_return(panda):
    q, dq, x = RNG.uniform(-1, 1, (3, panda.n))
    out = np.empty(panda.n)
    panda.inverse_dynamics_into(q, dq, x, out)
    np.testing.assert_array_equal(out, panda.inverse_dynamics(q, dq, x))
    panda.forward_dynamics_into(q, dq, x, out)
    np.testing.assert_array_equal(out, panda.forward_dynamics(q, dq, x))


def test_wrong_vector_size_is_an_error(panda):
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        panda.mass_matrix(np.zeros(9))


def test_pickled_robot_rebuilds_its_own_workspace(panda):
    q = RNG.uniform(-1, 1, panda.n)
    expected = panda.mass_matrix(q)
    clone = pickle.loads(pickle.dumps(panda))
    assert clone.data is not panda.data
    np.testing.assert_array_equal(clone.mass_matrix(q), expected)
    assert clone.joint_names == panda.joint_names


def test_the_robot_keeps_a_private_model(panda):
    model = panda.model
    model.inertias[1] = pin.Inertia.Zero()
    assert panda.masses[0] > 4.0


# --------------------------------------------------------------------------- loading


def test_locking_joints_reduces_the_configuration():
    full = PinocchioRobot.from_example("panda")
    locked = PinocchioRobot.from_example("panda", lock_joints=PANDA_FINGERS)
    assert full.n == 9 and locked.n == 7
    assert locked.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    # The fingers' mass moves to the last link, nothing is lost.
    assert math.isclose(locked.masses.sum(), full.masses.sum(), rel_tol=1e-12)
    # Locked at a position: the fingers' placement changes the hand's inertia only.
    opened = PinocchioRobot.from_example(
        "panda", lock_joints={"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}
    )
    assert opened.n == 7


def test_prismatic_and_revolute_joints_are_accepted(tmp_path):
    for kind in ("revolute", "prismatic"):
        path = _write(tmp_path, f"{kind}.urdf", ONE_JOINT.format(kind=kind, limit=LIMIT))
        robot = PinocchioRobot.from_urdf(path, armature=0.1)
        assert robot.n == 1
        np.testing.assert_allclose(robot.armature, [0.1])


@pytest.mark.parametrize(
    ("make", "field", "match"),
    [
        (lambda p: PinocchioRobot.from_urdf(p / "missing.urdf"), "urdf", "not found"),
        (lambda p: PinocchioRobot.from_urdf(_write(p, "a.urdf", "<robot><link")), "urdf", "XML"),
        (
            lambda p: PinocchioRobot.from_urdf(_write(p, "b.urdf", "<sdf><model/></sdf>")),
            "urdf",
            "not <robot>",
        ),
        (
            lambda p: PinocchioRobot.from_urdf(
                _write(p, "c.urdf", ONE_JOINT.format(kind="revolute", limit=""))
            ),
            "urdf",
            "not a valid URDF model.*limits",
        ),
        (
            lambda p: PinocchioRobot.from_urdf(
                _write(p, "d.urdf", ONE_JOINT.format(kind="continuous", limit=""))
            ),
            "urdf",
            "continuous.*nq != nv",
        ),
        (
            lambda p: PinocchioRobot.from_urdf(
                _write(p, "e.urdf", ONE_JOINT.format(kind="floating", limit=""))
            ),
            "urdf",
            "floating base",
        ),
        (lambda p: PinocchioRobot.from_example("solo12"), "example", "floating-base"),
        (lambda p: PinocchioRobot.from_example("kinova"), "urdf", "nq != nv"),
        (lambda p: PinocchioRobot.from_example("pandaa"), "example", "did you mean 'panda'"),
        (
            lambda p: PinocchioRobot.from_example("panda", lock_joints=["panda_fingerjoint1"]),
            "lock_joints",
            "did you mean 'panda_finger_joint1'",
        ),
        (
            lambda p: PinocchioRobot.from_example("panda", armature=[1.0, 2.0]),
            "armature",
            "9 entries",
        ),
    ],
)
def test_bad_robots_are_refused_with_the_reason(tmp_path, make, field, match):
    with pytest.raises(ConfigError, match=match) as info:
        make(tmp_path)
    assert info.value.field == field


def test_a_floating_base_model_is_refused():
    model = pin.buildModelFromUrdf(str(two_link_urdf_path()), pin.JointModelFreeFlyer())
    with pytest.raises(ConfigError, match="floating base"):
        PinocchioRobot.from_model(model)


def test_without_pinocchio_the_core_works_and_says_what_to_install():
    code = textwrap.dedent(
        """
        import sys
        sys.modules["pinocchio"] = None  # as if not installed
        import robosmc
        from robosmc.robots.pinocchio_robot import PinocchioRobot, MissingDependencyError
        res = robosmc.simulate(robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.01}))
        try:
            PinocchioRobot.from_example("panda")
        except MissingDependencyError as exc:
            print("MISSING:", exc)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "MISSING:" in out.stdout and "robosmc[robots]" in out.stdout
    assert issubclass(MissingDependencyError, ImportError)


# --------------------------------------------------------------------------- uncertainty


def test_scale_inertia_scales_every_mass_and_inertia(panda):
    nominal = scale_inertia(panda, 0.8)
    np.testing.assert_allclose(nominal.masses, 0.8 * panda.masses, rtol=1e-15)
    np.testing.assert_allclose(
        nominal.inertial_parameters(), 0.8 * panda.inertial_parameters(), rtol=1e-14, atol=1e-18
    )
    q, dq = RNG.uniform(-1, 1, (2, panda.n))
    np.testing.assert_allclose(nominal.mass_matrix(q), 0.8 * panda.mass_matrix(q), atol=1e-14)
    np.testing.assert_allclose(
        nominal.bias_torque(q, dq), 0.8 * panda.bias_torque(q, dq), atol=1e-12
    )
    # Motor inertia is not a link's: it stays.
    arm = paper_two_link()
    np.testing.assert_allclose(scale_inertia(arm, 0.8).armature, arm.armature)


def test_scale_inertia_of_the_paper_arm_gives_table_1_nominal():
    q, dq = RNG.uniform(-1, 1, (2, 2))
    nominal = scale_inertia(TwoLinkArm(), 0.8)
    expected = TwoLinkArm(TwoLinkParams.paper_nominal())
    np.testing.assert_allclose(nominal.mass_matrix(q), expected.mass_matrix(q), atol=1e-14)
    urdf_nominal = scale_inertia(paper_two_link(), 0.8)
    np.testing.assert_allclose(
        urdf_nominal.bias_torque(q, dq), expected.bias_torque(q, dq), atol=1e-12
    )


def test_random_perturbation_is_seeded_and_within_bounds(panda):
    a = random_perturbation(panda, 0.7, 1.3, seed=7)
    b = random_perturbation(panda, 0.7, 1.3, seed=7)
    c = random_perturbation(panda, 0.7, 1.3, seed=8)
    np.testing.assert_array_equal(a.masses, b.masses)
    assert not np.array_equal(a.masses, c.masses)
    ratio = a.masses / panda.masses
    assert np.all((ratio >= 0.7) & (ratio <= 1.3))
    factors = draw_factors(panda.n, 0.7, 1.3, seed=7)
    np.testing.assert_allclose(ratio, factors, rtol=1e-14)
    np.testing.assert_allclose(
        a.inertial_parameters(), factors[:, None] * panda.inertial_parameters(), atol=1e-15
    )
    rng = np.random.default_rng(3)
    d = random_perturbation(panda, 0.9, 1.1, rng=rng)
    assert np.all(np.abs(d.masses / panda.masses - 1.0) <= 0.1 + 1e-15)
    with pytest.raises(ValueError, match="exactly one"):
        random_perturbation(panda, 0.9, 1.1)
    with pytest.raises(ValueError, match="low <= high"):
        random_perturbation(panda, 1.1, 0.9, seed=0)
    with pytest.raises(ValueError, match="> 0"):
        scale_inertia(panda, 0.0)


# --------------------------------------------------------------------------- scenario files


def _panda_file_dict(**robot):
    return {
        "name": "p",
        "robot": {"kind": "example", "example": "panda", "lock_joints": list(PANDA_FINGERS)}
        | robot,
        "controller": {"name": "ctc", "kp": 100.0, "kv": 20.0},
        "reference": {"kind": "sinusoid", "offset": [0.0] * 7, "terms": [[[0.1, 1.0, 0.0]]] * 7},
        "disturbance": {"terms": [[[0.1, 1.0, 0.0]]] * 7},
        "initial": {"q0": [0.0] * 7, "dq0": [0.0] * 7},
        "sim": {"t_final": 0.01},
    }


def test_scenario_dict_builds_a_seven_joint_scenario():
    scenario = scenario_from_dict(_panda_file_dict())
    assert robot_dof(scenario.robot) == 7 and scenario.controller.name == "ctc"
    true, nominal = build_robots(scenario.robot)
    np.testing.assert_allclose(nominal.masses, 0.8 * true.masses)


def _as_urdf(robot: dict, **fields) -> None:
    """The robot table of a URDF robot: ``example`` goes (it is no field of that kind)."""
    del robot["example"]
    robot.update(kind="urdf", **fields)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["reference"].update(offset=[0.0] * 6), "reference.offset"),
        (lambda d: d["controller"].update(kp=[1.0, 2.0]), "controller"),
        (lambda d: d["initial"].update(q0=[0.0] * 9), "initial.q0"),
        (lambda d: d["robot"].update(lock_joints=["nope"]), "robot.lock_joints"),
        (lambda d: d["robot"].update(exampel="panda"), "robot.exampel"),
        (lambda d: d["robot"].update(kind="urdf", urdf="/no/such.urdf"), "robot.example"),
        (lambda d: _as_urdf(d["robot"], urdf="/no/such.urdf"), "robot.urdf"),
        (lambda d: _as_urdf(d["robot"]), "robot.urdf"),
        (lambda d: d["robot"].update(nominal="guess"), "robot.nominal"),
    ],
)
def test_bad_scenario_input_names_the_field(change, field):
    data = _panda_file_dict()
    change(data)
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(data)
    assert info.value.field == field


def test_cli_exit_code_2_on_bad_input(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nothing.toml"), "--out", str(tmp_path / "o")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('[robot]\nkind = "example"\nexample = "panda"\nlock_joints = ["x"]\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "robosmc: error: robot.lock_joints: unknown joint 'x'" in err
    assert not (tmp_path / "o").exists()


def test_run_command_on_the_panda_example_compares_four_laws(tmp_path):
    import tomllib
    from pathlib import Path

    from robosmc.config import dump_toml, load_run_file

    example = Path(__file__).resolve().parent.parent / "examples" / "panda.toml"
    data = tomllib.loads(example.read_text())
    data["sim"]["t_final"] = 0.05
    path = tmp_path / "panda.toml"
    path.write_text(dump_toml(data))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"metrics.json", "metrics.csv", "report.md", "scenario.toml"} <= names
    assert {"tracking.png", "errors.png", "torque.png", "estimate.png"} <= names
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 7
    assert {r.split(",")[0] for r in rows[1:]} == {"ctc", "smc", "ntsmc", "stismc"}
    again = load_run_file(out / "scenario.toml")
    assert again.scenario == load_run_file(path).scenario
    assert set(again.compare) == {"ctc", "smc", "ntsmc", "stismc"}

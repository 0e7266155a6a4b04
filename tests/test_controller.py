"""robosmc.Controller: the law stepped by an outside loop equals the simulator's own loop.

The harness below is the project's plant written out in Python: the sensor's and the
actuator's stages of :func:`robosmc.sim.control_step.split_stages` around the controller, RK4
under the zero-order hold on the scenario's grid, the external torque at the stage times
and friction at each stage's velocity (docs/model.md §4, §7), the robot's own forward
dynamics. Stepping a :class:`~robosmc.controller.Controller` in it reproduces
:func:`robosmc.simulate` to 1e-12.
"""

from __future__ import annotations

import math
import os
import tracemalloc

import numpy as np
import pytest

import robosmc
from robosmc.config import (
    ControllerConfig,
    DisturbanceConfig,
    ExampleRobot,
    InitialConfig,
    ReferenceConfig,
    Scenario,
    SimConfig,
    dump_toml,
)
from robosmc.control.laws import LAW_NAMES, LAWS, default_gains
from robosmc.controller import Controller
from robosmc.disturbances import external_torque
from robosmc.references import paper_reference
from robosmc.rng import rng_state
from robosmc.robots.build import build_robots
from robosmc.sim.kernel_io import pack
from robosmc.sim.stages import ACTUATOR_ROWS, SENSOR_ROWS, actuate, friction_sub, measure

ESTIMATOR_OF = dict(zip(LAW_NAMES, ("exact", "difference", "filtered", "levant"), strict=True))
TOL = 1e-12


def closed_loop(scenario: Scenario, ctrl: Controller) -> dict[str, np.ndarray]:
    """The scenario's run with ``ctrl`` as its controller, every sample recorded."""
    plant = build_robots(scenario.robot)[0]
    inp = pack(scenario, robots=(plant, plant))
    n, dt, n_steps, every = inp.n, inp.grid.dt, inp.grid.n_steps, inp.grid.control_every
    t_control = dt * every
    sensor, actuator = ctrl.stages.sensor, ctrl.stages.actuator
    fr, has_friction = inp.plant.friction, inp.plant.has_friction
    terms = inp.signals.dist_terms
    rng = rng_state(inp.seed)
    sens, act = np.zeros((SENSOR_ROWS, n)), np.zeros((ACTUATOR_ROWS, n))
    qm, dqm, tau = np.zeros(n), np.zeros(n), np.zeros(n)
    q, dq = inp.plant.q0.copy(), inp.plant.dq0.copy()
    out: dict[str, list] = {"q": [], "tau": [], "s": [], "d_hat": []}

    def accel(x, v, t_ext):
        u = tau + t_ext
        if has_friction:
            friction_sub(fr, v, u)
        return plant.forward_dynamics(x, v, u)

    for k in range(n_steps + 1):
        t = k * dt
        if k % every == 0:
            c = k // every
            measure(sensor, c == 0, t_control, q, dq, rng, sens, qm, dqm)
            if k == 0:
                ctrl.reset(t, qm, dqm)
            command = ctrl.step(t, qm, dqm)
            actuate(actuator, c == 0, command, act, tau)
        out["q"].append(q.copy())
        out["tau"].append(tau.copy())
        out["s"].append(None if ctrl.s is None else ctrl.s.copy())
        out["d_hat"].append(None if ctrl.d_hat is None else ctrl.d_hat.copy())
        if k == n_steps:
            break
        h = 0.5 * dt
        ext0 = external_torque(terms, k * dt)
        ext_half = external_torque(terms, (k + 0.5) * dt)
        ext_next = external_torque(terms, (k + 1) * dt)
        a1 = accel(q, dq, ext0)
        dq2 = dq + h * a1
        a2 = accel(q + h * dq, dq2, ext_half)
        dq3 = dq + h * a2
        a3 = accel(q + h * dq2, dq3, ext_half)
        dq4 = dq + dt * a3
        a4 = accel(q + dt * dq3, dq4, ext_next)
        q = q + dt / 6.0 * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4)
        dq = dq + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return {k: None if v[0] is None else np.array(v) for k, v in out.items()}


def assert_reproduces(scenario: Scenario, res: robosmc.SimResult) -> None:
    ours = closed_loop(scenario, Controller.from_scenario(scenario))
    assert not res.diverged
    for name in ("q", "tau", "s", "d_hat"):
        theirs = getattr(res, name)
        if theirs is None:
            assert ours[name] is None, name
            continue
        scale = max(1.0, float(np.max(np.abs(theirs))))
        np.testing.assert_allclose(ours[name], theirs, rtol=0, atol=TOL * scale, err_msg=name)


def two_link(law: str, **overrides) -> Scenario:
    """A short paper run with every stage of each side of the controller on."""
    fields = {
        "sim.t_final": 0.05,
        "sim.control_every": 4,
        "sim.tau_max": [60.0, 40.0],  # binds at the start
        "noise.q_std": 1e-4,
        "noise.dq_std": 1e-3,
        "noise.seed": 3,
        "sensing.encoder_counts": 1 << 16,
        "sensing.delay": 1,
        "sensing.dq_estimator": ESTIMATOR_OF[law],
        "actuation.delay": 1,
        "actuation.rate_limit": 2e4,
        "friction.viscous": 0.2,
        "friction.coulomb": 0.3,
    }
    return robosmc.paper_scenario(law).replace(**{**fields, **overrides})


@pytest.mark.parametrize("law", LAW_NAMES)
def test_controller_reproduces_simulate_two_link(law):
    sc = two_link(law)
    assert_reproduces(sc, robosmc.simulate(sc, backend="python"))


def test_controller_reproduces_simulate_with_a_motor_lag():
    # The motor lag is the plant's; without a binding limit the split is exact.
    sc = two_link("stismc", **{"sim.tau_max": None, "actuation.motor_tc": 0.005})
    assert_reproduces(sc, robosmc.simulate(sc, backend="python"))


def test_controller_reproduces_the_compiled_loop():
    # The options of tests/test_paths.py, whose compiled kernel this reuses; the motor lag
    # with a limit that never binds.
    sc = robosmc.paper_scenario("stismc", model="paper_literal").replace(
        **{
            "sim.t_final": 0.05,
            "sim.control_every": 4,
            "sim.tau_max": [1e3, 1e3],
            "sim.tau_filter_tc": 0.005,
            "noise.q_std": 1e-4,
            "noise.dq_std": 1e-3,
            "noise.seed": 3,
        }
    )
    assert_reproduces(sc, robosmc.simulate(sc))


def panda_scenario(law: str) -> Scenario:
    pytest.importorskip("pinocchio")
    from robosmc.robots.pinocchio_robot import PANDA_FINGERS

    q_ready = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
    terms = tuple(((0.3, 1.0 + 0.1 * i, 0.0),) for i in range(7))
    dist = tuple(((0.5, 1.0, 0.1 * i), (0.1, 200 * math.pi, 0.0)) for i in range(7))
    sc = Scenario(
        name="panda-controller",
        robot=ExampleRobot(example="panda", lock_joints=PANDA_FINGERS, g=9.81),
        controller=ControllerConfig(law, default_gains(law)),
        reference=ReferenceConfig("sinusoid", q_ready, terms),
        disturbance=DisturbanceConfig(terms=dist),
        initial=InitialConfig(tuple(x + 0.05 for x in q_ready), (0.0,) * 7),
        sim=SimConfig(t_final=0.02, dt=1e-4, control_every=2, tau_max=(60.0,) * 7),
    )
    return sc.replace(
        **{
            "noise.q_std": 1e-4,
            "noise.dq_std": 1e-3,
            "sensing.delay": 1,
            "sensing.dq_estimator": ESTIMATOR_OF[law],
            "actuation.rate_limit": 5e4,
        }
    )


@pytest.mark.parametrize("law", LAW_NAMES)
def test_controller_reproduces_simulate_panda(law):
    sc = panda_scenario(law)
    assert_reproduces(sc, robosmc.simulate(sc))


def _run(ctrl: Controller, q: np.ndarray, times) -> np.ndarray:
    return np.array([ctrl.step(t, q + 0.01 * t, -q * t).copy() for t in times])


def test_snapshot_restores_the_continuation_exactly():
    sc = two_link("stismc")
    ctrl = Controller.from_scenario(sc)
    q0 = np.array(sc.initial.q0)
    dt = ctrl.control_period
    ctrl.reset(0.0, q0, np.zeros(2))
    _run(ctrl, q0, [k * dt for k in range(20)])
    snap = ctrl.state
    ahead = _run(ctrl, q0, [k * dt for k in range(20, 40)])
    snap_again = ctrl.state
    ctrl.set_state(snap)
    np.testing.assert_array_equal(_run(ctrl, q0, [k * dt for k in range(20, 40)]), ahead)
    np.testing.assert_array_equal(ctrl.state, snap_again)
    # A fresh controller continues from a snapshot as the original did.
    other = Controller.from_scenario(sc)
    other.set_state(snap)
    np.testing.assert_array_equal(_run(other, q0, [k * dt for k in range(20, 40)]), ahead)
    # The snapshot is a copy.
    snap[:] = np.nan
    assert np.all(np.isfinite(ctrl.state))


def test_the_same_torque_for_any_layout_of_the_input():
    sc = two_link("smc")
    a, b = Controller.from_scenario(sc), Controller.from_scenario(sc)
    q, dq = np.array([1.0, 1.5]), np.array([0.1, -0.2])
    strided = np.zeros((2, 4))
    strided[0, ::2], strided[1, ::2] = q, dq
    a.reset(0.0, q, dq)
    b.reset(0.0, list(q), tuple(dq))
    for k in range(5):
        t = k * a.control_period
        np.testing.assert_array_equal(a.step(t, q, dq), b.step(t, strided[0, ::2], [*dq]))


def test_views_and_what_each_law_has():
    assert robosmc.Controller is Controller
    for law in LAW_NAMES:
        ctrl = Controller.from_scenario(robosmc.paper_scenario(law))
        record = LAWS[law]
        assert (ctrl.s is not None) == record.has_sliding_variable
        assert (ctrl.d_hat is not None) == record.has_estimate
    q, dq = np.array([1.0, 1.5]), np.zeros(2)
    ctrl.reset(0.0, q, dq)
    tau = ctrl.step(0.0, q, dq)
    assert tau is ctrl.step(ctrl.control_period, q, dq) is ctrl.tau
    with pytest.raises(ValueError):
        tau[0] = 1.0
    # The views are the step's: the reference at t, w, and tau from the nominal model.
    t = ctrl.control_period
    q_ref, _, ddq_ref = paper_reference()(t)
    np.testing.assert_allclose(ctrl.q_ref, q_ref, rtol=0, atol=1e-15)
    nominal = ctrl.nominal.inverse_dynamics(q, dq, ddq_ref + ctrl.w)
    np.testing.assert_allclose(ctrl.tau, nominal, rtol=1e-13)


def test_from_a_scenario_file(tmp_path):
    sc = two_link("ntsmc")
    path = tmp_path / "run.toml"
    path.write_text(dump_toml(sc.to_dict()))
    a, b = Controller.from_scenario(sc), Controller.from_scenario(path)
    q, dq = np.array([1.0, 1.5]), np.zeros(2)
    a.reset(0.0, q, dq)
    b.reset(0.0, q, dq)
    np.testing.assert_array_equal(a.step(0.0, q, dq), b.step(0.0, q, dq))


def test_bad_use_is_refused_and_changes_nothing():
    ctrl = Controller.from_scenario(two_link("stismc"))
    q, dq = np.array([1.0, 1.5]), np.zeros(2)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(0.0, q, dq)
    with pytest.raises(ValueError, match=r"^q must have size 2"):
        ctrl.reset(0.0, np.zeros(3), dq)
    with pytest.raises(ValueError, match=r"^dq must be finite"):
        ctrl.reset(0.0, q, np.array([0.0, np.inf]))
    ctrl.reset(0.0, q, dq)
    ctrl.step(0.0, q, dq)
    before = ctrl.state
    dt = ctrl.control_period
    bad = [
        ((dt, np.zeros(3), dq), "^q must have size 2"),
        ((dt, q, np.zeros((2, 1))), "^dq must have size 2"),
        ((dt, np.array([np.nan, 0.0]), dq), "^q must be finite"),
        ((dt, q, np.array([0.0, -np.inf])), "^dq must be finite"),
        ((0.0, q, dq), "^t must increase"),
        ((-dt, q, dq), "^t must increase"),
        ((np.nan, q, dq), "^t must be finite"),
    ]
    for args, message in bad:
        with pytest.raises(ValueError, match=message):
            ctrl.step(*args)
        np.testing.assert_array_equal(ctrl.state, before)
    with pytest.raises(ValueError, match=r"^state must be"):
        ctrl.set_state(before[:-1])
    with pytest.raises(TypeError, match=r"^scenario must be"):
        Controller("paper.toml")  # type: ignore[arg-type]


def test_a_step_allocates_nothing():
    ctrl = Controller.from_scenario(two_link("stismc"))
    q, dq = np.array([1.0, 1.5]), np.zeros(2)
    ctrl.reset(0.0, q, dq)
    dt = ctrl.control_period
    times = [k * dt for k in range(1, 2001)]
    more = [k * dt for k in range(2001, 2101)]
    out = ctrl.step(0.0, q, dq)
    # What the calls allocate from robosmc, numba and numpy, or here: not what another
    # thread of the process (a test runner's, a cluster's left by an earlier test) does.
    ours = [
        tracemalloc.Filter(True, f"*{os.sep}{package}{os.sep}*")
        for package in ("robosmc", "numba", "numpy")
    ] + [tracemalloc.Filter(True, __file__)]
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot().filter_traces(ours)
        for t in times:
            ctrl.step(t, q, dq)
        after = tracemalloc.take_snapshot().filter_traces(ours)
        tracemalloc.reset_peak()
        start, _ = tracemalloc.get_traced_memory()
        for t in more:
            ctrl.step(t, q, dq)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # Nothing kept, and at any time no more than the call's own argument tuple.
    kept = sum(stat.size_diff for stat in after.compare_to(before, "filename"))
    assert abs(kept) < 256
    assert peak - start < 1024
    assert ctrl.step(more[-1] + dt, q, dq) is out


class _DuckArm:
    """A nominal model known only by ``n`` and ``inverse_dynamics_into`` (a MuJoCo model,
    say): here the analytic arm's own Python path."""

    def __init__(self, arm):
        self.n, self._arm = arm.n, arm

    def inverse_dynamics_into(self, q, dq, ddq, out):
        out[:] = self._arm.inverse_dynamics(q, dq, ddq)


def test_any_nominal_with_inverse_dynamics_into():
    sc = two_link("stismc")
    compiled = Controller.from_scenario(sc)
    duck = Controller.from_scenario(sc, nominal=_DuckArm(compiled.nominal))
    q, dq = np.array([1.0, 1.5]), np.array([0.1, -0.2])
    for ctrl in (compiled, duck):
        ctrl.reset(0.0, q, dq)
    for k in range(10):
        t = k * compiled.control_period
        np.testing.assert_allclose(
            duck.step(t, q, dq), compiled.step(t, q, dq), rtol=1e-14, atol=1e-12
        )
    with pytest.raises(TypeError, match=r"^nominal must be"):
        Controller.from_scenario(sc, nominal=object())


# --------------------------------------------------------------------------- the guard

OVERFLOWS = [
    (np.full(2, 1e200), np.full(2, 1e200)),  # finite, but e² and dq² overflow: NaN
    (np.array([1e100, 1.5]), np.zeros(2)),  # finite, but a torque of -inf
]


def _started(sc: Scenario, steps: int = 5) -> tuple[Controller, np.ndarray, np.ndarray]:
    ctrl = Controller.from_scenario(sc)
    q, dq = np.array(sc.initial.q0), np.zeros(len(sc.initial.q0))
    ctrl.reset(0.0, q, dq)
    for k in range(steps):
        ctrl.step(k * ctrl.control_period, q, dq)
    return ctrl, q, dq


@pytest.mark.parametrize("law", LAW_NAMES)
@pytest.mark.parametrize("tau_max", [None, [60.0, 40.0]], ids=["free", "clipped"])
def test_an_overflow_inside_the_law_is_refused_and_undone(law, tau_max):
    from robosmc.errors import NonFiniteTorque

    sc = robosmc.paper_scenario(law).replace(**{"sim.tau_max": tau_max})
    ctrl, q, dq = _started(sc)
    twin, _, _ = _started(sc)
    before, tau, t = ctrl.state, ctrl.tau.copy(), 5 * ctrl.control_period
    for q_bad, dq_bad in OVERFLOWS:
        with pytest.raises(NonFiniteTorque) as info:
            ctrl.step(t, q_bad, dq_bad)
        err = info.value
        assert not np.all(np.isfinite(err.value)), err  # names what is not finite
        assert str(err).startswith(f"{err.quantity} = [") and "\n" not in str(err)
        assert f"q = {q_bad.tolist()}" in str(err) and f"t = {t!r}" in str(err)
        # Clipped to tau_max an infinite torque is finite: the command before the limit is not.
        assert err.quantity in (("tau",) if tau_max is None else ("tau", "tau_cmd"))
        np.testing.assert_array_equal(ctrl.state, before)  # undone: nothing changed
        np.testing.assert_array_equal(ctrl.tau, tau)  # the torque is the previous step's
    # The same time again, and the continuation of a controller never asked.
    for k in range(5, 10):
        t = k * ctrl.control_period
        np.testing.assert_array_equal(ctrl.step(t, q, dq), twin.step(t, q, dq))


def test_an_overflow_in_the_nominal_model_is_refused_and_undone():
    """Outside the kernel (Pinocchio's rnea, any inverse_dynamics_into): the second kernel
    checks the torque, and the sample is undone as in the first."""
    from robosmc.errors import NonFiniteTorque

    exact = {"sensing.dq_estimator": "exact", "sensing.delay": 0}  # dq as it is given
    sc = panda_scenario("stismc").replace(**exact)
    ctrl, q, dq = _started(sc)
    assert ctrl._control.rnea is not None  # the engine's side of the controller
    before, t = ctrl.state, 5 * ctrl.control_period
    # dq = 1e160: the law's command is finite, rnea's dq² is not.
    for q_bad, dq_bad in ((q, np.full(7, 1e160)), (np.full(7, 1e200), np.full(7, 1e200))):
        with pytest.raises(NonFiniteTorque, match=r"^tau = \[nan, ") as info:
            ctrl.step(t, q_bad, dq_bad)
        assert info.value.quantity == "tau"
        np.testing.assert_array_equal(ctrl.state, before)
    assert np.all(np.isfinite(ctrl.step(t, q, dq)))


class _BadArm(_DuckArm):
    """A nominal model that answers NaN, or raises, where told to."""

    mode = "ok"

    def inverse_dynamics_into(self, q, dq, ddq, out):
        if self.mode == "raise":
            raise ZeroDivisionError("the model's own failure")
        super().inverse_dynamics_into(q, dq, ddq, out)
        if self.mode == "nan":
            out[0] = np.nan


def test_a_nominal_model_that_fails_changes_nothing():
    from robosmc.errors import NonFiniteTorque

    sc = two_link("smc")
    arm = _BadArm(Controller.from_scenario(sc).nominal)
    ctrl = Controller.from_scenario(sc, nominal=arm)
    q, dq = np.array(sc.initial.q0), np.zeros(2)
    ctrl.reset(0.0, q, dq)
    ctrl.step(0.0, q, dq)
    before, t = ctrl.state, ctrl.control_period
    arm.mode = "nan"
    with pytest.raises(NonFiniteTorque, match=r"^tau = \[nan, "):
        ctrl.step(t, q, dq)
    np.testing.assert_array_equal(ctrl.state, before)
    arm.mode = "raise"
    with pytest.raises(ZeroDivisionError):
        ctrl.step(t, q, dq)
    np.testing.assert_array_equal(ctrl.state, before)
    arm.mode = "ok"
    assert np.all(np.isfinite(ctrl.step(t, q, dq)))


def test_a_snapshot_is_checked_before_it_is_restored():
    from robosmc.controller import state_size

    sc = two_link("stismc")
    ctrl, q, dq = _started(sc)
    good = ctrl.state
    other_law, _, _ = _started(two_link("smc"))
    assert other_law.state.shape == good.shape  # the same size: only its tag tells
    nan_entry = good.copy()
    nan_entry[3] = np.nan
    counters = good.copy()
    counters[-5] = 0.5  # the "reset done" flag
    bad = [
        (np.full_like(good, np.nan), r"^state must be finite, got nan at index 0"),
        (nan_entry, r"^state must be finite, got nan at index 3 \(1 of "),
        (other_law.state, r"^state must be a snapshot of a 'stismc' controller.*'smc'"),
        (np.zeros_like(good), r"^state must be a snapshot of a 'stismc' controller.*tag 0.0"),
        (counters, r"^state must be a snapshot from Controller.state, got the counters"),
        (np.zeros(state_size(7)), r"^state must be .*\(a controller of n = 7\)"),
        (good.astype(np.float32), r"^state must be a float64 array"),
        (good[None], r"^state must be a float64 array"),
    ]
    t = 5 * ctrl.control_period
    expected = _started(sc)[0].step(t, q, dq).copy()
    for snapshot, message in bad:
        with pytest.raises(ValueError, match=message):
            ctrl.set_state(snapshot)
        np.testing.assert_array_equal(ctrl.state, good)
    np.testing.assert_array_equal(ctrl.step(t, q, dq), expected)
    # A snapshot taken before any reset restores a controller that must be reset.
    fresh = Controller.from_scenario(sc)
    fresh.set_state(Controller.from_scenario(sc).state)
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step(0.0, q, dq)


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda c, q, dq: c.step(1e-4, [True, False], dq), TypeError, r"^q must hold real"),
        (lambda c, q, dq: c.step(1e-4, np.array([1, 0], bool), dq), TypeError, r"^q must hold"),
        (lambda c, q, dq: c.step(1e-4, [True, 1.5], dq), TypeError, r"^q must hold real"),
        (lambda c, q, dq: c.step(1e-4, q + 0j, dq), TypeError, r"^q must hold real.*complex"),
        (lambda c, q, dq: c.step(1e-4, q, ["0", "0"]), TypeError, r"^dq must hold real"),
        (lambda c, q, dq: c.step(1e-4, [1.0, [1.5]], dq), ValueError, r"^q must be a vector"),
        (lambda c, q, dq: c.step("0.0005", q, dq), TypeError, r"^t must be a real.*'0.0005'"),
        (lambda c, q, dq: c.step(None, q, dq), TypeError, r"^t must be a real number.*None"),
        (lambda c, q, dq: c.step(1e-4 + 0j, q, dq), TypeError, r"^t must be a real"),
        (lambda c, q, dq: c.step(np.nan, q, dq), ValueError, r"^t must be finite, got nan"),
        (lambda c, q, dq: c.step(1e-4, [np.nan, 1.0], dq), ValueError, r"^q must be .*\[nan, "),
        (lambda c, q, dq: c.reset(True, q, dq), TypeError, r"^t must be a real number.*True"),
        (lambda c, q, dq: c.reset(np.True_, q, dq), TypeError, r"^t must be a real number"),
        (lambda c, q, dq: c.reset(0.0, q.astype(complex), dq), TypeError, r"^q must hold"),
        (lambda c, q, dq: c.reset(0.0, q, [np.inf, 0]), ValueError, r"^dq must be .*\[inf, "),
    ],
)
def test_arguments_that_are_not_real_numbers_are_named(call, error, message):
    ctrl, q, dq = _started(two_link("stismc"), steps=1)
    before = ctrl.state
    with pytest.raises(error, match=message):
        call(ctrl, q, dq)
    np.testing.assert_array_equal(ctrl.state, before)
    # Real numbers of any numeric type are taken.
    ctrl.step(np.float32(2e-4), [1, 2], np.zeros(2, np.float32))
    ctrl.reset(0, q.astype(np.float32), (0, 0))


def test_a_two_link_nominal_given_explicitly_is_the_default_one():
    """The documented ``nominal=TwoLinkArm(...)`` (compiled in) steps as the default."""
    sc = robosmc.paper_scenario("stismc")
    nominal = build_robots(sc.robot)[1]
    assert type(nominal).__name__ == "TwoLinkArm"
    a, b = Controller(sc), Controller(sc, nominal=nominal)
    q, dq = np.array(sc.initial.q0), np.array(sc.initial.dq0)
    for c in (a, b):
        c.reset(0.0, q, dq)
    period = sc.sim.dt * sc.sim.control_every
    for k in range(5):
        np.testing.assert_array_equal(a.step(k * period, q, dq), b.step(k * period, q, dq))
    with pytest.raises(TypeError, match=r"^nominal must be a robot"):
        Controller(sc, nominal=object())

"""The hardware stages of the loop (docs/model.md §7, docs/hardware.md).

The stage functions of :mod:`robosmc.sim.stages` are driven directly (plain Python) for
their defining properties; whole runs check that every path gives the same numbers with
every stage on, using the kernels the batch tests compile anyway (the proposed law, noise,
limits, filter and hardware stages all on). Then the kernels compiled for some stages only,
and the lanes' vectorization, read from the assembly of kernels compiled afresh. These are
here, in a file of many tests, because the test runner hands out its files by their number
of tests: a file of two long tests ran last, on one worker, while the other had finished.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import robosmc
from _batch_scenarios import mixed as _mixed
from robosmc.cli import main
from robosmc.config import MAX_DELAY
from robosmc.errors import ConfigError
from robosmc.robots.build import build_robots
from robosmc.sim.batch import F_FRICTION, F_HARDWARE, F_LONG_DELAY, features_of
from robosmc.sim.kernel_io import pack, stack_inputs
from robosmc.sim.stages import (
    ACTUATOR_ROWS,
    DQ_DIFFERENCE,
    DQ_LEVANT,
    SENSOR_ROWS,
    SHORT_DELAY,
    SHORT_ROWS,
    actuate,
    friction_torque,
    lowpass_gain,
    lowpass_step,
    measure,
)

# Every stage on, each with a value that matters over a short run.
HARDWARE = {
    "sensing.encoder_counts": [4096, 2048],
    "sensing.delay": 2,
    "sensing.dq_estimator": "levant",
    "sensing.levant_lipschitz": 200.0,
    "actuation.delay": 1,
    "actuation.motor_tc": 2e-3,
    "actuation.rate_limit": 4000.0,
    "friction.viscous": [0.4, 0.2],
    "friction.coulomb": 0.3,
    "friction.breakaway": 0.6,
    "noise.q_std": 1e-5,
    "noise.dq_std": 1e-4,
    "sim.tau_max": [150.0, 60.0],
}


def hardware_scenario(t_final: float = 0.05, **extra) -> robosmc.Scenario:
    return robosmc.paper_scenario().replace(**{"sim.t_final": t_final, **HARDWARE, **extra})


def _sensing(**overrides):
    """The packed Sensing record of the paper's run with ``overrides``, and T_c."""
    inp = pack(robosmc.paper_scenario().replace(**overrides))
    return inp.sensing, inp.grid.dt * inp.grid.control_every


def _drive(sensing, t_control, q_seq, dq_seq=None):
    """Run :func:`measure` over the control samples of ``q_seq`` (C, n): (qm, dqm) (C, n)."""
    n = q_seq.shape[1]
    dq_seq = np.zeros_like(q_seq) if dq_seq is None else dq_seq
    sens, rng = np.zeros((SENSOR_ROWS, n)), np.zeros(6, dtype=np.int64)
    qm, dqm = np.zeros_like(q_seq), np.zeros_like(q_seq)
    for c in range(q_seq.shape[0]):
        measure(sensing, c == 0, t_control, q_seq[c], dq_seq[c], rng, sens, qm[c], dqm[c])
    return qm, dqm


# --------------------------------------------------------------------------- stages


def test_encoder_is_a_staircase_of_its_resolution():
    sensing, t_control = _sensing(**{"sensing.encoder_counts": [1000, 360]})
    r = 2 * np.pi / np.array([1000, 360])
    q = np.stack([np.linspace(-0.1, 0.1, 2001), np.linspace(0.3, 0.5, 2001)], axis=1)
    qm, _ = _drive(sensing, t_control, q)
    steps = qm / r
    np.testing.assert_allclose(steps, np.round(steps), rtol=0, atol=1e-9)
    assert np.all(np.abs(qm - q) <= r / 2 * (1 + 1e-12))
    for j in range(2):
        jumps = np.diff(qm[:, j])
        jumps = jumps[jumps != 0]
        np.testing.assert_allclose(jumps, r[j], rtol=1e-12)
        assert len(jumps) >= 5


@pytest.mark.parametrize("delay", [0, 1, 3, MAX_DELAY])
def test_a_measurement_delay_shifts_by_whole_control_samples(delay):
    sensing, t_control = _sensing(**{"sensing.delay": delay})
    rng = np.random.default_rng(delay)
    q, dq = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    qm, dqm = _drive(sensing, t_control, q, dq)
    np.testing.assert_array_equal(qm[delay:], q[: 30 - delay])
    np.testing.assert_array_equal(dqm[delay:], dq[: 30 - delay])
    np.testing.assert_array_equal(qm[:delay], np.broadcast_to(q[0], (delay, 2)))
    # The delay lines a batch shifts and reads when every delay is short: the same samples.
    if delay <= SHORT_DELAY:
        short = _drive(sensing._replace(rows=SHORT_ROWS), t_control, q, dq)
        np.testing.assert_array_equal(short[0], qm)
        np.testing.assert_array_equal(short[1], dqm)


@pytest.mark.parametrize("delay", [0, 2, MAX_DELAY])
def test_an_actuation_delay_shifts_the_command(delay):
    inp = pack(robosmc.paper_scenario().replace(**{"actuation.delay": delay}))
    cmd = np.random.default_rng(1).normal(size=(25, 2))
    act, tau, out = np.zeros((ACTUATOR_ROWS, 2)), np.zeros(2), np.zeros((25, 2))
    for c in range(25):
        actuate(inp.actuation, c == 0, cmd[c], act, tau)
        out[c] = tau
    np.testing.assert_array_equal(out[delay:], cmd[: 25 - delay])
    np.testing.assert_array_equal(out[:delay], np.broadcast_to(cmd[0], (delay, 2)))


def test_the_difference_estimator_is_the_backward_difference():
    sensing, t_control = _sensing(**{"sensing.dq_estimator": "difference"})
    assert sensing.dq_weights[DQ_DIFFERENCE] == 1.0
    q = np.random.default_rng(2).normal(size=(20, 2))
    qm, dqm = _drive(sensing, t_control, q)
    np.testing.assert_array_equal(qm, q)
    np.testing.assert_array_equal(dqm[0], 0.0)
    np.testing.assert_array_equal(dqm[1:], (q[1:] - q[:-1]) / t_control)


def test_the_low_pass_is_3_db_down_at_its_cutoff():
    """Driven at f_c, the steady-state gain is the discrete filter's exact gain
    a / |1 - (1 - a) e^{-i w T}|, which is 1/sqrt(2) to O(w T) (backward Euler)."""
    t_control, cutoff = 1e-4, 50.0
    a = lowpass_gain(t_control, cutoff)
    theta = 2 * np.pi * cutoff * t_control
    exact = a / abs(1 - (1 - a) * np.exp(-1j * theta))
    k = np.arange(round(20 / (cutoff * t_control)))  # 20 periods
    x = np.sin(theta * k)
    y = np.empty_like(x)
    y[0] = x[0]
    for i in range(1, len(x)):
        y[i] = lowpass_step(y[i - 1], x[i], a)
    tail = k >= len(k) // 2  # the transient, exp(-a k), is gone by 1e-50
    basis = np.stack([np.sin(theta * k[tail]), np.cos(theta * k[tail])], axis=1)
    coef = np.linalg.lstsq(basis, y[tail], rcond=None)[0]
    assert math.hypot(*coef) == pytest.approx(exact, rel=1e-9)
    assert abs(exact - 1 / math.sqrt(2)) < theta


def test_levant_differentiator_converges_on_a_cubic():
    """f = t^3 + t (|f'''| = 6 <= L): from z1 = 0 at t = 0, z1 converges to f' = 3 t^2 + 1
    within half a second, then stays within a small multiple of L T_c^2."""
    sensing, t_control = _sensing(
        **{"sensing.dq_estimator": "levant", "sensing.levant_lipschitz": 300.0}
    )
    assert sensing.dq_weights[DQ_LEVANT] == 1.0
    t = np.arange(10001) * t_control
    f = (t**3 + t)[:, None] * np.ones(2)
    _, dqm = _drive(sensing, t_control, f)
    np.testing.assert_array_equal(dqm[0], 0.0)
    late = t >= 0.5
    err = np.abs(dqm[late, 0] - (3 * t[late] ** 2 + 1))
    assert err.max() < 1e-3, err.max()


def test_levant_default_bounds_the_jerk_of_the_papers_run():
    """The default L bounds |d³q/dt³| of the proposed law's ideal run (ddq = d + ddq_ref + w,
    differenced at dt), and with it Levant's estimate keeps that loop: past the 2.2 s where
    an L of 100 lost it, the run tracks as with the exact dq."""
    lipschitz = robosmc.Scenario().sensing.levant_lipschitz
    base = robosmc.paper_scenario().replace(**{"sim.t_final": 3.0, "initial.q0": [0.2, 2.0]})
    ideal = robosmc.simulate(base)
    jerk = np.abs(np.diff(ideal.d + ideal.ddq_ref + ideal.w, axis=0)) / base.sim.dt
    assert 1e3 < jerk.max() < lipschitz / 5, jerk.max()
    levant = robosmc.simulate(base.replace(**{"sensing.dq_estimator": "levant"}))
    assert not levant.diverged
    assert np.all(levant.loop_metrics["rms"] < 3 * ideal.loop_metrics["rms"])


def test_friction_torque_has_its_documented_value_and_sign():
    b, fc, fs, vs, ve = 0.4, 0.3, 0.6, 0.1, 1e-3
    inp = pack(
        robosmc.paper_scenario().replace(
            **{
                "friction.viscous": b,
                "friction.coulomb": fc,
                "friction.breakaway": fs,
                "friction.stribeck_velocity": vs,
                "friction.smoothing_velocity": ve,
            }
        )
    )
    assert inp.plant.has_friction
    v = np.concatenate([-np.logspace(-6, 2, 50), [0.0], np.logspace(-6, 2, 50)])
    got = np.array([friction_torque(inp.plant.friction, 1, x) for x in v])
    want = b * v + (fc + (fs - fc) * np.exp(-((v / vs) ** 2))) * np.tanh(v / ve)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert np.all(np.sign(got) == np.sign(v))  # it always opposes the motion
    assert got[-1] == pytest.approx(b * 100 + fc)  # beyond the Stribeck velocity: b v + f_c
    # Just beyond the smoothing velocity the breakaway level holds
    assert friction_torque(inp.plant.friction, 0, 20 * ve) == pytest.approx(fs, rel=0.01)
    assert not pack(
        robosmc.paper_scenario().replace(**{"friction.viscous": 0.4, "friction.scale": 0.0})
    ).plant.has_friction


def test_friction_dissipates_the_energy_of_an_unforced_arm():
    """No gravity, no external torque, a torque limit of 1e-300 N m: the arm coasts, and
    with friction its energy decreases at every sample (without, it is conserved)."""
    coast = {
        "robot.g": 0.0,
        "disturbance.amplitude_scale": 0.0,
        "sim.tau_max": [1e-300, 1e-300],
        "initial.dq0": [2.0, -3.0],
        "sim.t_final": 0.3,
    }
    free = robosmc.paper_scenario().replace(**coast)
    rubbing = free.replace(**{"friction.viscous": 0.5, "friction.coulomb": 2.0})
    arm = build_robots(free.robot)[0]
    energies = []
    for sc in (free, rubbing):
        res = robosmc.simulate(sc)
        energies.append(np.array([arm.energy(q, dq) for q, dq in zip(res.q, res.dq, strict=True)]))
    e_free, e_rub = energies
    assert np.ptp(e_free) < 1e-9 * e_free[0]
    assert np.all(np.diff(e_rub) < 0)
    assert e_rub[-1] < 0.95 * e_rub[0]


def test_motor_lag_and_rate_limit_are_exact():
    t_m, rho = 2e-3, 3000.0
    inp = pack(robosmc.paper_scenario().replace(**{"actuation.motor_tc": t_m}))
    t_control = inp.grid.dt * inp.grid.control_every
    alpha = math.exp(-t_control / t_m)
    act, tau, u = np.zeros((ACTUATOR_ROWS, 2)), np.zeros(2), np.array([10.0, -4.0])
    for c in range(40):
        actuate(inp.actuation, c == 0, u, act, tau)
        np.testing.assert_allclose(tau, (1 - alpha ** (c + 1)) * u, rtol=1e-13)
    inp = pack(robosmc.paper_scenario().replace(**{"actuation.rate_limit": rho}))
    act, tau = np.zeros((ACTUATOR_ROWS, 2)), np.zeros(2)
    for c in range(60):
        actuate(inp.actuation, c == 0, u, act, tau)
        want = np.sign(u) * np.minimum(rho * t_control * (c + 1), np.abs(u))
        np.testing.assert_allclose(tau, want, rtol=1e-12)


def test_the_former_filter_name_is_the_motor_lag():
    base = robosmc.paper_scenario().replace(**{"sim.t_final": 0.02})
    old = robosmc.simulate(base.replace(**{"sim.tau_filter_tc": 2e-3}))
    new = robosmc.simulate(base.replace(**{"actuation.motor_tc": 2e-3}))
    np.testing.assert_array_equal(old.tau, new.tau)


# --------------------------------------------------------------------------- paths


def test_a_run_with_every_stage_on_is_the_same_on_every_path():
    sc = hardware_scenario(0.03)
    jit = robosmc.simulate(sc)
    slow = robosmc.simulate(sc, backend="python")
    assert not jit.diverged
    for name in ("q", "dq", "tau", "w", "d"):
        np.testing.assert_allclose(getattr(jit, name), getattr(slow, name), rtol=0, atol=1e-12)
    # The stages are in play: rate limit and delay shape the torque.
    ideal = robosmc.simulate(robosmc.paper_scenario().replace(**{"sim.t_final": 0.03}))
    assert np.max(np.abs(ideal.tau - jit.tau)) > 1.0
    assert np.max(np.abs(np.diff(jit.tau, axis=0))) <= 4000.0 * 1e-4 * (1 + 1e-12)


@pytest.mark.slow
def test_batches_and_lanes_give_the_single_runs_with_every_stage_on():
    """A batch mixing ideal scenarios and scenarios with each stage on: every scenario
    equals its single run (the ideal ones: the stage-free numbers), lanes equal the scalar
    kernel bit for bit."""
    base = hardware_scenario(0.05)
    ideal = robosmc.paper_scenario().replace(
        **{"sim.t_final": 0.05, "noise.q_std": 1e-5, "sim.tau_max": [150.0, 60.0]}
    )
    scenarios = [
        base,
        ideal,
        base.replace(**{"sensing.dq_estimator": "filtered", "sensing.delay": 0}),
        base.replace(**{"sensing.dq_estimator": "difference", "actuation.rate_limit": None}),
        ideal.replace(**{"friction.coulomb": 0.5, "sim.tau_filter_tc": 1e-3}),
        base.replace(**{"sensing.encoder_counts": 0, "actuation.delay": SHORT_DELAY}),
        ideal.replace(**{"sensing.dq_estimator": "exact", "sensing.delay": SHORT_DELAY}),
        base.replace(**{"noise.seed": 4}),
        ideal,
    ]
    lanes = robosmc.simulate_batch(scenarios, lanes=True)
    scalar = robosmc.simulate_batch(scenarios, lanes=False)
    assert not scalar.diverged.any()
    for name in scalar.metrics:
        np.testing.assert_array_equal(lanes.metrics[name], scalar.metrics[name])
    for b, sc in enumerate(scenarios):
        for name, value in robosmc.simulate(sc).loop_metrics.items():
            np.testing.assert_allclose(scalar.metrics[name][b], value, rtol=1e-12, atol=0)
    plain = robosmc.simulate(ideal).loop_metrics
    for name, value in plain.items():
        np.testing.assert_allclose(scalar.metrics[name][1], value, rtol=1e-14, atol=0)


def test_the_urdf_door_loop_runs_every_stage():
    from robosmc.robots.pinocchio_robot import two_link_urdf_path

    sc = hardware_scenario(0.02)
    r = sc.robot
    urdf = sc.replace(
        **{
            "robot.kind": "urdf",
            "robot.urdf": str(two_link_urdf_path()),
            "robot.armature": [r.J1, r.J2],
            "robot.nominal": "scale",
            "robot.mass_scale_nominal": 0.8,
        }
    )
    fast = robosmc.simulate(urdf)
    slow = robosmc.simulate(urdf, backend="python")
    for name in ("q", "dq", "tau", "w"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-12)
    # The analytic arm, without the encoder (whose rounding may flip on a 1e-10 difference)
    analytic = robosmc.simulate(sc.replace(**{"sensing.encoder_counts": 0}))
    door = robosmc.simulate(urdf.replace(**{"sensing.encoder_counts": 0}))
    np.testing.assert_allclose(door.q, analytic.q, rtol=0, atol=1e-8)


def test_a_study_grid_takes_the_hardware_fields():
    scenarios = robosmc.sim.simulate.expand(
        robosmc.paper_scenario(),
        {"sensing.encoder_counts": [0, 1024], "friction.scale": [0.0, 1.0]},
    )
    assert [s.sensing.encoder_counts for s in scenarios] == [0, 1024]
    assert [s.friction.scale for s in scenarios] == [0.0, 1.0]


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("sensing.encoder_counts", -4, ">= 0"),
        ("sensing.delay", MAX_DELAY + 1, f"at most {MAX_DELAY}"),
        ("actuation.delay", -1, ">= 0"),
        ("sensing.dq_cutoff", 6000.0, "Nyquist"),
        ("friction.coulomb", -0.1, ">= 0"),
        ("friction.breakaway", 0.1, ">= coulomb"),
        ("sensing.dq_estimator", "levnt", "did you mean 'levant'"),
        ("actuation.rate_limit", 0.0, "> 0"),
    ],
)
def test_bad_hardware_values_are_refused_naming_the_field(tmp_path, capsys, field, value, words):
    overrides = {"friction.coulomb": 0.2, field: value}
    if field == "sensing.dq_cutoff":
        overrides["sensing.dq_estimator"] = "filtered"
    with pytest.raises(ConfigError, match=words) as info:
        robosmc.paper_scenario().replace(**overrides)
    assert str(info.value).startswith(field)
    tables: dict = {}
    for path, v in overrides.items():
        section, key = path.split(".")
        tables.setdefault(section, {})[key] = v
    scenario = tmp_path / "bad.toml"
    scenario.write_text(robosmc.config.dump_toml(tables))
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]
    assert not out.exists()


# --------------------------------------------------------------------------- specialised kernels
# The batched engine's loop compiled for some hardware stages only agrees with the loop
# compiled for all of them (``specialize``, ``robosmc.sim.batch.fold_hardware``), and the loop
# compiled for long delays with single runs.

NO_SENSING = {
    "sensing.encoder_counts": 0,
    "sensing.delay": 0,
    "sensing.dq_estimator": "exact",
    "actuation.delay": 0,
    "actuation.rate_limit": None,
}
NO_FRICTION = {"friction.coulomb": 0.0, "friction.viscous": 0.0}


@pytest.mark.slow
def test_specialised_hardware_kernels_equal_the_folded_one():
    """A batch of friction alone compiles a loop without the sensing and actuation stages
    (``features_of``); the folded loop, every stage on wherever one is (as in single runs and
    studies: ``specialize=False``), gives its numbers bit for bit. Noise, torque limits and
    the motor lag stay on. (The folded loop agrees with single runs: ``test_batch_agreement``.)"""
    scenarios = [sc.replace(**NO_SENSING) for sc in _mixed("stismc", 6, 0.3)]
    assert _hardware_features(scenarios) == F_FRICTION
    specialised = robosmc.simulate_batch(scenarios)
    folded = robosmc.simulate_batch(scenarios, specialize=False)
    assert not specialised.diverged.any()
    for name, value in specialised.metrics.items():
        np.testing.assert_array_equal(folded.metrics[name], value, err_msg=name)


@pytest.mark.slow
def test_sensing_and_actuation_alone_with_long_delays_equal_single_runs():
    """A batch of the sensing and actuation stages alone, some delay beyond ``SHORT_DELAY``:
    its loop compiles neither friction nor the short delay lines (``F_LONG_DELAY``: every row
    of each line), and gives each scenario's single run (whose lines use every row) bit for
    bit. Batches of short delays: ``test_batch_agreement``, ``test_batch`` (control rate)."""
    delays = {"sensing.delay": np.arange(6) % 4, "actuation.delay": [MAX_DELAY, 0, 3, 1, 2, 5]}
    scenarios = [
        sc.replace(**NO_FRICTION, **{k: int(v[b]) for k, v in delays.items()})
        for b, sc in enumerate(_mixed("stismc", 6, 0.3))
    ]
    assert _hardware_features(scenarios) == F_HARDWARE | F_LONG_DELAY
    batch = robosmc.simulate_batch(scenarios)
    assert not batch.diverged.any()
    for b, sc in enumerate(scenarios):
        for name, value in robosmc.simulate(sc).loop_metrics.items():
            np.testing.assert_array_equal(batch.metrics[name][b], value, err_msg=name)


def _hardware_features(scenarios: list) -> int:
    stacked = stack_inputs([pack(s) for s in scenarios])
    features = features_of(stacked.sensing, stacked.actuation, stacked.plant)
    return features & (F_FRICTION | F_HARDWARE | F_LONG_DELAY)

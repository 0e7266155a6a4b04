"""The front door: one simulate / simulate_batch for every robot kind, one vocabulary.

Every driver follows one divergence policy (a value on the result, raised on request) with
one message; a batch of URDF scenarios equals its single runs; the loop's inputs are built
in one module (robosmc.sim.kernel_io); bad arguments name themselves.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import robosmc
from robosmc.config import scenario_from_dict
from robosmc.errors import ConfigError, SimulationDiverged
from robosmc.robots.pinocchio_robot import two_link_urdf_path
from robosmc.sim.kernel_io import pack, stack_inputs


def short(law: str, t_final: float = 0.05, **changes) -> robosmc.Scenario:
    return robosmc.paper_scenario(law).replace(**{"sim.t_final": t_final, **changes})


def diverging(law: str = "ctc") -> robosmc.Scenario:
    """CTC with kv = 0 and kp h² = 16: the sampled PD loop is unstable (see test_sim.py)."""
    h = 1e-3
    return short(law, 0.5, **{"controller.kp": 16.0 / h**2, "controller.kv": 0.0, "sim.dt": h})


def urdf_twin(sc: robosmc.Scenario) -> robosmc.Scenario:
    """The same scenario on the shipped two-link URDF (armature = J1, J2; nominal 0.8 m)."""
    data = sc.to_dict()
    data["robot"] = {
        "kind": "urdf",
        "urdf": str(two_link_urdf_path()),
        "armature": [5.0, 5.0],
        "g": 9.8,
        "nominal": "scale",
        "mass_scale_nominal": 0.8,
    }
    return scenario_from_dict(data)


# --------------------------------------------------------------------------- divergence


def test_divergence_is_a_value_on_the_result_and_raised_on_request():
    sc = diverging()
    res = robosmc.simulate(sc)
    assert res.diverged and res.status != 0
    assert isinstance(res.divergence, SimulationDiverged)
    assert res.t_stop == res.divergence.t > 0.0
    # Traces end at the last sample reached; metrics are NaN.
    assert res.t[-1] < res.t_stop and res.q.shape[0] == res.t.shape[0]
    assert np.all(np.isnan(res.loop_metrics["rms"]))
    with pytest.raises(SimulationDiverged) as info:
        robosmc.simulate(sc, on_divergence="raise")
    assert str(info.value) == str(res.divergence)
    with pytest.raises(SimulationDiverged):
        res.raise_if_diverged()
    # It pickles with its fields (results travel between processes in studies).
    again = pickle.loads(pickle.dumps(res.divergence))
    assert str(again) == str(res.divergence) and again.t == res.divergence.t


@pytest.mark.slow
def test_one_divergence_message_on_every_path():
    sc = diverging()
    single = robosmc.simulate(sc)
    python = robosmc.simulate(sc.replace(**{"sim.t_final": 0.2}), backend="python")
    calm = robosmc.paper_scenario("ctc").replace(**{"sim.t_final": 0.5, "sim.dt": 1e-3})
    batch = robosmc.simulate_batch([sc, calm])
    assert batch.reasons[0] == str(single.divergence)
    assert batch.reasons[1] is None and not batch.diverged[1]
    assert python.diverged and str(python.divergence) == str(single.divergence)
    with pytest.raises(SimulationDiverged) as info:
        robosmc.simulate_batch([sc], on_divergence="raise")
    assert str(info.value) == str(single.divergence)
    urdf = robosmc.simulate(urdf_twin(sc))
    assert urdf.diverged and urdf.divergence.t == pytest.approx(single.divergence.t)
    assert str(urdf.divergence).startswith("ctc: simulation diverged at t = ")


# --------------------------------------------------------------------------- URDF batches


def test_batch_of_urdf_scenarios_equals_their_single_runs():
    """Two distinct robots (nominal 0.8 m and 0.9 m) run as two lock-step groups."""
    base = urdf_twin(short("stismc", 0.03))
    other = base.replace(**{"robot.mass_scale_nominal": 0.9})
    scenarios = [base, other, base.replace(**{"initial.q0": (1.1, 1.4)})]
    res = robosmc.simulate_batch(scenarios, threads=1, record_every=3)
    assert res.size == 3 and not res.diverged.any()
    for b, sc in enumerate(scenarios):
        one = robosmc.simulate(sc)
        for m, values in one.loop_metrics.items():
            np.testing.assert_allclose(res.metrics[m][b], values, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.traces["q"][b], one.q[::3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.t, np.arange(res.t.size) * 3 * base.sim.dt)


@pytest.mark.slow
def test_urdf_batch_agrees_with_the_analytic_batch():
    """The shipped URDF is the analytic arm: both engines, one answer (to 1e-9)."""
    base = short("smc", 0.03)
    scenarios = [base, base.replace(**{"initial.q0": (0.9, 1.6)})]
    analytic = robosmc.simulate_batch(scenarios)
    urdf = robosmc.simulate_batch([urdf_twin(sc) for sc in scenarios])
    assert analytic.info["lanes"] > 1 and urdf.info["lanes"] == 1
    for m in ("rms", "iae", "tau_rms"):
        np.testing.assert_allclose(urdf.metrics[m], analytic.metrics[m], rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------- kernel inputs


def test_pack_builds_every_record_from_the_scenario():
    sc = short("stismc", **{"sim.tau_max": [20.0, 10.0], "noise.q_std": 1e-4})
    inp = pack(sc)
    assert inp.n == 2 and inp.grid.n_steps == sc.sim.n_steps
    assert inp.grid.control_every == sc.sim.control_every
    np.testing.assert_array_equal(inp.actuation.tau_max, [20.0, 10.0])
    np.testing.assert_array_equal(inp.sensing.noise_std, [1e-4, 0.0])
    np.testing.assert_array_equal(inp.plant.q0, sc.initial.q0)
    assert inp.plant.bound == sc.sim.state_bound
    changed = inp.replace(tau_max=np.zeros(2), seed=3)
    assert changed.seed == 3 and np.all(changed.actuation.tau_max == 0.0)
    assert inp.actuation.tau_max[0] == 20.0  # a copy, not an edit
    with pytest.raises(TypeError, match="nonsense"):
        inp.replace(nonsense=1)


def test_stack_inputs_refuses_what_a_batch_must_share():
    a = pack(short("ctc"))
    with pytest.raises(ConfigError, match=r"scenarios\[1\]\.sim\.dt"):
        stack_inputs([a, pack(short("ctc", **{"sim.dt": 2e-4}))])
    with pytest.raises(ConfigError, match=r"scenarios\[1\]\.controller\.name"):
        stack_inputs([a, pack(short("smc"))])
    stacked = stack_inputs([a, pack(short("ctc", **{"robot.m2": 1.7}))])
    assert stacked.size == 2 and stacked.plant.robot_true.shape[0] == 2


# --------------------------------------------------------------------------- bad arguments


@pytest.mark.parametrize(
    ("call", "error", "words"),
    [
        (lambda: robosmc.simulate(None), TypeError, "scenario must be a robosmc.Scenario"),
        (lambda: robosmc.simulate(short("ctc"), backend="fast"), ValueError, "backend"),
        (lambda: robosmc.simulate(short("ctc"), on_divergence="x"), ValueError, "on_divergence"),
        (lambda: robosmc.simulate_batch([short("ctc")], threads="2"), TypeError, "threads"),
        (lambda: robosmc.simulate_batch([short("ctc")], threads=True), TypeError, "threads"),
        (lambda: robosmc.simulate_batch([short("ctc")], threads=0), ValueError, "threads"),
        (lambda: robosmc.simulate_batch([short("ctc")], record_every=1.5), TypeError, "record"),
        (lambda: robosmc.simulate_batch([short("ctc")], lanes=1), TypeError, "^lanes must"),
        (lambda: robosmc.simulate_batch([short("ctc")], specialize="no"), TypeError, "^special"),
        (lambda: robosmc.simulate_batch("paper.toml"), TypeError, "scenarios"),
        (lambda: robosmc.simulate_batch([short("ctc"), None]), TypeError, r"scenarios\[1\]"),
    ],
)
def test_bad_arguments_name_themselves(call, error, words):
    with pytest.raises(error, match=words):
        call()


def test_numpy_integers_are_integers():
    res = robosmc.simulate_batch(
        [short("ctc", 0.01)], threads=np.int64(1), record_every=np.int32(2)
    )
    assert res.traces["q"].shape == (1, 51, 2)


# --------------------------------------------------------------------------- URDF studies


def test_a_study_of_a_urdf_robot_runs_on_dask_and_matches_direct_runs(tmp_path):
    """Studies run through the one simulate_batch, so URDF robots run in them too."""
    from robosmc.config import dump_toml, scenario_to_dict
    from robosmc.studies.run import run_study
    from robosmc.studies.spec import load_study
    from robosmc.studies.store import ChunkStore, column_array

    base = urdf_twin(short("smc", 0.02))
    (tmp_path / "base.toml").write_text(dump_toml(scenario_to_dict(base)), encoding="utf-8")
    (tmp_path / "study.toml").write_text(
        '[study]\nname = "urdf"\nbase = "base.toml"\ncontrollers = ["smc"]\nseed = 1\n\n'
        '[random]\nsamples = 3\n"disturbance.amplitude_scale" = { low = 0.5, high = 2.0 }\n',
        encoding="utf-8",
    )
    spec = load_study(tmp_path / "study.toml")
    assert spec.n_rows == 3 and spec.base.robot.kind == "urdf"
    run_study(spec, tmp_path / "out", workers=1, progress=False, report=False)
    table = ChunkStore(tmp_path / "out", spec).load()
    for r in range(spec.n_rows):
        direct = robosmc.simulate(spec.sample_scenario(r)).loop_metrics["rms"]
        stored = [column_array(table, f"rms_j{j + 1}")[r] for j in range(2)]
        np.testing.assert_allclose(stored, direct, rtol=1e-12)


def test_a_singular_mass_matrix_is_a_divergence_not_an_exception():
    """Compiled kernels divide as IEEE arithmetic does: M singular gives a non-finite state."""
    sc = short("ctc", 0.01, **{"robot.m1": 1e-300, "robot.m2": 1e-300})
    sc = sc.replace(**{"robot.J1": 0.0, "robot.J2": 0.0})
    res = robosmc.simulate(sc)
    assert res.diverged and "non-finite" in str(res.divergence)
    assert res.t_stop == pytest.approx(sc.sim.dt)

"""Control laws as plugins (docs/laws.md): the registry, and a user's law in every driver.

``tests/_plugin_smc.py`` writes the paper's SMC as a plugin, through the public interface
only; it must give the built-in SMC's numbers bit for bit on every path.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robosmc
from robosmc.config import load_scenario, scenario_json_schema, with_controller
from robosmc.control import Gains, GainValue, LawError, law_names, register_law
from robosmc.control.laws import LAWS, law, law_id

sys.path.insert(0, str(Path(__file__).parent))
import _plugin_smc

SRC = Path(robosmc.__file__).resolve().parents[1]
CLI = (
    sys.executable,
    "-c",
    "import sys; from robosmc.cli import main; sys.exit(main(sys.argv[1:]))",
)

# q[-1], tau[-1] and w[-1, 1] of a short noisy paper run of each law, computed with the
# code before the laws became plugins (python and jit gave the same numbers): the paper's
# laws keep their numbers bit for bit.
PAPER_NUMBERS = {
    "ctc": [0.8530006698516767, 1.5942044266929642, 11.688081076067613, -14.35933890022882,
            -0.5022054332919073],
    "smc": [0.8693426574787452, 1.6028670555823088, 2.5045090395806096, -9.942628969177456,
            0.47507760356275464],
    "ntsmc": [0.9788332260613661, 1.532593522191787, -10.22074998528579, -20.908881449282013,
              -1.0312377699113737],
    "stismc": [0.7679484006139664, 1.6394180924068191, -11.23076532034019, 0.8421160826410432,
               2.174001017362495],
}  # fmt: skip

# rms and tau_rms of a batch of two such runs (noise seeds 3 and 4), per run and joint,
# computed with the code before the laws became plugins.
PAPER_BATCH_NUMBERS = {
    "ctc": {
        "rms": [0.7218305102308429, 0.4479065636365986, 0.72183098385782, 0.4479068349433239],
        "tau_rms": [48.636510577583344, 13.513337317078722, 48.63608067400618, 13.51307320484356],
    },
    "smc": {
        "rms": [0.7294944452940262, 0.4462489713196526, 0.7294947820317059, 0.44624914300647767],
        "tau_rms": [40.92293963434675, 13.790540412577283, 40.922663079342186, 13.790395258986969],
    },
    "ntsmc": {
        "rms": [0.7718766596886594, 0.4729303149486568, 0.7718767588432573, 0.47293031177375144],
        "tau_rms": [8.453898958911077, 11.016814020366102, 8.453835495251237, 11.016913070771567],
    },
    "stismc": {
        "rms": [0.6962662525330418, 0.4348612986845677, 0.6962664569302894, 0.4348615591872144],
        "tau_rms": [73.92952387522648, 17.457490694049806, 73.92934609498384, 17.457546909628277],
    },
}


def _short(law_name: str, t_final: float = 0.2) -> robosmc.Scenario:
    return robosmc.paper_scenario(law_name).replace(
        **{"sim.t_final": t_final, "noise.q_std": 1e-4, "noise.seed": 3}
    )


def _plugin(sc: robosmc.Scenario) -> robosmc.Scenario:
    return with_controller(sc, "smc_plugin", _plugin_smc.SMCPluginGains())


@pytest.mark.parametrize("backend", ["python", "jit"])
def test_the_paper_laws_keep_their_numbers_bit_for_bit(backend):
    for name, numbers in PAPER_NUMBERS.items():
        r = robosmc.simulate(_short(name), backend=backend)
        got = [r.q[-1, 0], r.q[-1, 1], r.tau[-1, 0], r.tau[-1, 1], r.w[-1, 1]]
        assert [float(x) for x in got] == numbers, name


def test_the_paper_laws_keep_their_batch_numbers_bit_for_bit():
    """In the per-scenario batch kernel (one compilation for the four laws); the SIMD lanes
    equal it bit for bit for every law (tests/test_batch.py)."""
    for name, numbers in PAPER_BATCH_NUMBERS.items():
        sc = _short(name)
        b = robosmc.simulate_batch([sc, sc.replace(**{"noise.seed": 4})], lanes=False)
        for metric, values in numbers.items():
            assert [float(x) for x in np.ravel(b.metrics[metric])] == values, (name, metric)


def test_the_paper_laws_are_registered_through_the_public_interface():
    assert law_names()[:4] == ("ctc", "smc", "ntsmc", "stismc")
    assert [law(n).id for n in ("ctc", "smc", "ntsmc", "stismc")] == [0, 1, 2, 3]
    assert all(law(n).paper and law(n).init is not None for n in robosmc.control.LAW_NAMES)
    assert "smc_plugin" in law_names() and not law("smc_plugin").paper


def _equal(a: robosmc.SimResult, b: robosmc.SimResult) -> None:
    for name in ("q", "dq", "tau", "w", "s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_a_plugin_law_equals_the_builtin_one_bit_for_bit_in_simulate():
    base = _short("smc", 0.05)
    builtin_py = robosmc.simulate(base, backend="python")
    plugin_py = robosmc.simulate(_plugin(base), backend="python")
    _equal(plugin_py, builtin_py)
    plugin_jit = robosmc.simulate(_plugin(base), backend="jit")
    _equal(plugin_jit, builtin_py)
    assert plugin_jit.controller == "smc_plugin"


@pytest.mark.slow
def test_a_plugin_law_equals_the_builtin_one_bit_for_bit_in_a_batch():
    base = _short("smc", 0.05)
    scenarios = [base, base.replace(**{"noise.seed": 4})]
    builtin = robosmc.simulate_batch(scenarios)
    plugin = robosmc.simulate_batch([_plugin(s) for s in scenarios])
    assert builtin.metrics.keys() == plugin.metrics.keys()
    for key, value in builtin.metrics.items():
        np.testing.assert_array_equal(plugin.metrics[key], value, err_msg=key)


def test_a_plugin_law_equals_the_builtin_one_bit_for_bit_in_the_controller():
    base = _short("smc", 0.05)
    ours, theirs = robosmc.Controller(base), robosmc.Controller(_plugin(base))
    q, dq = np.array([0.1, -0.2]), np.array([0.3, 0.05])
    ours.reset(0.0, q, dq)
    theirs.reset(0.0, q, dq)
    for k in range(1, 6):
        t = 0.001 * k
        qk, dqk = q + 0.01 * k, dq - 0.02 * k
        np.testing.assert_array_equal(theirs.step(t, qk, dqk), ours.step(t, qk, dqk))
        np.testing.assert_array_equal(theirs.s, ours.s)
    assert theirs.law == "smc_plugin"


def test_a_scenario_file_and_the_schema_name_a_plugin_law(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[controller]\nname = "smc_plugin"\nalpha = 7.0\n', encoding="utf-8")
    sc = load_scenario(path)
    assert sc.controller.name == "smc_plugin"
    assert sc.controller.gains == _plugin_smc.SMCPluginGains(alpha=7.0)
    path.write_text('[controller]\nname = "smc_plugin"\nphi = 0.0\n', encoding="utf-8")
    with pytest.raises(robosmc.ConfigError, match=r"controller\.phi"):
        load_scenario(path)
    schema = json.dumps(scenario_json_schema())
    assert "smc_plugin_controller" in schema and "smc_plugin_gains" in schema


@dataclasses.dataclass(frozen=True)
class _OneGain(Gains):
    k: GainValue = 1.0


def _init(P, e, de, z):
    for i in range(z.shape[0]):
        z[i, 0] = 0.0


def _step_undefined(P, z, e, de, dt, w, z_next, aux):
    for i in range(e.shape[0]):
        w[i] = not_a_function(e[i])  # noqa: F821


def _step_nan(P, z, e, de, dt, w, z_next, aux):
    for i in range(e.shape[0]):
        w[i] = -P[i, 0] * e[i] / 0.0 * 0.0
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0


def test_a_law_that_does_not_compile_is_refused_in_one_line_naming_it():
    register_law("broken_law", gains=_OneGain, init=_init, step=_step_undefined)
    with pytest.raises(LawError) as info:
        law_id("broken_law")
    text = str(info.value)
    assert "\n" not in text and "'broken_law'" in text
    assert "step (_step_undefined) does not compile" in text and "not_a_function" in text
    with pytest.raises(LawError, match="broken_law"):
        robosmc.simulate(with_controller(_short("smc", 0.01), "broken_law", _OneGain()))


def test_a_law_that_writes_non_finite_values_is_refused_in_one_line_naming_it():
    register_law("nan_law", gains=_OneGain, init=_init, step=_step_nan)
    with pytest.raises(LawError) as info:
        law_id("nan_law")
    text = str(info.value)
    assert "\n" not in text and "'nan_law'" in text and "step (_step_nan)" in text
    assert "non-finite w" in text


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "Bad Name"}, "lower case"),
        ({"gains": dict}, "dataclass subclass of Gains"),
        ({"init": lambda P, e: None}, "init .* must take 4"),
        ({"step": print}, "plain Python function"),
        ({"state_width": 9}, "state_width"),
        ({"name": "smc"}, "already registered"),
    ],
)
def test_a_bad_registration_is_refused_naming_the_law(kwargs, match):
    args = {"name": "fine_law", "gains": _OneGain, "init": _init, "step": _step_nan, **kwargs}
    with pytest.raises(LawError, match=match):
        register_law(args.pop("name"), **args)
    assert "fine_law" not in LAWS


def test_a_law_s_id_follows_its_name_and_its_code_in_every_process(tmp_path):
    """The id a compiled driver is specialised on: the same in a fresh process (a Dask
    worker's), another after an edit to the law's code (a new kernel, not a stale one)."""
    module = tmp_path / "my_law_mod.py"
    module.write_text(
        _PLUGIN_SOURCE.format(gain="1.5"),
        encoding="utf-8",
    )
    code = (
        "import my_law_mod, numpy as np\n"
        "from robosmc.control.laws import law, check_law, _probe_step_jit, STATE_WIDTH\n"
        "r = law('my_law'); check_law(r)\n"
        "P = r.gains_class().to_array(2); z = np.zeros((2, STATE_WIDTH)); w = np.zeros(2)\n"
        "aux = np.zeros((2, 2))\n"
        "_probe_step_jit(r.id, P, z, np.ones(2), np.zeros(2), 1e-3, w, z.copy(), aux)\n"
        "print(r.id, w[0])\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(tmp_path)])}

    def run() -> tuple[str, str]:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
        )
        return tuple(out.stdout.split())

    first = run()
    assert run() == first
    assert float(first[1]) == -1.5
    module.write_text(_PLUGIN_SOURCE.format(gain="2.5"), encoding="utf-8")
    second = run()
    assert second[0] != first[0] and float(second[1]) == -2.5


_PLUGIN_SOURCE = """
import dataclasses
from robosmc.control import Gains, GainValue, register_law


@dataclasses.dataclass(frozen=True)
class MyGains(Gains):
    k: GainValue = 1.0


def init(P, e, de, z):
    pass


def step(P, z, e, de, dt, w, z_next, aux):
    for i in range(e.shape[0]):
        w[i] = -{gain} * P[i, 0] * e[i]
        aux[i, 0] = 0.0
        aux[i, 1] = 0.0


register_law("my_law", gains=MyGains, init=init, step=step)
"""


def _installed_plugin(tmp_path: Path) -> dict[str, str]:
    """``my_law_mod`` installed in ``tmp_path`` with an entry point; the environment."""
    (tmp_path / "my_law_mod.py").write_text(_PLUGIN_SOURCE.format(gain="1.0"), encoding="utf-8")
    dist = tmp_path / "my_law_pkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-law-pkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[robosmc.laws]\nmy_law = my_law_mod\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(tmp_path)])}


def test_an_entry_point_registers_a_law_by_name_once_asked(tmp_path):
    env = _installed_plugin(tmp_path)
    code = (
        "from robosmc.control.laws import LAWS, law_names\n"
        "assert 'my_law' not in LAWS\n"  # lazily: nothing loaded at import
        "print(law_names())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert "'my_law'" in out.stdout
    schema = subprocess.run(
        [*CLI, "schema", "scenario"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert schema.returncode == 0, schema.stderr
    assert "my_law_controller" in schema.stdout


@pytest.mark.slow
def test_the_command_line_runs_an_installed_plugin_law_by_name(tmp_path):
    env = _installed_plugin(tmp_path)
    (tmp_path / "s.toml").write_text(
        '[controller]\nname = "my_law"\nk = 30.0\n[sim]\nt_final = 0.02\n', encoding="utf-8"
    )
    out = subprocess.run(
        [*CLI, "run", "s.toml", "--out", "out", "--quiet"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "my_law" in (tmp_path / "out" / "scenario.toml").read_text(encoding="utf-8")


@pytest.mark.slow
def test_a_study_on_a_local_cluster_runs_an_installed_plugin_law(tmp_path):
    """The workers are fresh processes: they find the law through the entry point alone."""
    env = _installed_plugin(tmp_path)
    (tmp_path / "study.toml").write_text(
        '[study]\nname = "plugin"\nbase = "paper"\ncontrollers = ["my_law", "smc"]\n'
        "[base]\nsim.t_final = 0.02\n[random]\nsamples = 2\n"
        "mass_scale = { low = 0.9, high = 1.1 }\n",
        encoding="utf-8",
    )
    out = subprocess.run(
        [*CLI, "sweep", "study.toml", "--out", "out", "--workers", "1", "--quiet", "--no-report"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    table = subprocess.run(
        [*CLI, "sweep", "study.toml", "--out", "out", "--report-only", "--quiet"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert table.returncode == 0, table.stderr
    assert any("my_law" in p.read_text(errors="ignore") for p in (tmp_path / "out").rglob("*.md"))


@pytest.mark.slow
def test_a_plugin_law_equals_the_builtin_one_on_urdf_and_mujoco_plants():
    """The URDF door loop and the MuJoCo loop (compiled and driven from Python) run the
    plugin law with the built-in SMC's numbers, bit for bit."""
    pytest.importorskip("pinocchio")
    from robosmc.robots.build import build_robots
    from robosmc.robots.pinocchio_robot import paper_two_link
    from robosmc.robots.uncertainty import scale_inertia
    from robosmc.sim.doors import single
    from robosmc.sim.mujoco_loop import simulate_mujoco

    base = _short("smc", 0.01)
    true = paper_two_link()
    nominal = scale_inertia(true, 0.8)
    _equal(
        single.simulate_robot(_plugin(base), true, nominal),
        single.simulate_robot(base, true, nominal),
    )
    arm = base.replace(**{"robot.kind": "mujoco", "robot.integrator": "RK4"})
    plant, nom = build_robots(arm.robot)
    for compiled in (True, False):
        ours = simulate_mujoco(arm, plant, nom, compiled=compiled)
        theirs = simulate_mujoco(_plugin(arm), plant, nom, compiled=compiled)
        _equal(theirs, ours)


def test_the_command_line_refuses_a_law_that_does_not_compile_in_one_line(tmp_path):
    env = _installed_plugin(tmp_path)
    module = tmp_path / "my_law_mod.py"
    module.write_text(
        module.read_text(encoding="utf-8").replace("w[i] = -", "w[i] = undefined_name -"),
        encoding="utf-8",
    )
    (tmp_path / "s.toml").write_text('[controller]\nname = "my_law"\n', encoding="utf-8")
    out = subprocess.run(
        [*CLI, "run", "s.toml", "--out", "out", "--quiet"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "'my_law'" in lines[0], lines
    assert "step (step) does not compile" in lines[0] and "undefined_name" in lines[0], lines
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_the_comparison_report_and_its_figures_show_a_plugin_law(tmp_path):
    env = _installed_plugin(tmp_path)
    (tmp_path / "two.toml").write_text(
        "[sim]\nt_final = 0.01\n[compare.stismc]\neta1 = 35.0\n[compare.my_law]\nk = 30.0\n",
        encoding="utf-8",
    )
    out = subprocess.run(
        [*CLI, "run", "two.toml", "--out", "out", "--quiet"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    folder = tmp_path / "out"
    report = "".join(p.read_text(encoding="utf-8") for p in folder.rglob("*.md"))
    assert "| my_law |" in report and "- `my_law`: k = 30.0" in report
    assert (folder / "tracking.png").is_file() and (folder / "torque.png").is_file()

"""The example's laws: registered by name, identities of each law, the two paths agree."""

from __future__ import annotations

import numpy as np
import plugin_law  # noqa: F401  (registers the laws, as the entry point does)
import pytest
from plugin_law.laws import ASTSMCGains, CTPIDGains, ast_init, ast_step, pid_init, pid_step

import robosmc
from robosmc.config import with_controller
from robosmc.control import STATE_WIDTH, law_names

N = 2


def _arrays():
    z = np.zeros((N, STATE_WIDTH))
    return z, z.copy(), np.zeros(N), np.zeros((N, 2))


def test_the_laws_are_found_by_name():
    assert {"ast_smc", "ct_pid"} <= set(law_names())


def test_zero_error_gives_zero_input():
    for gains, init, step in (
        (ASTSMCGains(), ast_init, ast_step),
        (CTPIDGains(), pid_init, pid_step),
    ):
        P = gains.to_array(N)
        z, z_next, w, aux = _arrays()
        init(P, np.zeros(N), np.zeros(N), z)
        step(P, z, np.zeros(N), np.zeros(N), 1e-3, w, z_next, aux)
        assert np.all(w == 0.0)


def test_the_adaptive_gain_grows_outside_the_band_and_shrinks_inside():
    g = ASTSMCGains()
    P = g.to_array(N)
    z, z_next, w, aux = _arrays()
    ast_init(P, np.zeros(N), np.zeros(N), z)
    e = np.array([1.0, 0.0])  # joint 0: |s| = lam > mu; joint 1: s = 0 < mu
    ast_step(P, z, e, np.zeros(N), 1e-3, w, z_next, aux)
    assert z_next[0, 1] > g.alpha0 > z_next[1, 1] >= g.alpha_min


def test_the_pid_integral_accumulates_the_error():
    P = CTPIDGains().to_array(N)
    z, z_next, w, aux = _arrays()
    pid_step(P, z, np.array([0.1, -0.2]), np.zeros(N), 0.01, w, z_next, aux)
    np.testing.assert_allclose(z_next[:, 0], [0.001, -0.002])


@pytest.mark.parametrize("name", ["ast_smc", "ct_pid"])
def test_compiled_equals_readable(name):
    gains = {"ast_smc": ASTSMCGains(), "ct_pid": CTPIDGains()}[name]
    sc = with_controller(robosmc.paper_scenario("smc"), name, gains).replace(
        **{"sim.t_final": 0.05}
    )
    a, b = robosmc.simulate(sc, backend="jit"), robosmc.simulate(sc, backend="python")
    assert not a.diverged
    for signal in ("q", "dq", "tau", "w"):
        x, y = getattr(a, signal), getattr(b, signal)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(x).max()))


def test_the_study_file_names_both_laws_beside_the_proposed_one():
    import tomllib
    from pathlib import Path

    from robosmc.studies.spec import study_from_dict

    path = Path(__file__).resolve().parents[1] / "study_realistic.toml"
    spec = study_from_dict(tomllib.loads(path.read_text(encoding="utf-8")), root=path.parent)
    assert spec.controllers == ("stismc", "ast_smc", "ct_pid")
    assert spec.base.controller.name == "stismc"

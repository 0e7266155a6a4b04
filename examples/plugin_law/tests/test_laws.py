"""The example's laws: registered by name, identities of each law, the two paths agree."""

from __future__ import annotations

import numpy as np
import pytest
from plugin_law.laws import (
    ASTSMCGains,
    CTPIDGains,
    PDGravityGains,
    ast_init,
    ast_step,
    pdg_init,
    pdg_step,
    pid_init,
    pid_step,
)

import plugin_law  # noqa: F401  (registers the laws, as the entry point does)
import robosmc
from robosmc.config import with_controller
from robosmc.control import STATE_WIDTH, law_names

N = 2


def _arrays():
    z = np.zeros((N, STATE_WIDTH))
    return z, z.copy(), np.zeros(N), np.zeros((N, 2))


def test_the_laws_are_found_by_name():
    assert {"ast_smc", "ct_pid", "pd_gravity"} <= set(law_names())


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


def test_pd_with_gravity_compensation_gives_the_nominal_gravity_on_the_reference():
    P = PDGravityGains().to_array(N)
    z, z_next, tau, aux = _arrays()
    ref = np.array([[0.2, 2.0], [0.1, -0.3], [0.0, 0.0]])
    g0 = np.array([11.9, -7.4])
    M0, c0 = np.eye(N), np.array([0.5, -0.5])
    pdg_init(P, 0.0, ref[0], ref[1], ref, z)
    pdg_step(P, z, 0.0, ref[0], ref[1], ref, M0, c0, g0, 1e-3, tau, z_next, aux)
    np.testing.assert_array_equal(tau, g0)
    e = np.array([0.01, -0.02])
    pdg_step(P, z, 0.0, ref[0] + e, ref[1], ref, M0, c0, g0, 1e-3, tau, z_next, aux)
    np.testing.assert_allclose(tau, g0 - PDGravityGains().kp * e)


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


@pytest.mark.parametrize("name", ["ast_smc", "ct_pid", "pd_gravity"])
def test_compiled_equals_readable(name):
    gains = {"ast_smc": ASTSMCGains(), "ct_pid": CTPIDGains(), "pd_gravity": PDGravityGains()}[
        name
    ]
    sc = with_controller(robosmc.paper_scenario("smc"), name, gains).replace(
        **{"sim.t_final": 0.05}
    )
    a, b = robosmc.simulate(sc, backend="jit"), robosmc.simulate(sc, backend="python")
    assert not a.diverged
    for signal in ("q", "dq", "tau", "w"):
        x, y = getattr(a, signal), getattr(b, signal)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(x).max()))


def test_the_study_file_names_a_law_of_each_level_beside_the_proposed_one():
    import tomllib
    from pathlib import Path

    from robosmc.studies.spec import study_from_dict

    path = Path(__file__).resolve().parents[1] / "study_realistic.toml"
    spec = study_from_dict(tomllib.loads(path.read_text(encoding="utf-8")), root=path.parent)
    assert spec.controllers == ("stismc", "ast_smc", "pd_gravity")
    assert spec.base.controller.name == "stismc"

"""The compiled path equals the readable path (one source for the maths)."""

from __future__ import annotations

import numpy as np
import pytest

import robosmc
from robosmc.control.laws import LAW_NAMES

SIGNALS = ("q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau", "w", "s", "d_hat", "d")


def _agree(a: robosmc.SimResult, b: robosmc.SimResult, tol: float = 1e-12) -> None:
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            assert y is None
            continue
        scale = max(1.0, float(np.max(np.abs(x))))
        np.testing.assert_allclose(x, y, rtol=0, atol=tol * scale, err_msg=name)


@pytest.mark.parametrize("controller", LAW_NAMES)
def test_compiled_equals_readable_on_a_short_paper_run(controller):
    sc = robosmc.paper_scenario(controller).replace(**{"sim.t_final": 0.3})
    _agree(robosmc.simulate(sc, backend="jit"), robosmc.simulate(sc, backend="python"))


@pytest.mark.parametrize("controller", LAW_NAMES)
def test_paths_agree_with_every_option_on(controller):
    sc = robosmc.paper_scenario(controller, model="paper_literal").replace(
        **{
            "sim.t_final": 0.2,
            "sim.control_every": 4,
            "sim.tau_max": [60.0, 40.0],
            "sim.tau_filter_tc": 0.005,
            "noise.q_std": 1e-4,
            "noise.dq_std": 1e-3,
            "noise.seed": 3,
        }
    )
    _agree(robosmc.simulate(sc, backend="jit"), robosmc.simulate(sc, backend="python"))

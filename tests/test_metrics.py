"""Metrics on hand-computed arrays (docs/model.md §5)."""

from __future__ import annotations

import numpy as np

import robosmc
from robosmc import metrics

E = np.array([[1.0, -2.0], [-3.0, 0.0], [2.0, 2.0]])  # 3 samples, 2 joints


def test_hand_computed_values():
    np.testing.assert_allclose(metrics.rms(E), [np.sqrt(14 / 3), np.sqrt(8 / 3)])
    np.testing.assert_allclose(metrics.l2(E), [np.sqrt(14), np.sqrt(8)])
    dt = 0.5  # trapezoid: dt * (|e0|/2 + |e1| + |e2|/2)
    np.testing.assert_allclose(metrics.iae(E, dt), [0.5 * (0.5 + 3 + 1), 0.5 * (1 + 0 + 1)])
    # t = 0, 0.5, 1.0: t|e| = [0, 1.5, 2] and [0, 0, 2]
    np.testing.assert_allclose(metrics.itae(E, dt), [0.5 * (1.5 + 1.0), 0.5 * 1.0])
    np.testing.assert_allclose(metrics.iae_sum(E), [6.0, 4.0])
    np.testing.assert_allclose(metrics.itae_sum(E), [0 * 1 + 1 * 3 + 2 * 2, 0 + 0 + 2 * 2])
    np.testing.assert_allclose(metrics.peak(E), [3.0, 2.0])
    np.testing.assert_allclose(metrics.total_variation(E), [4 + 5, 2 + 2])


def test_integrals_of_known_functions():
    dt = 1e-3
    t = np.arange(1001) * dt  # [0, 1]
    e = np.stack([np.ones_like(t), t], axis=1)
    np.testing.assert_allclose(metrics.iae(e, dt), [1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(metrics.itae(e, dt), [0.5, 1 / 3], rtol=1e-6)


def test_l2_is_rms_times_sqrt_n_on_a_run():
    res = robosmc.simulate(robosmc.paper_scenario("smc").replace(**{"sim.t_final": 0.5}))
    m = metrics.summary(res)
    n_samples = res.t.shape[0]
    np.testing.assert_allclose(m["l2"], m["rms"] * np.sqrt(n_samples), rtol=1e-13)
    assert "d_hat_error_rms" not in m
    assert set(metrics.TABLE_METRICS) <= set(m)


def test_estimate_error_only_for_the_proposed_law():
    res = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 1.5}))
    m = metrics.summary(res)
    late = res.t >= 1.0
    np.testing.assert_allclose(m["d_hat_error_rms"], metrics.rms(res.d_hat[late] - res.d[late]))


def test_loop_metrics_equal_the_record_metrics():
    res = robosmc.simulate(robosmc.paper_scenario("stismc").replace(**{"sim.t_final": 1.5}))
    m = metrics.summary(res)
    assert set(m) == set(res.loop_metrics)
    for key in m:
        np.testing.assert_array_equal(m[key], res.loop_metrics[key])

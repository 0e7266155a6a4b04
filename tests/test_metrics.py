"""Metrics on hand-computed arrays (docs/model.md §5)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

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


# --------------------------------------------------------------------------- chattering


@pytest.mark.parametrize(("cutoff", "dt"), [(200.0, 1e-4), (50.0, 1e-3), (2000.0, 1e-4)])
def test_high_pass_gain_is_one_over_root_two_at_the_cutoff(cutoff, dt):
    """H(z) = (1 + a)/2 (1 - 1/z)/(1 - a/z) at z = exp(2 pi j f dt): the bilinear map of
    s/(s + 2 pi f_h) prewarped at f_h, so |H| = t_f / sqrt(t_f² + t_h²), t = tan(pi f dt)."""
    a = metrics.chatter_pole(cutoff, dt)

    def gain(f):
        z = np.exp(2j * np.pi * f * dt)
        return abs(0.5 * (1 + a) * (1 - 1 / z) / (1 - a / z))

    assert gain(cutoff) == pytest.approx(1 / np.sqrt(2), abs=1e-14)
    t_h = np.tan(np.pi * cutoff * dt)
    for f in (0.1 * cutoff, 0.5 * cutoff, 1.5 * cutoff):  # below the Nyquist frequency
        t_f = np.tan(np.pi * f * dt)
        assert gain(f) == pytest.approx(t_f / np.hypot(t_f, t_h), abs=1e-14)
    assert gain(0.5 / dt) == pytest.approx(1.0, abs=1e-14)  # Nyquist


def test_chatter_hf_of_a_sine_at_the_cutoff_and_of_a_step():
    dt, cutoff = 1e-4, 200.0
    # A sine at f_h over 400 periods: its RMS A/√2 times the gain 1/√2 (the start-up
    # transient decays as a^k and weighs below 1e-3).
    t = np.arange(200_001) * dt
    tau = np.sin(2 * np.pi * cutoff * t)[:, None]
    hf = metrics.metric_table(np.zeros_like(tau), tau, dt, cutoff=cutoff)[0, metrics.M_CHATTER_HF]
    assert hf == pytest.approx(0.5, rel=1e-3)
    # A unit step at k = 1: y_k = g a^(k-1), g = (1 + a)/2, so Σ y² = g² (1 - a^2N)/(1 - a²).
    n = 500
    step = np.ones((n + 1, 1))
    step[0] = 0.0
    a = metrics.chatter_pole(cutoff, dt)
    want = (0.5 * (1 + a)) ** 2 * (1 - a ** (2 * n)) / (1 - a * a)
    table = metrics.metric_table(np.zeros_like(step), step, dt, cutoff=cutoff)
    assert table[0, metrics.M_CHATTER_HF] ** 2 * (n + 1) == pytest.approx(want, rel=1e-12)


def test_chatter_tv_counts_the_held_commands_per_second():
    dt = 0.5
    held = np.array([0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 1.0])[:, None]  # commands every 2 samples
    table = metrics.metric_table(np.zeros_like(held), held, dt, control_every=2, cutoff=0.1)
    assert table[0, metrics.M_CHATTER_TV] == (2.0 + 1.0) / (6 * dt)
    assert table[0, metrics.M_CHATTERING] == 3.0


# Noise and torque limits, no torque filter (which would smooth the noise away).
NOISY = {
    "sim.t_final": 0.1,
    "sim.tau_max": [60.0, 40.0],
    "noise.q_std": 1e-4,
    "noise.dq_std": 1e-3,
    "noise.seed": 3,
}
DTS = (2e-4, 1e-4, 5e-5, 2.5e-5)


def _chatter(**fields):
    res = robosmc.simulate(robosmc.paper_scenario("smc").replace(**{**NOISY, **fields}))
    return res, {k: res.loop_metrics[k] for k in ("chatter_hf", "chatter_tv", "chattering")}


def test_new_chattering_measures_converge_in_dt_where_tv_does_not():
    """Fixed control period T_c = 4e-4 s, the plant step halved: the successive differences
    of chatter_hf and chatter_tv shrink. With the control period following the step
    (control_every = 1), the noise makes a new torque every step and TV grows."""
    fixed = []
    for dt in DTS:
        res, m = _chatter(**{"sim.dt": dt, "sim.control_every": round(4e-4 / dt)})
        fixed.append(m)
    for name in ("chatter_hf", "chatter_tv"):
        diffs = [np.abs(b[name] - a[name]) for a, b in itertools.pairwise(fixed)]
        floor = 1e-9 * fixed[-1][name]  # chatter_tv: the same control samples, to rounding
        for coarse, fine in itertools.pairwise(diffs):
            assert np.all((fine < coarse) | (fine < floor)), (name, diffs)
        assert np.all(diffs[-1] < 1e-2 * fixed[-1][name]), (name, diffs)
    tv = np.array([_chatter(**{"sim.dt": dt})[1]["chattering"] for dt in DTS])
    assert np.all(tv[1:] > 1.3 * tv[:-1]), tv
    # The recorded arrays give the loop's numbers at a control period of several steps.
    m = metrics.summary(res)
    for key in ("chatter_hf", "chatter_tv"):
        np.testing.assert_array_equal(m[key], res.loop_metrics[key])

"""The hardware stages of the sampled-data loop (docs/model.md §7, docs/hardware.md).

Three stages wrap the law in :func:`robosmc.sim.loop.advance`, each off by default:

* :func:`measure` — what the controller sees at a control sample ``t_c = c T_c``: the
  plant's q (and dq) plus Gaussian noise, quantized by the encoder, delayed by ``d``
  control samples, then differentiated by the chosen dq estimator;
* :func:`actuate` — what becomes of the torque the law computes: transport delay, the
  motor's first-order lag, a rate limit, the saturation;
* :func:`friction_sub` — the joint friction of the plant, subtracted from the torque at
  every RK4 stage (the controller does not know it).

They are plain functions in the numba subset (:func:`robosmc._jit.jitable`) with no branch
on a scenario's parameters: every estimator is computed and the chosen one picked by
weights, the delay lines are shift registers of :data:`SLOTS` rows (every row at a constant
index) read by weights, so that one compiled loop serves every combination of stages,
delays and estimators, in the batched engine's SIMD lanes (:mod:`robosmc.sim.lanes`) too.
Of those rows a run shifts and reads the first ``rows`` (``sensing.rows``,
``actuation.rows``): all of them in single runs; in a batch whose delays are all at most
:data:`SHORT_DELAY`, :data:`SHORT_ROWS`, a compile-time constant. Row ``s`` holds the
same value whatever the count, so the numbers do not depend on it.

A stage's state lives in the rows of an array the caller owns (``sens`` (SENSOR_ROWS, n),
``act`` (ACTUATOR_ROWS, n)): the loop keeps them in its work rows, and a user's own loop
(``robosmc.Controller``) may keep them anywhere.
"""

from __future__ import annotations

import math

import numpy as np

from robosmc._jit import jitable
from robosmc._vmath import cbrt, exp_pade_in_range, pow2, select
from robosmc.config import DQ_ESTIMATORS, MAX_DELAY
from robosmc.rng import gauss_pair

N_ESTIMATORS = len(DQ_ESTIMATORS)
SLOTS = MAX_DELAY + 1  # rows of a delay line: a delay of d <= MAX_DELAY control samples
# The rows a batch shifts and reads where none of its delays exceeds SHORT_DELAY: a delay line
# costs each of its rows at every control sample, and delays of 0-2 samples are the usual.
SHORT_DELAY = 2
SHORT_ROWS = SHORT_DELAY + 1
DQ_EXACT, DQ_DIFFERENCE, DQ_FILTERED, DQ_LEVANT = (
    DQ_ESTIMATORS.index(name) for name in ("exact", "difference", "filtered", "levant")
)
# Levant's second-order differentiator: lambda_0, lambda_1, lambda_2 of his recursive form
# (Levant 2003), the loop running the equivalent non-recursive form (levant_gains,
# docs/model.md §7).
LEVANT_LAMBDA = (1.1, 1.5, 2.0)
# Rows of the sensor's state: the delay lines of q_m and dq_m, the previous (delayed) q_m,
# the low-pass output, Levant's z0, z1, z2; then the estimates of the sample (scratch).
S_RING_Q = 0
S_RING_DQ = SLOTS
S_PREV = 2 * SLOTS
S_LOWPASS = S_PREV + 1
S_Z0 = S_PREV + 2
S_Z1 = S_PREV + 3
S_Z2 = S_PREV + 4
S_DIFF = S_PREV + 5
S_LEVANT = S_PREV + 6
SENSOR_ROWS = S_PREV + 7
# Rows of the actuator's state: the delay line of the commanded torque.
ACTUATOR_ROWS = SLOTS
# Rows of a friction table (5, n): b, f_c, f_s, 1 / v_s, 1 / v_eps (the velocities' inverses:
# a product where the formula divides, the division being a SIMD lane's slowest operation).
F_VISCOUS, F_COULOMB, F_BREAKAWAY, F_INV_STRIBECK, F_INV_SMOOTHING = range(5)
FRICTION_ROWS = 5


# --------------------------------------------------------------------------- the plant


@jitable
def friction_torque(fr, i, v):
    """The friction torque of joint ``i`` at velocity ``v`` (docs/model.md §7).

    ``tau_f = b v + (f_c + (f_s - f_c) exp(-(v / v_s)^2)) tanh(v / v_eps)`` with the rows of
    the friction table ``fr`` (5, n): b, f_c, f_s, 1 / v_s, 1 / v_eps (:data:`F_VISCOUS` …).
    Both exponentials come from :func:`robosmc._vmath.exp_pade_in_range` as fractions,
    ``exp(-u^2) = 2^n1 (q1 + p1) / d1`` and ``exp 2x = e / d2`` (``e = 2^n2 (q2 + p2)``), so
    that ``tanh x = (e - d2) / (e + d2)`` and the level share one division:
    ``(f_c d1 + (f_s - f_c) 2^n1 (q1 + p1)) (e - d2) / (d1 (e + d2))``. ``x`` is clamped to
    ±20 (tanh 20 is 1 to double precision), so ``e`` stays finite, and ``u^2`` to 600.
    Within 2e-16 of the formula evaluated by numpy where |tau_f| is of order 1; NaN gives
    NaN.
    """
    fc = fr[F_COULOMB, i]
    u = v * fr[F_INV_STRIBECK, i]
    # exp(-600) = 2.6e-261: beyond, the Stribeck term is nothing beside f_c, and the clamp
    # keeps 2^n1 (f_s - f_c) out of the subnormal range, which x86 computes some hundred
    # times slower (an SIMD lane holding one stalls the whole vector).
    p1, q1, n1 = exp_pade_in_range(-min(u * u, 600.0))
    x = min(max(v * fr[F_INV_SMOOTHING, i], -20.0), 20.0)
    p2, q2, n2 = exp_pade_in_range(2.0 * x)
    d1 = q1 - p1
    d2 = q2 - p2
    e = (q2 + p2) * pow2(n2)
    level = fc * d1 + (fr[F_BREAKAWAY, i] - fc) * (q1 + p1) * pow2(n1)
    return fr[F_VISCOUS, i] * v + level * (e - d2) / (d1 * (e + d2))


@jitable
def friction_sub(fr, v, tau):
    """``tau[i] -= tau_f(v[i])`` for every joint: the friction at an RK4 stage's velocity."""
    for i in range(tau.shape[0]):
        tau[i] -= friction_torque(fr, i, v[i])


# --------------------------------------------------------------------------- sensing


@jitable
def lowpass_step(y, x, a):
    """One step of the first-order low-pass ``y_k = y_{k-1} + a (x_k - y_{k-1})``.

    With ``a = T_c / (T_c + 1 / (2 pi f_c))`` (:func:`lowpass_gain`) this is the backward-
    Euler discretisation of ``1 / (1 + s / (2 pi f_c))``.
    """
    return y + a * (x - y)


def lowpass_gain(t_control: float, cutoff: float) -> float:
    """The low-pass gain ``a = T_c / (T_c + 1 / (2 pi f_c))`` of :func:`lowpass_step`."""
    return t_control / (t_control + 1.0 / (2.0 * math.pi * cutoff))


def levant_gains(lipschitz: float) -> np.ndarray:
    """The gains ``[k0, k1, k2]`` of Levant's differentiator in its non-recursive form.

    ``k0 = lambda_2 L^(1/3)``, ``k1 = lambda_1 lambda_2^(1/2) L^(2/3)``, ``k2 = lambda_0 L``
    (docs/model.md §7) with Levant's ``(lambda_0, lambda_1, lambda_2) = (1.1, 1.5, 2)``
    (:data:`LEVANT_LAMBDA`), the gains of his recursive form (Levant 2003):
    ``z0' = v0 = -lambda_2 L^(1/3) |sigma|^(2/3) sign sigma + z1``,
    ``z1' = v1 = -lambda_1 L^(1/2) |z1 - v0|^(1/2) sign(z1 - v0) + z2``,
    ``z2' = -lambda_0 L sign(z2 - v1)``. There ``z1 - v0 = lambda_2 L^(1/3) |sigma|^(2/3)
    sign sigma``, whose square root is ``lambda_2^(1/2) L^(1/6) |sigma|^(1/3)`` with the sign
    of sigma, and ``z2 - v1`` has that sign too: the two forms are one system, the
    non-recursive one with the gains ``(2, 1.5 sqrt 2, 1.1) = (2, 2.12, 1.1)``.
    """
    l0, l1, l2 = LEVANT_LAMBDA
    return np.array(
        [
            l2 * lipschitz ** (1.0 / 3.0),
            l1 * math.sqrt(l2) * lipschitz ** (2.0 / 3.0),
            l0 * lipschitz,
        ]
    )


@jitable
def _ring_push(ring, row0, first, i, x, rows):
    """Shift delay line ``ring[row0 : row0 + rows, i]`` by one row and write ``x`` at row 0.

    After the push at control sample ``c``, row ``s < rows`` holds the value of sample
    ``max(c - s, 0)``: at the ``first`` (c = 0) every row takes ``x`` (a select). Every
    row's index is a constant, so the SIMD lanes' loop vectorizes (a store at a row that
    depends on ``c`` defeats LLVM's proof that the lanes do not overlap).
    """
    for s in range(rows - 1, 0, -1):  # first: the same in every SIMD lane (a select)
        ring[row0 + s, i] = select(first, x, ring[row0 + s - 1, i])
    ring[row0, i] = x


@jitable
def _ring_read(ring, row0, read, i, rows):
    """``ring[row0 + read, i]``, read as ``sum_{s < rows} ring[row0 + s, i] * (s == read)``.

    ``read`` may differ from one SIMD lane to the next; each row's address does not, so the
    lanes' loop vectorizes (a chain of selects, or an indexed load, becomes a load from a
    per-lane address, which it does not). Exact for finite values: the other rows add zeros.
    """
    x = 0.0
    for s in range(rows):
        x += ring[row0 + s, i] * select(s == read, 1.0, 0.0)
    return x


@jitable
def measure(sensing, first, t_control, q, dq, rng, sens, qm, dqm):
    """What the controller sees at control sample ``c`` (time ``c T_c``): ``qm``, ``dqm``.

    In this order (docs/model.md §7): the plant's ``q``, ``dq`` plus Gaussian noise of
    ``sensing.noise_std`` (drawn from ``rng`` where a std is not 0, or always with
    ``sensing.draw_always``); q quantized by the encoder,
    ``q_m = r round(q / r)`` (``r = sensing.resolution``, 0: ideal); both delayed by
    ``sensing.delay = d`` control samples (before ``c = d`` the measurement of ``c = 0``);
    then dq from the estimator that ``sensing.dq_weights`` (one-hot over
    :data:`robosmc.config.DQ_ESTIMATORS`) picks: the delayed noisy dq ("exact"), the difference
    ``(q_m,c - q_m,c-1) / T_c`` (0 at c = 0), that difference low-passed
    (:func:`lowpass_step`, ``sensing.lowpass``), or Levant's differentiator of order 2 by
    forward Euler at ``T_c`` (its state starting at ``(q_m,0, 0, 0)``, its output z1).

    Parameters
    ----------
    sensing : Sensing record (:mod:`robosmc.sim.kernel_io`).
    first : bool
        Whether this is the first control sample, c = 0 at t = 0: the stages' state is
        reset there (a flag, not the index c, which the stages need for nothing else: the
        batched engine's lanes then need no division to find it).
    t_control : float
        The control period T_c [s].
    q, dq : (n,) the plant's state; rng : the noise generator (:mod:`robosmc.rng`).
    sens : (SENSOR_ROWS, n) the stage's state, carried from one control sample to the next.
    qm, dqm : (n,) out: the measurement.
    """
    noise_std = sensing.noise_std
    n = q.shape[0]
    q_noisy = noise_std[0] != 0.0
    dq_noisy = noise_std[1] != 0.0
    # Each element written once on either path: a store of select(c, x, old) after a store
    # of old lets LLVM store x under the mask c in the batched engine's lanes (a masked
    # store, some ten times a plain one; benchmarks/lanes_probe.py).
    if sensing.draw_always or q_noisy or dq_noisy:
        for i in range(n):  # a std of 0 adds nothing (not even a -0 to a +0)
            zq, zdq = gauss_pair(rng)
            qm[i] = select(q_noisy, q[i] + noise_std[0] * zq, q[i])
            dqm[i] = select(dq_noisy, dq[i] + noise_std[1] * zdq, dq[i])
    else:
        for i in range(n):
            qm[i] = q[i]
            dqm[i] = dq[i]
    if not sensing.on:
        return
    resolution = sensing.resolution
    weights = sensing.dq_weights
    a = sensing.lowpass
    g0 = sensing.levant[0]
    g1 = sensing.levant[1]
    g2 = sensing.levant[2]
    read = sensing.delay
    rows = sensing.rows
    # Short loops over the joints, one step each, so that LLVM unrolls every one of them
    # (the lanes' loop vectorizes only without an inner loop left).
    for i in range(n):  # the encoder, into the delay lines
        r = resolution[i]
        x = qm[i]
        # select() takes both values: the ideal encoder (r = 0) divides by 1 instead.
        coded = r * np.rint(x / select(r > 0.0, r, 1.0))
        _ring_push(sens, S_RING_Q, first, i, select(r > 0.0, coded, x), rows)
        _ring_push(sens, S_RING_DQ, first, i, dqm[i], rows)
    for i in range(n):  # the delayed pair
        qm[i] = _ring_read(sens, S_RING_Q, read, i, rows)
    for i in range(n):
        dqm[i] = _ring_read(sens, S_RING_DQ, read, i, rows)
    # The estimators' start at c = 0: a difference of 0, Levant's state (q_m,0, 0, 0); by
    # selects on a condition that is the same in every SIMD lane (a branch would stop the
    # lanes' vectorizer).
    for i in range(n):
        sens[S_PREV, i] = select(first, qm[i], sens[S_PREV, i])
        sens[S_LOWPASS, i] = select(first, 0.0, sens[S_LOWPASS, i])
        sens[S_Z0, i] = select(first, qm[i], sens[S_Z0, i])
        sens[S_Z1, i] = select(first, 0.0, sens[S_Z1, i])
        sens[S_Z2, i] = select(first, 0.0, sens[S_Z2, i])
    for i in range(n):  # the difference and the low-pass
        diff = (qm[i] - sens[S_PREV, i]) / t_control
        sens[S_PREV, i] = qm[i]
        sens[S_DIFF, i] = diff
        sens[S_LOWPASS, i] = lowpass_step(sens[S_LOWPASS, i], diff, a)
    for i in range(n):  # Levant's differentiator: its output z1, then one Euler step
        z0 = sens[S_Z0, i]
        z1 = sens[S_Z1, i]
        z2 = sens[S_Z2, i]
        sens[S_LEVANT, i] = z1
        sigma = z0 - qm[i]
        sign = select(sigma > 0.0, 1.0, 0.0) - select(sigma < 0.0, 1.0, 0.0)
        root = cbrt(abs(sigma))
        sens[S_Z0, i] = z0 + t_control * (z1 - g0 * root * root * sign)
        sens[S_Z1, i] = z1 + t_control * (z2 - g1 * root * sign)
        sens[S_Z2, i] = z2 - t_control * g2 * sign
    for i in range(n):  # the chosen estimate, by weights 0 and 1 (exact for finite values)
        dqm[i] = (
            dqm[i] * weights[DQ_EXACT]
            + sens[S_DIFF, i] * weights[DQ_DIFFERENCE]
            + sens[S_LOWPASS, i] * weights[DQ_FILTERED]
            + sens[S_LEVANT, i] * weights[DQ_LEVANT]
        )


# --------------------------------------------------------------------------- actuation


@jitable
def actuate(actuation, first, tau_cmd, act, tau):
    """The torque applied from control sample ``c`` on, from the commanded ``tau_cmd``
    (``first``: c = 0, where the delay line starts).

    In this order (docs/model.md §7): a transport delay of ``actuation.delay = d`` control
    samples (before ``c = d``: the first commanded torque); the motor's first-order lag
    ``tau <- alpha tau + (1 - alpha) u`` (``alpha = exp(-T_c / T_m)``, the exact
    discretisation over ``T_c``; ``actuation.filter_alpha``, 0: none); the rate limit
    ``|tau_c - tau_c-1| <= rho T_c`` (``actuation.rate_step``); the saturation
    ``|tau| <= actuation.tau_max``. ``tau`` (n,) holds the applied torque of the previous
    control sample on entry (0 before the first), the new one on return: the lag, the rate
    limit and the saturation act on the torque the motor delivers, which therefore never
    leaves the saturation bounds. ``act`` (ACTUATOR_ROWS, n) is the delay line's state.
    """
    tau_max = actuation.tau_max
    filter_alpha = actuation.filter_alpha
    on = actuation.on
    rate_step = actuation.rate_step
    read = actuation.delay
    rows = actuation.rows
    for i in range(tau.shape[0]):
        u = tau_cmd[i]
        if on:
            _ring_push(act, 0, first, i, u, rows)
            u = _ring_read(act, 0, read, i, rows)
        if filter_alpha > 0.0:
            u = filter_alpha * tau[i] + (1.0 - filter_alpha) * u
        if on:
            step = rate_step[i]
            change = u - tau[i]
            u = select(change > step, tau[i] + step, u)
            u = select(change < -step, tau[i] - step, u)
        if u > tau_max[i]:
            u = tau_max[i]
        elif u < -tau_max[i]:
            u = -tau_max[i]
        tau[i] = u

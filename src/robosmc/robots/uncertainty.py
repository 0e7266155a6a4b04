"""The controller's nominal model, derived from the true one (docs/model.md §1, eq. 2–4).

The paper's controller knows the link masses 20 % low (Table 1: m̂ = 0.8 m). For a URDF
robot the same uncertainty is a scaling of each moving body's inertial parameters:

* :func:`scale_inertia` multiplies each body's mass **and** its rotational inertia about
  its centre of mass by a factor (one for all bodies, or one per body); the centre of mass
  stays where it is. The body's first and second moments about the joint frame therefore
  scale by the same factor, so the scaled body is physically consistent whenever the
  original is, and ``M``, ``C`` and ``G`` of the links all scale by it.
* :func:`random_perturbation` draws one factor per body, uniformly in ``[low, high]``, from
  a seeded ``numpy.random.Generator`` (reproducible: the same seed gives the same model),
  and applies :func:`scale_inertia`. :func:`draw_factors` returns the factors alone.

Motor inertias (Pinocchio's ``armature``; the paper's J1, J2) are *not* scaled: the paper's
nominal model keeps them, and they belong to the drive rather than to the link. Lengths,
joint placements and gravity are not perturbed either.

For the analytic two-link arm, :func:`scale_inertia` scales the two point masses
(:meth:`TwoLinkParams.scaled_masses`), which is exactly the same uncertainty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any, TypeVar

import numpy as np

from robosmc.robots.base import Array

R = TypeVar("R")


def _factors(factor: float | Sequence[float] | Array, n_bodies: int) -> Array:
    arr = np.asarray(factor, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n_bodies, float(arr))
    if arr.shape != (n_bodies,):
        raise ValueError(
            f"factor must be a scalar or have one entry per moving body ({n_bodies}), "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"every factor must be finite and > 0, got {factor!r}")
    return arr


def scale_inertia(robot: R, factor: float | Sequence[float] | Array) -> R:
    """A copy of ``robot`` with every moving body's mass and inertia scaled by ``factor``.

    Parameters
    ----------
    robot : PinocchioRobot or TwoLinkArm
        The true model.
    factor : float or sequence (size n)
        One factor for all bodies (the paper's 0.8), or one per moving body (body i moves
        with joint i). Must be > 0.

    Returns
    -------
    PinocchioRobot or TwoLinkArm
        The scaled model, of the same type; armature (motor inertia), geometry and gravity
        are unchanged.

    Notes
    -----
    For body i with mass m_i, centre of mass c_i and rotational inertia I_i about c_i, the
    scaled body has ``(f_i m_i, c_i, f_i I_i)``. Its inertia about the joint frame,
    ``I_i + m_i [c_i]ₓᵀ[c_i]ₓ``, then scales by f_i too.

    Examples
    --------
    >>> from robosmc.robots.two_link import TwoLinkArm
    >>> nominal = scale_inertia(TwoLinkArm(), 0.8)
    >>> round(nominal.params.m1, 12), round(nominal.params.m2, 12)
    (0.4, 1.2)
    """
    from robosmc.robots.two_link import TwoLinkArm

    if isinstance(robot, TwoLinkArm):
        f = _factors(factor, 2)
        p = robot.params
        scaled = replace(p, m1=float(p.m1 * f[0]), m2=float(p.m2 * f[1]))
        return TwoLinkArm(scaled, robot.variant)  # type: ignore[return-value]

    from robosmc.robots.pinocchio_robot import PinocchioRobot, _pinocchio

    if not isinstance(robot, PinocchioRobot):
        raise TypeError(f"cannot scale the inertia of {type(robot).__name__}")
    pin = _pinocchio()
    model = robot.model
    f = _factors(factor, model.njoints - 1)
    inertias = []
    for i in range(1, model.njoints):
        body = model.inertias[i]
        inertias.append(
            pin.Inertia(
                f[i - 1] * body.mass,
                np.array(body.lever),
                f[i - 1] * np.array(body.inertia),
            )
        )
    return robot.with_body_inertias(inertias)  # type: ignore[return-value]


def draw_factors(
    n_bodies: int,
    low: float,
    high: float,
    *,
    rng: np.random.Generator | None = None,
    seed: int | None = None,
) -> Array:
    """``n_bodies`` factors drawn uniformly in ``[low, high]`` (size n_bodies).

    Exactly one of ``rng`` (a ``numpy.random.Generator``) and ``seed`` must be given: there
    is no hidden global randomness.
    """
    if (rng is None) == (seed is None):
        raise ValueError("give exactly one of rng= and seed=")
    if not (np.isfinite(low) and np.isfinite(high) and 0.0 < low <= high):
        raise ValueError(f"need 0 < low <= high (finite), got low={low!r}, high={high!r}")
    gen = rng if rng is not None else np.random.default_rng(seed)
    return gen.uniform(low, high, size=n_bodies)


def random_perturbation(
    robot: R,
    low: float,
    high: float,
    *,
    rng: np.random.Generator | None = None,
    seed: int | None = None,
) -> R:
    """``robot`` with each body's mass and inertia scaled by a random factor in [low, high].

    Parameters
    ----------
    robot : PinocchioRobot or TwoLinkArm
        The true model.
    low, high : float
        Bounds of the uniform factors, ``0 < low <= high`` (e.g. 0.7 and 1.3 for ±30 %).
    rng : numpy.random.Generator, optional
        Source of randomness (it advances by ``n`` draws).
    seed : int, optional
        Seed of a fresh ``numpy.random.default_rng``; exactly one of ``rng``, ``seed``.

    Returns
    -------
    PinocchioRobot or TwoLinkArm
        The perturbed model; the same seed gives the same model.
    """
    n_bodies = robot.n  # type: ignore[attr-defined]  # one moving body per joint
    return scale_inertia(robot, draw_factors(n_bodies, low, high, rng=rng, seed=seed))


def nominal_model(true: Any, cfg: Any) -> Any:
    """The controller's model of a Pinocchio robot ``true`` by a robot section's ``nominal``.

    ``"scale"``: :func:`scale_inertia` by ``mass_scale_nominal``; ``"random"``:
    :func:`random_perturbation` within ``perturbation_low``/``perturbation_high``, seeded by
    ``perturbation_seed``; ``"same"``: a copy of ``true``.
    """
    if cfg.nominal == "scale":
        return scale_inertia(true, cfg.mass_scale_nominal)
    if cfg.nominal == "random":
        return random_perturbation(
            true, cfg.perturbation_low, cfg.perturbation_high, seed=cfg.perturbation_seed
        )
    return true.__copy__()

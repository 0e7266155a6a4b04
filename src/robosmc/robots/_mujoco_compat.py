"""What robosmc needs of MuJoCo's Python bindings, and what differs between releases.

robosmc supports MuJoCo 3.14 to 4.x (the ``mujoco`` extra: ``mujoco>=3.14,<5``). It drives
MuJoCo through a small part of the bindings: the calls of
:mod:`robosmc.robots.mujoco_robot` and :mod:`robosmc.sim.mujoco_loop`, ``MjSpec`` (loading,
joint locking) and the enum members named in :data:`REQUIRED`. Across 3.14 – 4.x these are
the same; the one call whose form changed within the 3 line, the dense mass matrix, goes
through :func:`full_mass_matrix` here:

==================  =============================  =================================
releases            ``mj_fullM``                   the sparse inertia in ``MjData``
==================  =============================  =================================
3.3 – 3.9           ``mj_fullM(m, dst, qM)``       ``qM`` (from 3.3.3 also ``M``)
3.10                ``mj_fullM(m, d, dst)``        ``qM`` and ``M``
3.11 – 3.x, 4.x     ``mj_fullM(m, d, dst)``        ``M`` only (``qM`` is gone)
==================  =============================  =================================

Why 3.14 is the floor: older releases compile example-robot-data's Panda URDF into a
different robot than its URDF says (and than Pinocchio builds). Before 3.11 the static
bodies fused into the last link (the flange and the hand) put its centre of mass elsewhere
(M off by 0.14 kg m² on the diagonal); 3.11 – 3.13 leave M off by 2e-8 kg m². From 3.14 on
MuJoCo's and Pinocchio's dynamics of the Panda agree to 3e-14 relative
(``tests/test_mujoco.py``). Still older releases lack the ``mjDSBL_SPRING`` /
``mjDSBL_DAMPER`` flags (before 3.3.6) and ``MjSpec.delete`` (before 3.3.4).

:func:`unsupported` says why an installed MuJoCo will not do (older than
:data:`MIN_VERSION`, or lacking a name of :data:`REQUIRED`, or another ``mj_fullM``);
:func:`robosmc.robots.mujoco_robot.mujoco_module` refuses such a MuJoCo in one line, rather
than failing later inside a run or quietly simulating another robot, and
``tests/test_mujoco.py`` holds the installed MuJoCo to all of it.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

# The oldest release robosmc supports (the ``mujoco`` extra's lower bound; see above).
MIN_VERSION = "3.14"

# Every name robosmc takes from the ``mujoco`` module: "a.b" is attribute b of a.
REQUIRED: tuple[str, ...] = (
    "MjModel",
    "MjData",
    "MjSpec.from_file",
    "MjSpec.from_string",
    "MjSpec.compile",
    "MjSpec.delete",
    "MjSpec.joint",
    "FatalError",
    "mj_forward",
    "mj_inverse",
    "mj_step",
    "mj_resetData",
    "mj_RungeKutta",
    "mj_Euler",
    "mj_implicit",
    "mj_fullM",
    "mj_mulM",
    "mj_versionString",
    "mjtDisableBit.mjDSBL_ACTUATION",
    "mjtDisableBit.mjDSBL_CONSTRAINT",
    "mjtDisableBit.mjDSBL_CONTACT",
    "mjtDisableBit.mjDSBL_LIMIT",
    "mjtDisableBit.mjDSBL_DAMPER",
    "mjtDisableBit.mjDSBL_SPRING",
    "mjtDisableBit.mjDSBL_FRICTIONLOSS",
    "mjtIntegrator.mjINT_RK4",
    "mjtIntegrator.mjINT_EULER",
    "mjtIntegrator.mjINT_IMPLICIT",
    "mjtIntegrator.mjINT_IMPLICITFAST",
    "mjtJoint.mjJNT_HINGE",
    "mjtJoint.mjJNT_SLIDE",
    "mjtEq.mjEQ_JOINT",
    "mjtTrn.mjTRN_JOINT",
)


def missing_api(mujoco: Any) -> list[str]:
    """The names of :data:`REQUIRED` that the module ``mujoco`` lacks (empty: all there)."""
    missing = []
    for name in REQUIRED:
        obj = mujoco
        for part in name.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                missing.append(name)
                break
    return missing


def fullm_takes_data(mujoco: Any) -> bool:
    """Whether this MuJoCo's ``mj_fullM`` is ``(m, d, dst)`` (3.10 on) or ``(m, dst, M)``.

    Read from the binding's signature (its docstring's first line), which names the
    argument types: ``MjData`` second in the newer form.
    """
    doc = (getattr(mujoco.mj_fullM, "__doc__", None) or "").strip().splitlines()
    head = doc[0] if doc else ""
    if "MjData" in head:
        return True
    if "MjModel" in head:
        return False
    raise RuntimeError(f"unknown signature of mujoco.mj_fullM: {head!r}")


def full_mass_matrix(mujoco: Any, model: Any, data: Any, out: np.ndarray) -> None:
    """The dense joint-space inertia ``M(q)`` (armature included) into ``out`` (nv x nv).

    ``data`` must hold the inertia for its ``qpos`` (after ``mj_forward``, or ``mj_crb``);
    ``out`` is a C-contiguous float64 array; ``mj_fullM`` writes both triangles.
    """
    mujoco.mj_fullM(model, data, out)


def version_tuple(version: str) -> tuple[int, ...]:
    """``"3.14.0"`` -> ``(3, 14, 0)``: the leading numbers of a release string."""
    return tuple(int(x) for x in re.findall(r"\d+", version.split("+")[0])[:3])


def unsupported(mujoco: Any) -> str | None:
    """Why robosmc cannot use the module ``mujoco`` (one clause), or None.

    A release older than :data:`MIN_VERSION`, names of :data:`REQUIRED` it lacks, or an
    ``mj_fullM`` of another form than ``(m, d, dst)``.
    """
    version = str(getattr(mujoco, "__version__", "0"))
    if version_tuple(version) < version_tuple(MIN_VERSION):
        return f"mujoco {version} is older than {MIN_VERSION}"
    missing = missing_api(mujoco)
    if missing:
        return f"mujoco {version} lacks {', '.join(missing)}"
    if not fullm_takes_data(mujoco):
        return f"mujoco {version}'s mj_fullM is not mj_fullM(m, d, dst)"
    return None

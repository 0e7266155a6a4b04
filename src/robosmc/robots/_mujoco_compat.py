"""What differs between the MuJoCo releases robosmc supports (3.3.6 to 4.x), in one place.

robosmc drives MuJoCo through a small part of its Python bindings: the calls of
:mod:`robosmc.robots.mujoco_robot` and :mod:`robosmc.sim.mujoco_loop`, the enum members
named in :data:`REQUIRED`, ``MjSpec`` (loading, joint locking). Across the supported lines
these are the same but for the dense mass matrix:

==================  =============================  =================================
releases            ``mj_fullM``                   the sparse inertia in ``MjData``
==================  =============================  =================================
3.3.6 – 3.9         ``mj_fullM(m, dst, qM)``       ``qM`` (from 3.3.3 also ``M``)
3.10                ``mj_fullM(m, d, dst)``        ``qM`` and ``M``
3.11 – 3.x, 4.x     ``mj_fullM(m, d, dst)``        ``M`` only (``qM`` is gone)
==================  =============================  =================================

:func:`full_mass_matrix` hides that; :func:`urdf_keep_mesh_paths` the one difference in
compiling a URDF (before 3.7 MuJoCo keeps only the file names of its meshes). Before
3.3.6 the bindings lack the ``mjDSBL_SPRING`` / ``mjDSBL_DAMPER`` flags (``disable``),
before 3.3.4 ``MjSpec.delete`` (joint locking): hence the lower bound of the ``mujoco``
extra. :func:`missing_api` lists what an installed MuJoCo lacks
of :data:`REQUIRED`; :func:`robosmc.robots.mujoco_robot.mujoco_module` refuses a MuJoCo
that lacks any of it, in one line, rather than failing later inside a run, and
``tests/test_mujoco.py`` holds the installed MuJoCo to it.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

# The oldest release with everything robosmc uses (the ``mujoco`` extra's lower bound).
MIN_VERSION = "3.3.6"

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

    ``data`` must hold ``M`` for its ``qpos`` (after ``mj_forward``, or ``mj_crb``);
    ``out`` is a C-contiguous float64 array. ``mj_fullM`` writes both triangles.
    """
    if fullm_takes_data(mujoco):
        mujoco.mj_fullM(model, data, out)
    else:
        mujoco.mj_fullM(model, out, data.qM)


_MUJOCO_ELEMENT = re.compile(r"<\s*mujoco[\s>/]")
_ROBOT_ELEMENT = re.compile(r"<\s*robot(?:\s[^>]*)?>")


def urdf_keep_mesh_paths(text: str) -> str:
    """A URDF's text with MuJoCo told to keep its mesh paths' folders.

    MuJoCo reads a URDF's ``<mujoco><compiler …/></mujoco>`` extension; releases before
    3.7 strip the folders of a URDF's mesh file names by default (``strippath``), newer
    ones keep them. robosmc hands MuJoCo absolute mesh paths, so it adds
    ``<mujoco><compiler strippath="false"/></mujoco>`` (the same model on every release),
    unless the URDF has a ``<mujoco>`` extension of its own, which is left as it is.
    """
    if _MUJOCO_ELEMENT.search(text):
        return text
    return _ROBOT_ELEMENT.sub(
        lambda m: m[0] + '<mujoco><compiler strippath="false"/></mujoco>', text, count=1
    )

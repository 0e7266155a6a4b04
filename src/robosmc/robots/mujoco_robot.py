"""Robots simulated by MuJoCo: an MJCF file, a URDF that MuJoCo compiles, or the paper's arm.

A :class:`MujocoModel` wraps a compiled ``mujoco.MjModel`` (a private copy) and its
``MjData`` workspace, created on first use, and offers the two doors of the loop
(docs/model.md §1):

==========================  ============================================================
method                      MuJoCo
==========================  ============================================================
``forward_dynamics``        ``mj_forward`` with the torque in ``qfrc_applied``: ``qacc``
``inverse_dynamics``        ``mj_inverse``: ``qfrc_inverse``
``mass_matrix``             ``mj_fullM`` after ``mj_forward`` (symmetric)
``bias_torque``             ``qfrc_bias`` (``C dq + G``)
``gravity_torque``          ``qfrc_bias`` at ``dq = 0``
==========================  ============================================================

The joint torque of the controller enters through ``qfrc_applied``; the model's own
actuators are switched off (``mjDSBL_ACTUATION``), so that a model shipped with position
servos (as many are) is driven by the controller's torque alone. Everything else of the
model stays as the file says: joint damping, ``frictionloss``, armature, joint limits,
contacts and the integrator. ``disable`` switches some of them off (for cross-checks
against Pinocchio's rigid-body dynamics, which have none of them).

Where a model comes from (:func:`load_model`):

* an MJCF file, read by ``mujoco.MjSpec`` (meshes relative to the file, as MuJoCo resolves
  them);
* a URDF, which MuJoCo compiles itself: ``package://`` mesh paths are resolved against the
  URDF's folders and the installed example-robot-data, visual geometry is discarded (the
  collision geometry stays);
* the paper's two-link arm, shipped as ``robots/data/two_link.xml``, written by
  :func:`two_link_mjcf` from :class:`~robosmc.robots.two_link.TwoLinkParams` (Table 1).

Joints may be *locked* (``lock_joints``, a gripper's fingers): they are deleted from the
model, their bodies welded to the parent at the joint's reference position (0), and
equality constraints and actuators on them go with them; Pinocchio locks the same joints
at the same position, so the two models agree. Accepted joints are hinges and slides only
(``nq == nv``); a free or ball joint is refused with a clear message.

Refused, naming the field (``robot.mjcf`` …): an include, mesh or other asset file that is
not a regular file (a FIFO, a device, a folder: MuJoCo would block on it or fail obscurely),
checked before MuJoCo opens anything; and after compiling, a body, joint or geom whose
parameters are not finite numbers (``mass="inf"``, ``armature="nan"``) or are physically
meaningless (a negative mass, inertia, armature, damping, frictionloss or stiffness)
(:func:`check_model_parameters`).

MuJoCo (PyPI ``mujoco``, 3.14 to 4.x) is an optional dependency (the ``robosmc[mujoco]``
extra) imported only when a model is built; what differs between its releases is
:mod:`robosmc.robots._mujoco_compat`'s.
"""

from __future__ import annotations

import copy
import difflib
import importlib
import math
import os
import re
import stat
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from robosmc.errors import ConfigError
from robosmc.limits import check_model_size
from robosmc.robots import _mujoco_compat
from robosmc.robots.base import Array, file_stamp
from robosmc.robots.pinocchio_robot import MissingDependencyError
from robosmc.robots.two_link import TwoLinkParams

MUJOCO_INSTALL_HINT = (
    f"pip install 'robosmc[mujoco]'  (installs mujoco >= {_mujoco_compat.MIN_VERSION}, < 5)"
)

# What ``disable`` may switch off, and MuJoCo's flag for each.
DISABLE_CHOICES: tuple[str, ...] = ("contact", "limit", "damping", "frictionloss", "spring")
_DISABLE_FLAGS = {
    "contact": "mjDSBL_CONTACT",
    "limit": "mjDSBL_LIMIT",
    "damping": "mjDSBL_DAMPER",
    "frictionloss": "mjDSBL_FRICTIONLOSS",
    "spring": "mjDSBL_SPRING",
}
# What a rigid-body-only copy (a nominal model, a cross-check) switches off: every
# constraint (contacts, limits, frictionloss, equalities) and every passive force.
RIGID_BODY_FLAGS: tuple[str, ...] = ("mjDSBL_CONSTRAINT", "mjDSBL_SPRING", "mjDSBL_DAMPER")
# The integrators a scenario may ask for ("model": what the file says).
INTEGRATORS: dict[str, str] = {
    "RK4": "mjINT_RK4",
    "Euler": "mjINT_EULER",
    "implicit": "mjINT_IMPLICIT",
    "implicitfast": "mjINT_IMPLICITFAST",
}
# MuJoCo refuses a moving body without rotational inertia (it needs more than
# mjMINVAL = 1e-15 kg m²): the paper's point masses get this much about each axis, which
# changes M by 2e-14 kg m², below the rounding of its entries (about 1e-15 relative).
POINT_INERTIA = 1e-14


_CHECKED_MODULE: list[Any] = []  # the mujoco module once its API has been checked


def mujoco_module() -> Any:
    """Import MuJoCo, or say what to install (one line).

    A MuJoCo older than 3.14 or lacking part of the API robosmc uses
    (:func:`_mujoco_compat.unsupported`) is refused the same way, saying why.
    """
    try:
        mujoco = importlib.import_module("mujoco")
    except ImportError as exc:
        raise MissingDependencyError(
            f"MuJoCo robots need mujoco, which is not installed ({exc}); {MUJOCO_INSTALL_HINT}"
        ) from None
    if not _CHECKED_MODULE or _CHECKED_MODULE[0] is not mujoco:
        why = _mujoco_compat.unsupported(mujoco)
        if why is not None:
            raise MissingDependencyError(f"{why}, robosmc cannot use it; {MUJOCO_INSTALL_HINT}")
        _CHECKED_MODULE[:] = [mujoco]
    return mujoco


# --------------------------------------------------------------------------- the paper's arm


def two_link_mjcf(params: TwoLinkParams | None = None) -> str:
    """The MJCF text of the paper's two-link arm (eq. 17, Table 1) with ``params``.

    The same arm as ``robots/data/two_link.urdf``: point masses ``m_i`` at the link ends
    (``l_i`` along each link's x axis), joints about z, the plane of motion turned upright
    (a quarter turn about x) so that gravity along -z of the world gives
    ``G1 = g [(m1+m2) l1 cos q1 + m2 l2 cos(q1+q2)]``; the motor inertias ``J_i`` are the
    joints' armature (the diagonal of M); no limits, no damping. Capsules show the links;
    they carry no mass (the inertials are explicit) and cannot collide (adjacent bodies).

    Parameters
    ----------
    params : TwoLinkParams, optional
        Default: the true plant of Table 1, as shipped in ``robots/data/two_link.xml``.
    """
    p = params if params is not None else TwoLinkParams.paper_true()
    c = math.sqrt(0.5)
    r = repr
    return f"""<mujoco model="robosmc_two_link">
  <!--
    The paper's two-link arm (eq. 17, Table 1), for MuJoCo: written by
    robosmc.robots.mujoco_robot.two_link_mjcf from robosmc.robots.two_link.TwoLinkParams.
    Point masses at the link ends (inertia {POINT_INERTIA!r} kg m^2: MuJoCo's smallest), the
    motor inertias J1, J2 as joint armature, no limits, no damping.
  -->
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 {r(-p.g)}" integrator="RK4"/>
  <worldbody>
    <body name="base" quat="{r(c)} {r(c)} 0 0">
      <body name="link1">
        <joint name="joint1" type="hinge" axis="0 0 1" armature="{r(p.J1)}"/>
        <inertial pos="{r(p.l1)} 0 0" mass="{r(p.m1)}" diaginertia="{POINT_INERTIA!r} \
{POINT_INERTIA!r} {POINT_INERTIA!r}"/>
        <geom type="capsule" fromto="0 0 0 {r(p.l1)} 0 0" size="0.03" rgba="0.3 0.5 0.8 1"/>
        <body name="link2" pos="{r(p.l1)} 0 0">
          <joint name="joint2" type="hinge" axis="0 0 1" armature="{r(p.J2)}"/>
          <inertial pos="{r(p.l2)} 0 0" mass="{r(p.m2)}" diaginertia="{POINT_INERTIA!r} \
{POINT_INERTIA!r} {POINT_INERTIA!r}"/>
          <geom type="capsule" fromto="0 0 0 {r(p.l2)} 0 0" size="0.025" rgba="0.8 0.5 0.3 1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def two_link_mjcf_path() -> Path:
    """Path of the shipped MJCF of the paper's two-link arm (``robots/data/two_link.xml``)."""
    return Path(str(resources.files("robosmc.robots") / "data" / "two_link.xml"))


# --------------------------------------------------------------------------- loading


def _compile_error(field: str, path: Path, exc: Exception) -> ConfigError:
    detail = " ".join(str(exc).split())
    return ConfigError(field, f"{path}: MuJoCo cannot compile it ({detail})")


def _file_kind(path: Path) -> str | None:
    """What ``path`` is when it exists but is no regular file (``"a FIFO"`` …), else None."""
    try:
        mode = os.stat(path).st_mode  # follows links: what a reader would open
    except (OSError, ValueError):
        return None  # missing or unreadable: MuJoCo says so itself
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _refuse_special(path: Path, what: str, field: str) -> None:
    kind = _file_kind(path)
    if kind is not None:
        raise ConfigError(field, f"{what} {path} is {kind}, not a regular file")


def _resolve_mesh(name: str, urdf: Path, field: str = "urdf") -> str:
    """A URDF mesh path as a file MuJoCo can open (``package://`` resolved), else as is.

    Raises
    ------
    ConfigError
        If the file it names is not a regular file (a FIFO, a device, a folder).
    """
    if not name.startswith("package://"):
        path = Path(name)
        path = path if path.is_absolute() else (urdf.parent / path).resolve()
        _refuse_special(path, f"mesh of {urdf.name}:", field)
        return str(path)
    rest = name.removeprefix("package://")
    _, _, below = rest.partition("/")  # the path below the package's folder
    candidates = [folder / below for folder in urdf.parents]
    candidates += [folder / rest for folder in urdf.parents]
    try:
        from robosmc.robots.pinocchio_robot import _example_robot_data_dir

        share = _example_robot_data_dir().parent
        candidates += [share / rest, share.parent / rest]
    except MissingDependencyError:
        pass
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate.resolve())
    for candidate in candidates:  # none is a regular file: say what the path leads to
        if below:
            _refuse_special(candidate, f"mesh {name} of {urdf.name}:", field)
    return name


def _urdf_text(path: Path, field: str = "urdf") -> str:
    """The URDF's text with every mesh path made absolute (MuJoCo cannot read package://)."""
    text = path.read_text(encoding="utf-8")
    return re.sub(
        r'filename="([^"]*)"', lambda m: f'filename="{_resolve_mesh(m[1], path, field)}"', text
    )


# MJCF elements whose files are found in a <compiler> folder (else: the model's folder).
_ASSET_DIRS = {"mesh": "meshdir", "hfield": "meshdir", "skin": "meshdir", "texture": "texturedir"}
_FILE_ATTRIBUTE = re.compile(r"file(?:right|left|up|down|front|back)?")


def check_mjcf_files(path: str | Path, field: str = "mjcf") -> None:
    """Refuse an MJCF whose includes or asset files are not regular files, before MuJoCo
    opens any (a FIFO would block it for ever, a folder or a device fail obscurely).

    Follows ``<include file>`` (relative to the main file's folder, as MuJoCo does) and
    checks every ``file*`` attribute (meshes, height fields, skins, textures, models) in
    the folder MuJoCo looks in (``<compiler meshdir | texturedir | assetdir>``). Missing
    files and XML that does not parse are left to MuJoCo, which names them itself.

    Raises
    ------
    ConfigError
        Naming ``field``, the file, the element that refers to it and what it is.
    """
    main = Path(path)
    base = main.parent
    seen: set[Path] = set()
    pending = [main]
    trees = []
    while pending:
        current = pending.pop()
        if current in seen:
            continue
        seen.add(current)
        try:
            tree = ET.parse(current)
        except (ET.ParseError, OSError, ValueError):
            continue
        trees.append((current, tree))
        for element in tree.iter("include"):
            name = element.get("file")
            if name:
                target = base / name
                _refuse_special(target, f"include of {current.name}:", field)
                pending.append(target)
    folders: dict[str, str] = {}
    for _, tree in trees:
        for compiler in tree.iter("compiler"):
            for key in ("meshdir", "texturedir", "assetdir"):
                if compiler.get(key) is not None:
                    folders[key] = compiler.get(key, "")
    for current, tree in trees:
        for element in tree.iter():
            if element.tag == "include" or not isinstance(element.tag, str):
                continue
            key = _ASSET_DIRS.get(element.tag)
            folder = folders.get(key, folders.get("assetdir", "")) if key else ""
            for attribute, name in element.attrib.items():
                if _FILE_ATTRIBUTE.fullmatch(attribute) and name:
                    _refuse_special(
                        base / folder / name, f"{element.tag} file of {current.name}:", field
                    )


def _lock(spec: Any, lock_joints: Sequence[str], field: str) -> None:
    """Delete ``lock_joints`` from ``spec`` with their equalities and actuators."""
    mujoco = mujoco_module()
    names = [j.name for j in spec.joints]
    seen: set[str] = set()
    for name in lock_joints:
        if name not in names:
            close = difflib.get_close_matches(str(name), names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(field, f"unknown joint {name!r}{hint} (joints: {', '.join(names)})")
        if name in seen:
            raise ConfigError(field, f"joint {name!r} is listed twice")
        seen.add(name)
    if len(seen) == len(names):
        raise ConfigError(field, "every joint is locked: nothing left to control")
    for eq in list(spec.equalities):
        if eq.type == mujoco.mjtEq.mjEQ_JOINT and ({eq.name1, eq.name2} & seen):
            spec.delete(eq)
    for act in list(spec.actuators):
        if act.trntype == mujoco.mjtTrn.mjTRN_JOINT and act.target in seen:
            spec.delete(act)
    for name in seen:
        spec.delete(spec.joint(name))


def load_model(
    path: str | Path,
    *,
    lock_joints: Sequence[str] = (),
    field: str = "mjcf",
) -> Any:
    """Compile an MJCF or URDF file into a ``mujoco.MjModel``.

    Parameters
    ----------
    path : path-like
        The file; a root element ``<robot>`` is a URDF, ``<mujoco>`` an MJCF.
    lock_joints : sequence of str
        Joints to delete (welded at their reference position, 0), with the equality
        constraints and actuators that act on them.
    field : str
        The configuration field named in errors (``"mjcf"``, ``"urdf"``, ``"example"``).

    Raises
    ------
    ConfigError
        A missing file, a file, include or mesh that is not a regular file
        (:func:`check_mjcf_files`), a file MuJoCo cannot compile, an unknown joint to lock,
        or a model whose parameters are not finite or not physical
        (:func:`check_model_parameters`).
    MissingDependencyError
        If MuJoCo is not installed.
    """
    mujoco = mujoco_module()
    path = Path(path)
    kind = _file_kind(path)
    if kind is not None:
        raise ConfigError(field, f"{path} is {kind}, not a regular file")
    if not path.is_file():
        raise ConfigError(field, f"file not found: {path}")
    check_model_size(path, field)  # MuJoCo's compiler crashes on a chain of thousands
    try:
        head = path.read_text(encoding="utf-8", errors="replace")
        urdf = re.search(r"<\s*robot[\s>]", head) is not None and "<mujoco" not in head[:200]
        if urdf:
            spec = mujoco.MjSpec.from_string(_urdf_text(path, field))
        else:
            check_mjcf_files(path, field)
            spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise _compile_error(field, path, exc) from None
    if lock_joints:
        _lock(spec, tuple(lock_joints), "lock_joints")
    try:
        model = spec.compile()
    except ValueError as exc:
        raise _compile_error(field, path, exc) from None
    check_model_parameters(model, field, where=f"{path}: ")
    return model


# Model parameters that must be >= 0 (beyond finite), with the MJCF attribute of each.
_NON_NEGATIVE: dict[str, str] = {
    "body_mass": "mass",
    "body_inertia": "inertia",
    "dof_armature": "armature",
    "dof_damping": "damping",
    "dof_frictionloss": "frictionloss",
    "jnt_stiffness": "stiffness",
}
# Other parameters named by their MJCF attribute in messages (the rest by MjModel's name).
_ATTRIBUTES: dict[str, str] = {
    "body_pos": "pos",
    "body_quat": "quat",
    "body_ipos": "inertial pos",
    "body_iquat": "inertial quat",
    "jnt_pos": "pos",
    "jnt_axis": "axis",
    "jnt_range": "range",
    "jnt_springref": "springref",
    "geom_size": "size",
    "geom_pos": "pos",
    "geom_quat": "quat",
    "geom_friction": "friction",
}
_CHECKED_PREFIXES = ("body", "jnt", "dof", "geom")


def _element_name(model: Any, prefix: str, i: int) -> str:
    if prefix == "body":
        return f"body {model.body(i).name or f'#{i}'!r}"
    if prefix == "jnt":
        return f"joint {model.joint(i).name or f'#{i}'!r}"
    if prefix == "dof":
        j = int(model.dof_jntid[i])
        return f"joint {model.joint(j).name or f'#{j}'!r}"
    body = model.body(int(model.geom_bodyid[i])).name
    return f"geom {model.geom(i).name or f'#{i}'!r} of body {body!r}"


def check_model_parameters(model: Any, field: str = "mjcf", where: str = "") -> None:
    """Refuse a compiled model whose parameters are not finite, or not physical.

    MuJoCo compiles ``mass="inf"``, ``armature="nan"``, ``damping="-1"``; a run of such a
    model "diverges" at its first step. Checked: every floating-point parameter of the
    bodies, joints, degrees of freedom and geoms is a finite number; mass, inertia,
    armature, damping, frictionloss and stiffness are ``>= 0``; gravity is finite and the
    time step finite and positive.

    Parameters
    ----------
    model : mujoco.MjModel
    field : str
        The configuration field named in errors.
    where : str
        A prefix of the message (the file).

    Raises
    ------
    ConfigError
        One line naming ``field``, the body, joint or geom, the parameter and its value.
    """
    names = list(_NON_NEGATIVE) + list(_ATTRIBUTES)
    names += sorted(
        a
        for a in dir(model)
        if a.split("_", 1)[0] in _CHECKED_PREFIXES and "_" in a and a not in names
    )
    for attr in names:
        try:
            values = getattr(model, attr)
        except Exception:  # a property the bindings cannot read: nothing to check
            continue
        if not isinstance(values, np.ndarray) or values.dtype.kind != "f" or values.size == 0:
            continue
        rows = values.reshape(values.shape[0], -1)
        label = _NON_NEGATIVE.get(attr) or _ATTRIBUTES.get(attr) or attr
        bad = ~np.isfinite(rows)
        problem = "is not a finite number"
        if attr in _NON_NEGATIVE and not bad.any():
            bad = rows < 0.0
            problem = "must be >= 0"
        if bad.any():
            i = int(np.argwhere(bad.any(axis=1))[0, 0])
            value = rows[i].tolist()
            shown = value[0] if len(value) == 1 else value
            element = _element_name(model, attr.split("_", 1)[0], i)
            raise ConfigError(field, f"{where}{element}: {label} = {shown} {problem}")
    gravity = np.asarray(model.opt.gravity, dtype=float)
    if not np.all(np.isfinite(gravity)):
        raise ConfigError(field, f"{where}<option gravity> = {gravity.tolist()} is not finite")
    step = float(model.opt.timestep)
    if not (math.isfinite(step) and step > 0.0):
        raise ConfigError(field, f"{where}<option timestep> = {step} must be finite and > 0")


def check_mujoco_model(model: Any, field: str = "mjcf") -> None:
    """Refuse a model robosmc cannot drive: a free or ball joint, no joint at all, or
    parameters that are not finite or not physical (:func:`check_model_parameters`).

    Raises
    ------
    ConfigError
        Naming ``field``, the joint and its kind (or the parameter).
    """
    mujoco = mujoco_module()
    allowed = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
    for j in range(model.njnt):
        kind = mujoco.mjtJoint(model.jnt_type[j])
        if kind not in allowed:
            name = model.joint(j).name or f"#{j}"
            raise ConfigError(
                field,
                f"joint {name!r} is a {kind.name.removeprefix('mjJNT_').lower()} joint; "
                "robosmc drives hinge and slide joints only (nq == nv)",
            )
    if model.nv == 0:
        raise ConfigError(field, "the model has no degree of freedom (no movable joint)")
    check_model_parameters(model, field)


def mujoco_from_urdf(
    urdf: str | Path | None = None,
    *,
    example: str | None = None,
    lock_joints: Sequence[str] = (),
    armature: Sequence[float] | None = None,
    gravity: Sequence[float] | None = None,
) -> Any:
    """A URDF compiled by MuJoCo: a ``mujoco.MjModel`` for a simulation loop of your own.

    MuJoCo compiles URDF itself but cannot open ``package://`` mesh paths; this resolves
    them (against the URDF's folders and the installed example-robot-data, offline) and
    keeps the collision meshes (MuJoCo drops the visual ones). The model is MuJoCo's own:
    no actuators (a URDF declares none), the integrator and time step MuJoCo's defaults.
    :class:`robosmc.Controller` drives it through ``qfrc_applied``
    (``docs/controller.md``, "A MuJoCo plant from a URDF"); ``robosmc.simulate`` builds
    the same model for ``[robot] kind = "mujoco"`` with ``urdf`` or ``example``.

    Parameters
    ----------
    urdf : path-like, optional
        The URDF file.
    example : str, optional
        Instead of ``urdf``: a fixed-base robot of example-robot-data by name (``"panda"``).
    lock_joints : sequence of str
        Joints to weld at 0, with the equality constraints on them (the Panda's fingers:
        :data:`robosmc.robots.pinocchio_robot.PANDA_FINGERS`).
    armature : sequence of float (size n), optional
        Rotor inertia per remaining joint [kg m² or kg] (URDF has no field for it).
    gravity : sequence of 3 floats, optional
        Gravity in the world frame [m/s²]; default: MuJoCo's ``(0, 0, -9.81)`` (a URDF has
        none; robosmc's URDF robots default to ``g = 9.8``).

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    ConfigError
        Naming the argument: neither or both of ``urdf`` and ``example``, a missing file or
        mesh (or one that is not a regular file), a URDF MuJoCo cannot compile, an unknown
        example robot or a floating-base one, an unknown joint to lock, an armature of the
        wrong size, a gravity that is not 3 finite numbers.
    MissingDependencyError
        If MuJoCo (or, for ``example``, example-robot-data) is not installed.

    Examples
    --------
    >>> from robosmc.robots import mujoco_from_urdf
    >>> from robosmc.robots.pinocchio_robot import PANDA_FINGERS
    >>> model = mujoco_from_urdf(example="panda", lock_joints=PANDA_FINGERS)
    >>> model.nv, model.nmesh > 0
    (7, True)
    """
    if (urdf is None) == (example is None):
        raise ConfigError("urdf", "give one of urdf (a path) and example (a robot's name)")
    field = "urdf"
    if example is not None:
        from robosmc.robots.pinocchio_robot import _example_entry, example_urdf_path

        _, floating = _example_entry(example)
        if floating:
            raise ConfigError(
                "example", f"example robot {example!r} is a floating-base robot; not supported"
            )
        urdf, field = example_urdf_path(example), "example"
    model = load_model(urdf, lock_joints=lock_joints, field=field)
    set_armature_and_gravity(model, armature, gravity)
    return model


def set_armature_and_gravity(
    model: Any, armature: Sequence[float] | None, gravity: Sequence[float] | None
) -> None:
    """Set an ``MjModel``'s joint armature (one value per dof) and gravity (a 3-vector),
    each where given (None: the file's stands).

    Raises
    ------
    ConfigError
        Naming ``armature`` or ``gravity``: the wrong size, not finite, a negative armature.
    """
    if armature is not None:
        arr = np.asarray(armature, dtype=float)
        if arr.shape != (model.nv,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
            raise ConfigError(
                "armature", f"must be {model.nv} finite numbers >= 0, got {list(armature)!r}"
            )
        model.dof_armature[:] = arr
    if gravity is not None:
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ConfigError("gravity", f"must be 3 finite numbers, got {gravity!r}")
        model.opt.gravity[:] = g


# --------------------------------------------------------------------------- the robot


class MujocoModel:
    """A MuJoCo model as a robot: the plant's forward dynamics, or a nominal model.

    Build it with :meth:`from_file` (MJCF or URDF), :meth:`from_example` or
    :meth:`paper_two_link`; it copies the ``MjModel`` it is given, switches its actuators
    off and takes the controller's torque through ``qfrc_applied``.

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled model (copied).
    name : str
        A label for messages and reports.
    source : str
        Where the model came from.

    Examples
    --------
    >>> import numpy as np
    >>> from robosmc.robots.mujoco_robot import MujocoModel
    >>> arm = MujocoModel.paper_two_link()
    >>> q, dq, ddq = np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([1.0, -2.0])
    >>> tau = arm.inverse_dynamics(q, dq, ddq)
    >>> bool(np.allclose(arm.forward_dynamics(q, dq, tau), ddq))
    True
    """

    __slots__ = ("_data", "_model", "name", "source")

    def __init__(self, model: Any, *, name: str = "robot", source: str = "", field: str = "mjcf"):
        mujoco = mujoco_module()
        check_mujoco_model(model, field)
        self._model = copy.copy(model)
        self._model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        self._data = None
        self.name = name
        self.source = source

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        *,
        lock_joints: Sequence[str] = (),
        armature: Sequence[float] | None = None,
        gravity: Sequence[float] | None = None,
        disable: Sequence[str] = (),
        name: str | None = None,
        field: str = "mjcf",
    ) -> MujocoModel:
        """Load an MJCF file, or a URDF that MuJoCo compiles.

        Parameters
        ----------
        path : path-like
            The MJCF or URDF file.
        lock_joints : sequence of str
            Joints to weld at 0 (see :func:`load_model`).
        armature : sequence of float (size n), optional
            Rotor inertia per joint [kg m² or kg], replacing the model's ``dof_armature``.
        gravity : sequence of 3 floats, optional
            Gravitational acceleration in the world frame [m/s²]; default: the model's.
        disable : sequence of str
            Model features to switch off, any of :data:`DISABLE_CHOICES`.
        name : str, optional
            Label (default: the file's stem).
        field : str
            The configuration field named in errors.
        """
        path = Path(path)
        model = load_model(path, lock_joints=lock_joints, field=field)
        robot = cls(model, name=name or path.stem, source=str(path), field=field)
        robot._configure(armature, gravity, disable)
        return robot

    @classmethod
    def from_example(cls, name: str, **kwargs: Any) -> MujocoModel:
        """Robot ``name`` of example-robot-data (its URDF, compiled by MuJoCo).

        Keyword arguments as :meth:`from_file`. Floating-base robots are refused.
        """
        from robosmc.robots.pinocchio_robot import _example_entry, example_urdf_path

        _, floating = _example_entry(name)
        if floating:
            raise ConfigError(
                "example",
                f"example robot {name!r} is a floating-base robot; robosmc drives "
                "fixed-base robots only",
            )
        robot = cls.from_file(example_urdf_path(name), name=name, field="example", **kwargs)
        robot.source = f"example-robot-data:{name}"
        return robot

    @classmethod
    def paper_two_link(cls, **kwargs: Any) -> MujocoModel:
        """The paper's arm from the shipped ``robots/data/two_link.xml`` (Table 1)."""
        return cls.from_file(two_link_mjcf_path(), name="two_link", **kwargs)

    def _configure(
        self,
        armature: Sequence[float] | None,
        gravity: Sequence[float] | None,
        disable: Sequence[str],
    ) -> None:
        mujoco = mujoco_module()
        m = self._model
        given = armature is not None and len(armature) > 0  # () keeps the file's armature
        set_armature_and_gravity(m, armature if given else None, gravity)
        for what in disable:
            if what not in _DISABLE_FLAGS:
                raise ConfigError(
                    "disable",
                    f"unknown value {what!r}, expected one of {', '.join(DISABLE_CHOICES)}",
                )
            m.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, _DISABLE_FLAGS[what]))
        self._data = None

    # ------------------------------------------------------------------ description

    @property
    def n(self) -> int:
        """Number of degrees of freedom (``nq == nv``)."""
        return int(self._model.nv)

    @property
    def model(self) -> Any:
        """The ``MjModel`` (the robot's own: change it only through the methods here)."""
        return self._model

    @property
    def data(self) -> Any:
        """The ``MjData`` workspace of this instance (created on first use)."""
        if self._data is None:
            self._data = mujoco_module().MjData(self._model)
        return self._data

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the joints, in the order of q."""
        return tuple(self._model.joint(j).name for j in range(self._model.njnt))

    def copy_with(
        self,
        *,
        integrator: str | None = None,
        timestep: float | None = None,
        flags: Sequence[str] = (),
    ) -> MujocoModel:
        """A copy with another integrator (a key of :data:`INTEGRATORS`), step or flags.

        ``flags`` are names of ``mujoco.mjtDisableBit`` to set (``"mjDSBL_CONTACT"``, …;
        :data:`RIGID_BODY_FLAGS` leaves the rigid-body dynamics alone).
        """
        mujoco = mujoco_module()
        out = copy.copy(self)
        if integrator is not None:
            out._model.opt.integrator = int(getattr(mujoco.mjtIntegrator, INTEGRATORS[integrator]))
        if timestep is not None:
            out._model.opt.timestep = float(timestep)
        for flag in flags:
            out._model.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, flag))
        return out

    def rigid_body(self) -> MujocoModel:
        """A copy with every constraint and passive force off: ``M ddq + C dq + G`` only."""
        return self.copy_with(flags=RIGID_BODY_FLAGS)

    def moving_bodies(self) -> Array:
        """For each body, the index of the joint that moves it (-1: the world and what is
        welded to it); body b takes the joint of the body it is welded to."""
        m = self._model
        joint_of = np.full(m.nbody, -1, dtype=np.int64)
        for j in range(m.njnt):
            body = int(m.jnt_bodyid[j])
            if joint_of[body] < 0:
                joint_of[body] = j
        return joint_of[np.asarray(m.body_weldid, dtype=np.int64)]

    def scaled(self, factor: float | Sequence[float] | Array) -> MujocoModel:
        """A copy with every moving body's mass and inertia scaled (the nominal model).

        ``factor`` is one number, or one per joint (size n): each body takes the factor of
        the joint that moves it. The centre of mass stays where it is; the armature is not
        scaled (as :func:`robosmc.robots.uncertainty.scale_inertia` does for Pinocchio).
        """
        f = np.broadcast_to(np.asarray(factor, dtype=float), (self.n,))
        if not np.all(np.isfinite(f)) or np.any(f <= 0.0):
            raise ValueError(f"every factor must be finite and > 0, got {factor!r}")
        out = copy.copy(self)
        owner = self.moving_bodies()
        for b in range(out._model.nbody):
            if owner[b] >= 0:
                out._model.body_mass[b] *= f[owner[b]]
                out._model.body_inertia[b] *= f[owner[b]]
        return out

    def __copy__(self) -> MujocoModel:
        out = object.__new__(MujocoModel)
        out._model = copy.copy(self._model)
        out._data = None
        out.name = self.name
        out.source = self.source
        return out

    def __deepcopy__(self, memo: dict) -> MujocoModel:
        return self.__copy__()

    def __getstate__(self) -> dict[str, Any]:
        return {"model": self._model, "name": self.name, "source": self.source}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._model = state["model"]
        self._data = None
        self.name = state["name"]
        self.source = state["source"]

    def __repr__(self) -> str:
        return f"MujocoModel({self.name!r}, n={self.n}, source={self.source!r})"

    # ------------------------------------------------------------------ dynamics

    def _set_state(self, q: Array, dq: Array) -> Any:
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = dq
        return d

    def forward_dynamics(self, q: Array, dq: Array, tau: Array) -> Array:
        """Acceleration (size n) under joint torque ``tau`` (size n): ``mj_forward``.

        With the model's passive forces and constraints, where it has them on.
        """
        out = np.empty(self.n)
        self.forward_dynamics_into(q, dq, tau, out)
        return out

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """Joint torque (size n) that produces ``ddq`` (size n): ``mj_inverse``."""
        out = np.empty(self.n)
        self.inverse_dynamics_into(q, dq, ddq, out)
        return out

    def mass_matrix(self, q: Array) -> Array:
        """``M(q)`` (size n x n, symmetric), armature included: ``mj_fullM`` after
        ``mj_forward`` (:func:`robosmc.robots._mujoco_compat.full_mass_matrix`)."""
        mujoco = mujoco_module()
        d = self._set_state(q, np.zeros(self.n))
        mujoco.mj_forward(self._model, d)
        out = np.zeros((self.n, self.n))
        _mujoco_compat.full_mass_matrix(mujoco, self._model, d, out)
        return out

    def bias_torque(self, q: Array, dq: Array) -> Array:
        """``C(q, dq) dq + G(q)`` (size n): ``qfrc_bias``."""
        mujoco = mujoco_module()
        d = self._set_state(q, dq)
        mujoco.mj_forward(self._model, d)
        return np.array(d.qfrc_bias)

    def gravity_torque(self, q: Array) -> Array:
        """``G(q)`` (size n): ``qfrc_bias`` at ``dq = 0``."""
        return self.bias_torque(q, np.zeros(self.n))

    def forward_dynamics_into(self, q: Array, dq: Array, tau: Array, out: Array) -> None:
        """``mj_forward`` into ``out`` (all size n); unchecked, for the sampled-data loop."""
        mujoco = mujoco_module()
        d = self._set_state(q, dq)
        d.qfrc_applied[:] = tau
        mujoco.mj_forward(self._model, d)
        out[:] = d.qacc

    def inverse_dynamics_into(self, q: Array, dq: Array, ddq: Array, out: Array) -> None:
        """``mj_inverse`` into ``out`` (all size n); unchecked, for the sampled-data loop."""
        mujoco = mujoco_module()
        d = self._set_state(q, dq)
        d.qacc[:] = ddq
        mujoco.mj_inverse(self._model, d)
        out[:] = d.qfrc_inverse


# --------------------------------------------------------------------------- from a config

_PLANT_CACHE: dict[tuple, MujocoModel] = {}


def _plant_key(cfg: Any) -> tuple:
    stamps = (file_stamp(cfg.mjcf), file_stamp(cfg.urdf), file_stamp(cfg.nominal_urdf))
    return (
        cfg.mjcf,
        cfg.urdf,
        cfg.example,
        cfg.lock_joints,
        cfg.armature,
        cfg.g,
        cfg.disable,
        cfg.gravity,
        *stamps,
    )


def _default_g(cfg: Any) -> float:
    import msgspec

    return next(f.default for f in msgspec.structs.fields(type(cfg)) if f.name == "g")


def config_gravity(cfg: Any) -> tuple[float, float, float] | None:
    """The gravity a ``kind = "mujoco"`` section sets on its model: ``robot.gravity``, else
    ``(0, 0, -g)`` for a model that has none of its own (a URDF, an example robot, the
    paper's arm); None for an MJCF, which keeps its ``<option gravity>``."""
    if cfg.gravity is not None:
        return tuple(float(x) for x in cfg.gravity)  # type: ignore[return-value]
    if cfg.mjcf:
        return None
    return (0.0, 0.0, -float(cfg.g))


def load_plant(cfg: Any) -> MujocoModel:
    """The MuJoCo plant of a ``kind = "mujoco"`` robot section (loaded once per process).

    The model as its file says (damping, frictionloss, armature, limits, contacts, and an
    MJCF's gravity), gravity replaced where the section sets one (:func:`config_gravity`),
    the armature replaced where ``robot.armature`` is given, the features in
    ``robot.disable`` switched off. The integrator and the step are the run's (the loop sets
    them on its own copy).

    Raises
    ------
    ConfigError
        Naming ``robot.mjcf``, ``robot.urdf``, ``robot.example``, ``robot.lock_joints`` …;
        ``robot.g`` where it is set for an MJCF (whose own gravity stands: set
        ``robot.gravity`` to replace it).
    """
    key = _plant_key(cfg)
    if key not in _PLANT_CACHE:
        kwargs: dict[str, Any] = {
            "lock_joints": cfg.lock_joints,
            "armature": cfg.armature or None,
            "gravity": config_gravity(cfg),
            "disable": cfg.disable,
        }
        try:
            if cfg.example:
                plant = MujocoModel.from_example(cfg.example, **kwargs)
            elif cfg.mjcf or cfg.urdf:
                field = "mjcf" if cfg.mjcf else "urdf"
                plant = MujocoModel.from_file(cfg.mjcf or cfg.urdf, field=field, **kwargs)
            else:
                plant = MujocoModel.paper_two_link(**kwargs)
        except ConfigError as exc:
            field = exc.field if exc.field.startswith("robot") else f"robot.{exc.field}"
            raise ConfigError(field, str(exc).split(": ", 1)[-1]) from None
        if cfg.mjcf and cfg.gravity is None and cfg.g != _default_g(cfg):
            own = [float(x) for x in plant.model.opt.gravity]
            raise ConfigError(
                "robot.g",
                f"an MJCF keeps its own gravity {own} m/s², g = {cfg.g!r} would be ignored: "
                "set robot.gravity = [x, y, z] to replace it",
            )
        _PLANT_CACHE[key] = plant
    return _PLANT_CACHE[key]


def plant_gravity(cfg: Any) -> tuple[float, float, float]:
    """The gravity [m/s², world frame] of the plant of a ``kind = "mujoco"`` section."""
    return tuple(float(x) for x in load_plant(cfg).model.opt.gravity)  # type: ignore[return-value]


def nominal_source(cfg: Any) -> str:
    """Where the controller's model of a MuJoCo robot section comes from, in words."""
    if cfg.example:
        return f"Pinocchio on example-robot-data's {cfg.example!r} URDF"
    if cfg.urdf:
        return f"Pinocchio on {cfg.urdf}"
    if cfg.mjcf and cfg.nominal_urdf:
        return f"Pinocchio on {cfg.nominal_urdf}"
    if cfg.mjcf:
        return "MuJoCo's mj_inverse on a copy of the model with the nominal masses"
    return "Pinocchio on robots/data/two_link.urdf (Table 1)"


def _pinocchio_true(cfg: Any) -> Any:
    """The Pinocchio robot that mirrors ``cfg``'s plant (None: an MJCF-only model)."""
    from robosmc.robots.pinocchio_robot import PinocchioRobot, two_link_urdf_path

    kwargs: dict[str, Any] = {
        "lock_joints": cfg.lock_joints,
        "armature": cfg.armature or None,
        "gravity": plant_gravity(cfg),  # the plant's: an MJCF's own, or the section's
    }
    try:
        if cfg.example:
            return PinocchioRobot.from_example(cfg.example, **kwargs)
        if cfg.urdf or cfg.nominal_urdf:
            return PinocchioRobot.from_urdf(cfg.urdf or cfg.nominal_urdf, **kwargs)
    except ConfigError as exc:
        field = "nominal_urdf" if cfg.nominal_urdf and exc.field == "urdf" else exc.field
        raise ConfigError(f"robot.{field}", str(exc).split(": ", 1)[-1]) from None
    if cfg.mjcf:
        return None
    params = TwoLinkParams.paper_true()  # the shipped MJCF's J1, J2 (tested)
    kwargs["armature"] = cfg.armature or (params.J1, params.J2)
    return PinocchioRobot.from_urdf(two_link_urdf_path(), name="two_link", **kwargs)


def build_mujoco_robots(cfg: Any) -> tuple[MujocoModel, Any]:
    """``(plant, nominal)`` of a ``kind = "mujoco"`` robot section.

    The plant is :func:`load_plant`'s. The nominal model is Pinocchio's on the matching URDF
    (``urdf``, ``example``, ``nominal_urdf``, or the shipped URDF of the paper's arm),
    derived by ``robot.nominal`` exactly as for URDF robots; for an MJCF without a URDF it is
    MuJoCo's ``mj_inverse`` on a rigid-body copy of the plant (no constraints, no passive
    forces) whose moving bodies' masses and inertias are scaled by the same factors
    (``"scale"``, ``"random"``, ``"same"``).

    Raises
    ------
    ConfigError
        For a model that does not load, or a URDF whose joints differ from the plant's.
    """
    from robosmc.robots.uncertainty import draw_factors, nominal_model

    plant = load_plant(cfg)
    twin = _pinocchio_true(cfg)
    if twin is None:
        rigid = plant.rigid_body()
        if cfg.nominal == "scale":
            return plant, rigid.scaled(cfg.mass_scale_nominal)
        if cfg.nominal == "random":
            f = draw_factors(
                plant.n, cfg.perturbation_low, cfg.perturbation_high, seed=cfg.perturbation_seed
            )
            return plant, rigid.scaled(f)
        return plant, rigid
    nominal = nominal_model(twin, cfg)
    if tuple(nominal.joint_names) != plant.joint_names:
        field = "robot.nominal_urdf" if cfg.nominal_urdf else "robot"
        raise ConfigError(
            field,
            f"the URDF's joints {list(nominal.joint_names)} differ from MuJoCo's "
            f"{list(plant.joint_names)}",
        )
    return plant, nominal

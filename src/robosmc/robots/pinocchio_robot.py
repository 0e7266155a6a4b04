"""Robots described by URDF, with their dynamics from Pinocchio.

A :class:`PinocchioRobot` is a :class:`~robosmc.robots.base.RobotModel` whose every term is
one Pinocchio algorithm; no rigid-body algorithm is written here:

==========================  ============================================================
RobotModel method           Pinocchio
==========================  ============================================================
``mass_matrix``             ``crba`` (upper triangle, symmetrized here)
``coriolis_matrix``         ``computeCoriolisMatrix``
``gravity_torque``          ``computeGeneralizedGravity``
``bias_torque``             ``nonLinearEffects`` (= ``rnea(q, dq, 0)``)
``inverse_dynamics``        ``rnea``
``forward_dynamics``        ``aba``
==========================  ============================================================

Following Pinocchio's model / data split, the robot holds a *description* (a private copy
of a ``pinocchio.Model``, never mutated after construction) and a per-instance ``data``
workspace created on first use. The workspace is never pickled: an unpickled or copied
robot makes its own, so a robot can be sent to worker processes. One instance is not
thread-safe (its workspace is shared by its calls); give each thread its own copy.

What is accepted: a fixed base and one-degree-of-freedom revolute or prismatic joints
(any axis), so that ``nq == nv == n``. Joints may be *locked* at a position (a gripper's
fingers); Pinocchio then merges the locked bodies into their parents
(``buildReducedModel``). Refused with a clear message: a floating base, a continuous
(unbounded revolute) joint, whose configuration is (cos, sin) so that ``nq != nv``, and any
other joint kind (spherical, planar, mimic, ...).

Motor (rotor) inertias, which add to the diagonal of ``M`` only, are Pinocchio's
``model.armature``; URDF has no field for them, so they are passed to :meth:`from_urdf`
(``armature=``). Gravity is not part of a URDF either (``gravity=``; Pinocchio's default is
``(0, 0, -9.81)`` m/s² in the world frame).

Pinocchio (PyPI ``pin``) and example-robot-data are optional dependencies (the
``robosmc[robots]`` extra) imported only when a robot is built.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from robosmc.errors import ConfigError, RobosmcError
from robosmc.limits import check_model_size
from robosmc.robots.base import Array

INSTALL_HINT = "pip install 'robosmc[robots]'  (installs pin and example-robot-data)"

# Pinocchio joint kinds with one degree of freedom and nq == nv == 1.
SUPPORTED_JOINTS: dict[str, str] = {
    "JointModelRX": "revolute",
    "JointModelRY": "revolute",
    "JointModelRZ": "revolute",
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelPX": "prismatic",
    "JointModelPY": "prismatic",
    "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic",
}
_CONTINUOUS_JOINTS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ")
_CONTINUOUS_JOINTS += ("JointModelRevoluteUnboundedUnaligned",)
_FLOATING_JOINTS = ("JointModelFreeFlyer",)

# Robots of example-robot-data: name -> (path under its robots/ folder, floating base?).
# Read straight from the data wheel, so its Python loaders (a separate package,
# example-robot-data-loaders) are not needed; when they are installed, names missing here
# are looked up in their ROBOTS table.
EXAMPLE_ROBOTS: dict[str, tuple[str, bool]] = {
    "panda": ("panda_description/urdf/panda.urdf", False),
    "ur3": ("ur_description/urdf/ur3_robot.urdf", False),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", False),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", False),
    "z1": ("z1_description/urdf/z1.urdf", False),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", False),
    "asr_twodof": ("asr_twodof_description/urdf/TwoDofs.urdf", False),
    "finger_edu": ("finger_edu_description/robots/finger_edu.urdf", False),
    "baxter": ("baxter_description/urdf/baxter.urdf", False),
    "kinova": ("kinova_description/robots/kinova.urdf", False),
    "solo12": ("solo_description/robots/solo12.urdf", True),
    "anymal": ("anymal_b_simple_description/robots/anymal.urdf", True),
}

# The Panda's gripper: two prismatic fingers, locked (closed) for joint-space control.
PANDA_FINGERS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")


class MissingDependencyError(RobosmcError, ImportError):
    """An optional dependency (Pinocchio, example-robot-data) is not installed."""


def _pinocchio() -> Any:
    """Import Pinocchio, or say what to install."""
    try:
        return importlib.import_module("pinocchio")
    except ImportError as exc:
        raise MissingDependencyError(
            f"URDF robots need Pinocchio, which is not installed ({exc}); {INSTALL_HINT}"
        ) from None


def two_link_urdf_path() -> Path:
    """Path of the shipped URDF of the paper's two-link arm (``robots/data/two_link.urdf``)."""
    return Path(str(resources.files("robosmc.robots") / "data" / "two_link.urdf"))


# --------------------------------------------------------------------------- parsing


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ code writes to file descriptor 2 (urdfdom prints its reasons there)."""
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded interpreters): do not capture
        yield lines
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            for raw in text.splitlines():
                line = raw.strip()
                if line and not line.startswith("at line"):
                    lines.append(line.removeprefix("Error:").strip())


MAX_PATH_LENGTH = 4096  # characters of a path (Linux's PATH_MAX)
MAX_NAME_LENGTH = 255  # characters of one component of a path (NAME_MAX)
INERTIA_RTOL = 1e-9  # tolerance of the inertia checks, relative to the largest moment


def check_urdf_path(text: str | os.PathLike[str], field: str = "urdf") -> Path:
    """The path of a URDF file, refused with one line where no file can have it.

    Raises
    ------
    ConfigError
        Naming ``field``: a NUL or other control character, a path longer than
        :data:`MAX_PATH_LENGTH` or a component longer than :data:`MAX_NAME_LENGTH`
        characters.
    """
    text = os.fspath(text)
    if any(ord(ch) < 32 for ch in text):
        raise ConfigError(field, f"the path holds a NUL or control character: {text[:80]!r}")
    if len(text) > MAX_PATH_LENGTH:
        raise ConfigError(field, f"a path of {len(text)} characters (at most {MAX_PATH_LENGTH})")
    longest = max((len(part) for part in Path(text).parts), default=0)
    if longest > MAX_NAME_LENGTH:
        raise ConfigError(
            field, f"a path component of {longest} characters (at most {MAX_NAME_LENGTH})"
        )
    return Path(text)


def _floats(where: str, element: ET.Element, keys: Sequence[str]) -> list[float]:
    out = []
    for key in keys:
        raw = element.get(key, "0")
        try:
            value = float(raw)
        except ValueError:
            raise ConfigError("urdf", f"{where}: {key} = {raw!r} is not a number") from None
        if not np.isfinite(value):
            raise ConfigError("urdf", f"{where}: {key} = {raw!r} must be finite")
        out.append(value)
    return out


def check_inertials(root: ET.Element, source: str = "") -> None:
    """Refuse a ``<link>`` whose ``<inertial>`` no rigid body can have, naming the link.

    Its mass must be > 0 (0 only for a massless frame, inertia 0 too, such as the
    end-effector links of example-robot-data; a joint that moves no mass at all is refused
    by :func:`check_masses`), its 3×3 inertia about the centre of mass positive semi-definite
    (no negative principal moment; all zero is a point mass, as in the shipped two-link
    arm) with principal moments that satisfy the triangle inequality (each at most the sum
    of the other two), within :data:`INERTIA_RTOL` of the largest moment. A link without
    ``<inertial>`` (a frame) is massless and accepted.

    Raises
    ------
    ConfigError
        Field ``urdf``: ``"link 'x': mass -1 must be > 0"``, ...
    """
    lead = f"{source}: " if source else ""
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"{lead}link {link.get('name', '?')!r}"
        mass = inertial.find("mass")
        if mass is None:
            raise ConfigError("urdf", f"{where}: <inertial> without <mass>")
        (m,) = _floats(where, mass, ("value",))
        if m < 0.0:
            raise ConfigError("urdf", f"{where}: mass {m:g} must be > 0")
        inertia = inertial.find("inertia")
        if inertia is None:
            raise ConfigError("urdf", f"{where}: <inertial> without <inertia>")
        ixx, ixy, ixz, iyy, iyz, izz = _floats(
            where, inertia, ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        )
        if m == 0.0:  # a massless frame (an end effector's); it must carry no inertia
            if any((ixx, ixy, ixz, iyy, iyz, izz)):
                raise ConfigError("urdf", f"{where}: mass 0 with a nonzero inertia")
            continue
        inertia_matrix = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        moments = np.linalg.eigvalsh(inertia_matrix)  # ascending
        tol = INERTIA_RTOL * max(abs(moments[-1]), np.finfo(float).tiny)
        if moments[0] < -tol:
            raise ConfigError(
                "urdf",
                f"{where}: the inertia is not positive semi-definite (principal moments "
                f"{', '.join(f'{v:.6g}' for v in moments)} kg m²)",
            )
        if moments[2] > moments[0] + moments[1] + tol:
            raise ConfigError(
                "urdf",
                f"{where}: the principal moments {', '.join(f'{v:.6g}' for v in moments)} "
                "kg m² break the triangle inequality (the largest exceeds the sum of the "
                "other two): no rigid body has this inertia",
            )


def check_masses(model: Any) -> None:
    """Refuse a model with a joint that moves no mass (a zero column of ``M``).

    Raises
    ------
    ConfigError
        Field ``urdf``, naming the joint and the link it moves.
    """
    subtree = np.array([float(model.inertias[i].mass) for i in range(model.njoints)])
    for i in range(model.njoints - 1, 0, -1):  # children come after their parents
        subtree[model.parents[i]] += subtree[i]
    for i in range(1, model.njoints):
        if not subtree[i] > 0.0:
            links = [f.name for f in model.frames if f.parentJoint == i and f.name]
            link = links[-1] if links else "?"
            raise ConfigError(
                "urdf",
                f"link {link!r}: joint {model.names[i]!r} moves no mass (its links and "
                "those beyond have mass 0): the mass matrix would be singular",
            )


def _check_urdf_file(path: Path) -> None:
    """Fail early, with the reason, on a missing file or XML that is not a URDF robot."""
    check_urdf_path(path)
    try:
        found = path.is_file()
    except OSError as exc:
        raise ConfigError("urdf", f"cannot read {path}: {exc.strerror or exc}") from None
    if not found:
        raise ConfigError("urdf", f"URDF file not found: {path}")
    check_model_size(path, "urdf")  # Pinocchio's loader crashes on a chain of thousands
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError("urdf", f"{path}: not well-formed XML ({exc})") from None
    except (OSError, RecursionError) as exc:
        raise ConfigError("urdf", f"cannot read {path}: {exc}") from None
    if root.tag != "robot":
        raise ConfigError("urdf", f"{path}: the root element is <{root.tag}>, not <robot>")
    if root.find("link") is None:
        raise ConfigError("urdf", f"{path}: the <robot> has no <link>")
    check_inertials(root, str(path))


def _build_model(path: Path) -> Any:
    pin = _pinocchio()
    _check_urdf_file(path)
    with _captured_stderr() as reasons:
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            error: Exception | None = exc
        else:
            error = None
    if error is not None:
        detail = "; ".join(reasons) if reasons else str(error)
        raise ConfigError("urdf", f"{path}: not a valid URDF model ({detail})") from None
    return model


def _joint_kind(joint: Any) -> str:
    return joint.shortname()


def check_model(model: Any) -> None:
    """Refuse a model robosmc cannot drive, with the reason.

    Parameters
    ----------
    model : pinocchio.Model
        The kinematic tree.

    Raises
    ------
    ConfigError
        For a floating base, a continuous joint (``nq != nv``), any joint kind other than
        one-axis revolute or prismatic, or a model without a degree of freedom.
    """
    for i in range(1, model.njoints):
        kind = _joint_kind(model.joints[i])
        name = model.names[i]
        if kind in _FLOATING_JOINTS:
            raise ConfigError(
                "urdf",
                f"joint {name!r} is a floating base ({kind}); robosmc drives fixed-base "
                "robots only (load the URDF without a root free-flyer joint)",
            )
        if kind in _CONTINUOUS_JOINTS:
            raise ConfigError(
                "urdf",
                f"joint {name!r} is continuous ({kind}): Pinocchio represents its angle "
                "by (cos, sin), so nq != nv; robosmc needs nq == nv — declare it "
                "type='revolute' with <limit> in the URDF",
            )
        if kind not in SUPPORTED_JOINTS:
            raise ConfigError(
                "urdf",
                f"joint {name!r} is of an unsupported kind ({kind}); robosmc supports "
                "one-axis revolute and prismatic joints",
            )
    if model.nq != model.nv:  # pragma: no cover - every joint kind above has nq == nv
        raise ConfigError("urdf", f"nq = {model.nq} != nv = {model.nv}: not supported")
    if model.nv == 0:
        raise ConfigError("urdf", "the model has no degree of freedom (no movable joint)")


def _lock(model: Any, lock_joints: Sequence[str] | Mapping[str, float]) -> Any:
    """The model with ``lock_joints`` (names, or names -> positions) held fixed."""
    pin = _pinocchio()
    if isinstance(lock_joints, str):
        lock_joints = (lock_joints,)
    positions = dict(lock_joints) if isinstance(lock_joints, Mapping) else {}
    names = list(lock_joints)
    if not names:
        return model
    movable = [model.names[i] for i in range(1, model.njoints)]
    q_lock = pin.neutral(model)
    ids = []
    for name in names:
        if not isinstance(name, str) or not model.existJointName(name):
            close = difflib.get_close_matches(str(name), movable, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                "lock_joints",
                f"unknown joint {name!r}{hint} (joints: {', '.join(movable)})",
            )
        jid = model.getJointId(name)
        if jid in ids:
            raise ConfigError("lock_joints", f"joint {name!r} is listed twice")
        ids.append(jid)
        if name in positions:
            joint = model.joints[jid]
            if joint.nq != 1:
                raise ConfigError(
                    "lock_joints", f"joint {name!r} has nq = {joint.nq}; give no position"
                )
            value = float(positions[name])
            if not np.isfinite(value):
                raise ConfigError("lock_joints", f"position of {name!r} must be finite")
            q_lock[joint.idx_q] = value
    if len(ids) == model.njoints - 1:
        raise ConfigError("lock_joints", "every joint is locked: nothing left to control")
    return pin.buildReducedModel(model, sorted(ids), q_lock)


def _joint_vector(
    field: str, value: float | Sequence[float] | Mapping[str, float], names: Sequence[str]
) -> Array:
    """A per-joint vector (size n) from a scalar, a sequence or a name -> value mapping."""
    n = len(names)
    if isinstance(value, Mapping):
        out = np.zeros(n)
        for key, v in value.items():
            if key not in names:
                close = difflib.get_close_matches(str(key), names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ConfigError(field, f"unknown joint {key!r}{hint}")
            out[list(names).index(key)] = float(v)
    else:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            out = np.full(n, float(arr))
        elif arr.shape == (n,):
            out = arr.astype(float)
        else:
            raise ConfigError(field, f"must be a scalar or have {n} entries, got {arr.shape}")
    if not np.all(np.isfinite(out)) or np.any(out < 0.0):
        raise ConfigError(field, f"must be finite and >= 0, got {value!r}")
    return out


def _check_vector(name: str, x: Any, n: int) -> Array:
    arr = np.ascontiguousarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed example-robot-data."""
    candidates: list[Path] = []
    try:
        from importlib import metadata

        dist = metadata.distribution("example-robot-data")
        candidates.append(
            Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
        )
    except metadata.PackageNotFoundError:
        pass
    candidates.append(Path(sys.prefix) / "share" / "example-robot-data" / "robots")
    candidates += [Path(p) / "../../../share/example-robot-data/robots" for p in sys.path if p]
    for path in candidates:
        if path.is_dir():
            return path.resolve()
    raise MissingDependencyError(
        f"example robots need example-robot-data, which is not installed; {INSTALL_HINT}"
    )


def _example_entry(name: str) -> tuple[str, bool]:
    if name in EXAMPLE_ROBOTS:
        return EXAMPLE_ROBOTS[name]
    try:  # the optional loaders package knows more names
        loaders = importlib.import_module("example_robot_data")
        loader = loaders.ROBOTS[name]
        sub = f"{loader.path}/{loader.urdf_subpath}/{loader.urdf_filename}"
        if loader.urdf_filename:
            return sub, bool(loader.free_flyer)
    except (ImportError, KeyError, AttributeError):
        pass
    close = difflib.get_close_matches(name, list(EXAMPLE_ROBOTS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ConfigError(
        "example", f"unknown example robot {name!r}{hint} (known: {', '.join(EXAMPLE_ROBOTS)})"
    )


def example_urdf_path(name: str) -> Path:
    """The URDF file of example-robot-data's robot ``name`` (e.g. ``"panda"``)."""
    sub, _ = _example_entry(name)
    path = _example_robot_data_dir() / sub
    if not path.is_file():
        raise ConfigError("example", f"example robot {name!r}: {path} is not installed")
    return path


# --------------------------------------------------------------------------- the robot


class PinocchioRobot:
    """A fixed-base URDF robot as a :class:`~robosmc.robots.base.RobotModel`.

    Build it with :meth:`from_urdf`, :meth:`from_example` or :meth:`from_model`; the
    nominal model of a controller comes from :mod:`robosmc.robots.uncertainty`.

    Parameters
    ----------
    model : pinocchio.Model
        The kinematic tree; copied, so later changes to ``model`` do not reach the robot.
    name : str
        A label for messages and reports.
    source : str
        Where the model came from (a path, ``"example:panda"``, ...).

    Raises
    ------
    ConfigError
        If the model has a floating base, a joint with ``nq != nv`` or an unsupported joint
        (see :func:`check_model`).

    Examples
    --------
    >>> import numpy as np
    >>> from robosmc.robots.pinocchio_robot import PinocchioRobot
    >>> panda = PinocchioRobot.from_example("panda", lock_joints=("panda_finger_joint1",
    ...                                                         "panda_finger_joint2"))
    >>> panda.n
    7
    >>> q, dq, ddq = np.zeros(7), np.ones(7), np.full(7, 0.5)
    >>> tau = panda.inverse_dynamics(q, dq, ddq)
    >>> bool(np.allclose(panda.forward_dynamics(q, dq, tau), ddq))
    True
    """

    __slots__ = ("_data", "_model", "name", "source")

    def __init__(self, model: Any, *, name: str = "robot", source: str = ""):
        pin = _pinocchio()
        check_model(model)
        self._model = pin.Model(model)
        self._data = None
        self.name = name
        self.source = source

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_model(
        cls, model: Any, *, name: str | None = None, source: str = ""
    ) -> PinocchioRobot:
        """Wrap a ``pinocchio.Model`` (copied); see the class for what is refused."""
        return cls(model, name=name or model.name or "robot", source=source)

    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        *,
        lock_joints: Sequence[str] | Mapping[str, float] = (),
        armature: float | Sequence[float] | Mapping[str, float] | None = None,
        gravity: Sequence[float] | None = None,
        name: str | None = None,
    ) -> PinocchioRobot:
        """Load a fixed-base robot from a URDF file.

        Parameters
        ----------
        path : path-like
            The URDF file. Meshes are not loaded (dynamics need only the inertial data).
        lock_joints : sequence of str, or mapping str -> float
            Joints to hold fixed, by name; a mapping gives the position [rad or m] at which
            each is locked (default: Pinocchio's neutral position, 0).
        armature : float, sequence (size n) or mapping joint name -> float, optional
            Rotor inertia reflected to each remaining joint [kg m² or kg], added to the
            diagonal of M (Pinocchio's ``model.armature``). Default: 0.
        gravity : sequence of 3 floats, optional
            Gravitational acceleration in the world frame [m/s²]; default (0, 0, -9.81).
        name : str, optional
            Label (default: the URDF's robot name).

        Raises
        ------
        ConfigError
            A missing or malformed URDF (field ``urdf``), an unknown or repeated joint to
            lock (``lock_joints``), a bad armature or gravity, or a model that
            :func:`check_model` refuses.
        MissingDependencyError
            If Pinocchio is not installed.
        """
        path = Path(path)
        model = _build_model(path)
        check_model(model)  # before locking: a continuous finger is refused even if locked
        check_masses(model)
        model = _lock(model, lock_joints)
        names = [model.names[i] for i in range(1, model.njoints)]
        if armature is not None:
            model.armature = _joint_vector("armature", armature, names)
        if gravity is not None:
            g = np.asarray(gravity, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ConfigError("gravity", f"must be 3 finite numbers [m/s²], got {gravity!r}")
            model.gravity.linear = g
        return cls(model, name=name or model.name or path.stem, source=str(path))

    @classmethod
    def from_example(
        cls,
        name: str,
        *,
        lock_joints: Sequence[str] | Mapping[str, float] = (),
        armature: float | Sequence[float] | Mapping[str, float] | None = None,
        gravity: Sequence[float] | None = None,
    ) -> PinocchioRobot:
        """Load robot ``name`` of example-robot-data (e.g. ``"panda"``, ``"ur5"``).

        The URDF is read from the installed example-robot-data wheel, which ships the
        robot descriptions; its Python loaders are not needed. Floating-base robots
        (quadrupeds, humanoids) are refused. See :meth:`from_urdf` for the other arguments.

        Raises
        ------
        ConfigError
            An unknown name (field ``example``) or a refused model.
        MissingDependencyError
            If Pinocchio or example-robot-data is not installed.
        """
        _pinocchio()
        _, floating = _example_entry(name)
        if floating:
            raise ConfigError(
                "example",
                f"example robot {name!r} is a floating-base robot; robosmc drives "
                "fixed-base robots only",
            )
        robot = cls.from_urdf(
            example_urdf_path(name),
            lock_joints=lock_joints,
            armature=armature,
            gravity=gravity,
            name=name,
        )
        robot.source = f"example-robot-data:{name}"
        return robot

    # ------------------------------------------------------------------ description

    @property
    def n(self) -> int:
        """Number of degrees of freedom (``nq == nv``)."""
        return int(self._model.nv)

    @property
    def model(self) -> Any:
        """A copy of the Pinocchio model (the robot's own is never handed out)."""
        return _pinocchio().Model(self._model)

    @property
    def data(self) -> Any:
        """This instance's Pinocchio workspace (created on first use, never pickled)."""
        if self._data is None:
            self._data = self._model.createData()
        return self._data

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the n joints, in the order of q."""
        return tuple(self._model.names[i] for i in range(1, self._model.njoints))

    @property
    def armature(self) -> Array:
        """Rotor inertias on the diagonal of M (size n)."""
        return np.array(self._model.armature, dtype=float)

    @property
    def gravity(self) -> Array:
        """Gravitational acceleration in the world frame (size 3) [m/s²]."""
        return np.array(self._model.gravity.linear, dtype=float)

    @property
    def masses(self) -> Array:
        """Mass of each moving body [kg] (size n; body i moves with joint i)."""
        return np.array([self._model.inertias[i].mass for i in range(1, self._model.njoints)])

    def inertial_parameters(self) -> Array:
        """The 10 inertial parameters of each moving body, shape (n, 10).

        Pinocchio's order: ``m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz``
        (rotational inertia about the joint frame's origin).
        """
        return np.array(
            [self._model.inertias[i].toDynamicParameters() for i in range(1, self._model.njoints)]
        )

    def with_body_inertias(
        self, inertias: Sequence[Any], *, name: str | None = None
    ) -> PinocchioRobot:
        """A new robot whose moving bodies have the given ``pinocchio.Inertia`` (size n)."""
        if len(inertias) != self._model.njoints - 1:
            raise ValueError(f"need {self._model.njoints - 1} inertias, got {len(inertias)}")
        model = _pinocchio().Model(self._model)
        for i, inertia in enumerate(inertias, start=1):
            model.inertias[i] = inertia
        return type(self)(model, name=name or self.name, source=self.source)

    def __repr__(self) -> str:
        return f"PinocchioRobot({self.name!r}, n={self.n}, source={self.source!r})"

    def __getstate__(self) -> dict[str, Any]:
        return {"model": self._model, "name": self.name, "source": self.source}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._model = state["model"]
        self._data = None
        self.name = state["name"]
        self.source = state["source"]

    def __copy__(self) -> PinocchioRobot:
        return type(self)(self._model, name=self.name, source=self.source)

    def __deepcopy__(self, memo: dict) -> PinocchioRobot:
        return self.__copy__()

    # ------------------------------------------------------------------ RobotModel

    def mass_matrix(self, q: Array) -> Array:
        """``M(q)`` (n x n), symmetric positive definite.

        Parameters
        ----------
        q : array
            Joint configuration (size n).
        """
        pin = _pinocchio()
        m = pin.crba(self._model, self.data, _check_vector("q", q, self.n))
        upper = np.triu(m)
        return upper + np.triu(upper, 1).T  # crba fills the upper triangle only

    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        """``C(q, dq)`` (n x n), Pinocchio's (Christoffel) factorization: Ṁ − 2C skew.

        Parameters
        ----------
        q, dq : array
            Joint configuration and velocity (size n each).
        """
        pin = _pinocchio()
        n = self.n
        c = pin.computeCoriolisMatrix(
            self._model, self.data, _check_vector("q", q, n), _check_vector("dq", dq, n)
        )
        return np.array(c)

    def gravity_torque(self, q: Array) -> Array:
        """``G(q)`` (size n).

        Parameters
        ----------
        q : array
            Joint configuration (size n).
        """
        pin = _pinocchio()
        g = pin.computeGeneralizedGravity(self._model, self.data, _check_vector("q", q, self.n))
        return np.array(g)

    def bias_torque(self, q: Array, dq: Array) -> Array:
        """``C(q, dq) dq + G(q)`` (size n).

        Parameters
        ----------
        q, dq : array
            Joint configuration and velocity (size n each).
        """
        pin = _pinocchio()
        n = self.n
        b = pin.nonLinearEffects(
            self._model, self.data, _check_vector("q", q, n), _check_vector("dq", dq, n)
        )
        return np.array(b)

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """``tau = M ddq + C dq + G`` (size n), by ``rnea``.

        Parameters
        ----------
        q, dq, ddq : array
            Joint configuration, velocity and acceleration (size n each).
        """
        pin = _pinocchio()
        n = self.n
        tau = pin.rnea(
            self._model,
            self.data,
            _check_vector("q", q, n),
            _check_vector("dq", dq, n),
            _check_vector("ddq", ddq, n),
        )
        return np.array(tau)

    def forward_dynamics(self, q: Array, dq: Array, tau: Array) -> Array:
        """``ddq = M^-1 (tau - C dq - G)`` (size n), by ``aba``.

        Parameters
        ----------
        q, dq, tau : array
            Joint configuration, velocity and torque (size n each).
        """
        pin = _pinocchio()
        n = self.n
        ddq = pin.aba(
            self._model,
            self.data,
            _check_vector("q", q, n),
            _check_vector("dq", dq, n),
            _check_vector("tau", tau, n),
        )
        return np.array(ddq)

    # ------------------------------------------------------------------ loop doors

    def inverse_dynamics_into(self, q: Array, dq: Array, ddq: Array, out: Array) -> None:
        """``rnea`` into ``out`` (all size n, float64); unchecked, for the sampled-data loop."""
        out[:] = _pinocchio().rnea(self._model, self.data, q, dq, ddq)

    def forward_dynamics_into(self, q: Array, dq: Array, tau: Array, out: Array) -> None:
        """``aba`` into ``out`` (all size n, float64); unchecked, for the sampled-data loop."""
        out[:] = _pinocchio().aba(self._model, self.data, q, dq, tau)

    def dynamics_views(self) -> tuple[Any, Any, Array, Array]:
        """``(model, data, tau, ddq)`` for a fast driver: ``tau`` and ``ddq`` are views of
        ``data.tau`` and ``data.ddq``, which ``rnea`` and ``aba`` overwrite in place.

        The views do not keep ``data`` alive: hold the robot while using them.
        """
        data = self.data
        return self._model, data, data.tau, data.ddq


def paper_two_link(params: Any = None) -> PinocchioRobot:
    """The paper's arm from the shipped URDF, with any :class:`TwoLinkParams`.

    The URDF holds Table 1's true values. Lengths, masses and gravity of ``params`` are set
    on the loaded model (joint 2's placement, the two point masses, ``model.gravity``) and
    the motor inertias ``J1, J2`` become Pinocchio's ``armature`` — the one place they
    enter, the diagonal of M. With the physical variant of
    :class:`~robosmc.robots.two_link.TwoLinkArm` it agrees to rounding.

    Parameters
    ----------
    params : TwoLinkParams, optional
        Default: the true plant of Table 1.
    """
    from robosmc.robots.two_link import TwoLinkParams

    pin = _pinocchio()
    p = params if params is not None else TwoLinkParams()
    robot = PinocchioRobot.from_urdf(
        two_link_urdf_path(),
        armature=(p.J1, p.J2),
        gravity=(0.0, 0.0, -p.g),
        name="two_link",
    )
    model = robot.model
    model.jointPlacements[2] = pin.SE3(np.eye(3), np.array([p.l1, 0.0, 0.0]))
    model.inertias[1] = pin.Inertia(p.m1, np.array([p.l1, 0.0, 0.0]), np.zeros((3, 3)))
    model.inertias[2] = pin.Inertia(p.m2, np.array([p.l2, 0.0, 0.0]), np.zeros((3, 3)))
    return PinocchioRobot(model, name="two_link", source=str(two_link_urdf_path()))

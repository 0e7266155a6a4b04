"""Animations of a run: the arm following its reference (docs/animation.md).

Each frame draws, at one recorded time t:

- the robot at the true joint positions ``q(t)`` of every law of the run, one colour per
  law (:data:`robosmc.plots.CONTROLLER_COLORS`);
- the reference pose ``q_ref(t)`` in light grey;
- the end effector's path under ``q_ref`` over the whole run (dashed), and the path each
  law's end effector has traced so far;
- the time.

Two kinds of drawing (docs/model.md §1 for the plant):

- the paper's two-link arm: a planar figure in its vertical plane from the analytic
  kinematics, elbow ``l1 (cos q1, sin q1)`` and tip ``elbow + l2 (cos(q1+q2), sin(q1+q2))``,
  with the link lengths of the scenario's robot section (:func:`two_link_points`);
- a URDF robot: a 3-D stick figure whose vertices are the joints' origins from Pinocchio's
  forward kinematics, with one more vertex per leaf body, its tip (:func:`urdf_skeleton`);
- a MuJoCo plant (``kind = "mujoco"``): the same figure from MuJoCo's own kinematics
  (``mj_kinematics``): the joints' anchors, and a tip per leaf joint (:func:`mujoco_skeleton`).

Long runs are decimated to a file small enough to embed in a report: at most
``max_frames`` frames, one every ``1 / fps`` s of the run when that fits, else evenly spread
over the run and played faster than real time (:func:`frame_indices`). The still parts of
the figure are drawn once and only the moving ones per frame (blitting); the frames are
quantized to a small palette and written as a looping GIF by Pillow. MP4 (matplotlib's
ffmpeg writer) needs ffmpeg on the ``PATH``.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robosmc.errors import ConfigError
from robosmc.plots import REFERENCE_COLOR, color_of, label_of, new_figure
from robosmc.robots.base import Array

if TYPE_CHECKING:  # pragma: no cover
    from robosmc.robots.two_link import TwoLinkParams
    from robosmc.sim.result import SimResult

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_MAX_FRAMES",
    "FORMATS",
    "Animation",
    "AnimationOptions",
    "Skeleton",
    "animate_run",
    "check_rerun_path",
    "frame_indices",
    "mp4_available",
    "mujoco_skeleton",
    "record_rerun",
    "report_lines",
    "require_rerun",
    "rerun_available",
    "skeleton_of",
    "two_link_points",
    "two_link_skeleton",
    "urdf_skeleton",
]

ANIMATION_STEM = "animation"  # the file's name without its suffix
FORMATS: tuple[str, ...] = ("gif", "mp4")
DEFAULT_FPS = 10.0  # [frames/s]
DEFAULT_MAX_FRAMES = 150
MAX_FPS = 50.0  # GIF delays are whole centiseconds, and viewers slow shorter ones down
PATH_POINTS = 600  # samples of each drawn end-effector path
REFERENCE_POSE_COLOR = "0.75"
RERUN_MAX_SAMPLES = 20_000  # samples of each signal in a Rerun recording
RERUN_FPS = 30.0  # robot poses per second of the run in a Rerun recording
RERUN_HINT = "pip install rerun-sdk  (or the robosmc[rerun] extra)"


def mp4_available() -> bool:
    """Whether matplotlib can write MP4 here (ffmpeg on the ``PATH``)."""
    from matplotlib import animation

    return shutil.which("ffmpeg") is not None and animation.writers.is_available("ffmpeg")


@dataclass(frozen=True)
class AnimationOptions:
    """What to write: the knobs of ``--animate``.

    Parameters
    ----------
    fps : float
        Frames per second of the file, in (0, 50] (``--animate-fps``).
    max_frames : int
        Most frames in the file, >= 2 (``--animate-frames``); a run longer than
        ``(max_frames - 1) / fps`` s plays faster than real time.
    format : {"gif", "mp4"}
        File format (``--animate-format``); MP4 needs ffmpeg.
    size : float
        Width and height of the square figure [inches], in [1, 12].
    dpi : int
        Resolution [dots per inch], in [30, 300]; the file is ``size * dpi`` pixels wide.

    Raises
    ------
    ConfigError
        Naming ``animate.fps``, ``animate.max_frames``, ``animate.format``, ``animate.size``
        or ``animate.dpi``; for ``format = "mp4"`` without ffmpeg.
    """

    fps: float = DEFAULT_FPS
    max_frames: int = DEFAULT_MAX_FRAMES
    format: str = "gif"
    size: float = 3.6
    dpi: int = 80

    def __post_init__(self) -> None:
        if not _is_number(self.fps) or not (0.0 < self.fps <= MAX_FPS):
            raise ConfigError(
                "animate.fps", f"must be a number in (0, {MAX_FPS:g}] frames/s, got {self.fps!r}"
            )
        if not _is_int(self.max_frames) or self.max_frames < 2:
            raise ConfigError(
                "animate.max_frames", f"must be an integer >= 2, got {self.max_frames!r}"
            )
        if self.format not in FORMATS:
            raise ConfigError(
                "animate.format", f"must be one of {', '.join(FORMATS)}, got {self.format!r}"
            )
        if self.format == "mp4" and not mp4_available():
            raise ConfigError(
                "animate.format", "mp4 needs ffmpeg on the PATH, which was not found; use gif"
            )
        if not _is_number(self.size) or not (1.0 <= self.size <= 12.0):
            raise ConfigError("animate.size", f"must be in [1, 12] inches, got {self.size!r}")
        if not _is_int(self.dpi) or not (30 <= self.dpi <= 300):
            raise ConfigError("animate.dpi", f"must be an integer in [30, 300], got {self.dpi!r}")

    @property
    def filename(self) -> str:
        """The file's name in an output folder: ``animation.gif`` or ``animation.mp4``."""
        return f"{ANIMATION_STEM}.{self.format}"


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


# --------------------------------------------------------------------------- kinematics


@dataclass(frozen=True)
class Skeleton:
    """A robot as a stick figure: vertices, the segment to each one's parent, a tip.

    Attributes
    ----------
    parents : tuple of int
        Parent vertex of each vertex (-1 for the root); each other vertex is drawn joined
        to its parent.
    tip : int
        The vertex of the end effector, whose path the animation draws.
    dim : int
        2 (a planar figure) or 3.
    points : callable
        ``points(q)`` with ``q`` of shape ``(N, n)``: the vertices, shape ``(N, V, dim)``.
    """

    parents: tuple[int, ...]
    tip: int
    dim: int
    points: Callable[[Array], Array]

    def positions(self, q: Array) -> Array:
        """The vertices at each row of ``q`` (``(N, n)`` or ``(n,)``): ``(N, V, dim)``."""
        return self.points(np.atleast_2d(np.asarray(q, dtype=float)))


def two_link_points(params: TwoLinkParams, q: Array) -> Array:
    """Base, elbow and tip of the two-link arm in its vertical plane (docs/model.md §1).

    ``x`` is horizontal and ``y`` points up (gravity along ``-y``; ``q1 = 0`` is the
    horizontal, as in eq. 17's gravity term ``g (m1 + m2) l1 cos q1 + …``).

    Parameters
    ----------
    params : TwoLinkParams
        The arm; only the link lengths ``l1``, ``l2`` are used.
    q : array (..., 2)
        Joint positions [rad].

    Returns
    -------
    array (..., 3, 2)
        ``(0, 0)``, ``l1 (cos q1, sin q1)`` and ``elbow + l2 (cos(q1+q2), sin(q1+q2))`` [m].
    """
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    elbow = params.l1 * np.stack([np.cos(q1), np.sin(q1)], axis=-1)
    tip = elbow + params.l2 * np.stack([np.cos(q12), np.sin(q12)], axis=-1)
    return np.stack([np.zeros_like(elbow), elbow, tip], axis=-2)


def two_link_skeleton(params: TwoLinkParams) -> Skeleton:
    """The two-link arm's planar stick figure (:func:`two_link_points`)."""
    return Skeleton((-1, 0, 1), 2, 2, lambda q: two_link_points(params, q))


def urdf_skeleton(robot: Any) -> Skeleton:
    """A URDF robot's 3-D stick figure from Pinocchio's forward kinematics.

    Vertex 0 is the world origin and vertex ``i`` the origin of joint ``i``
    (``data.oMi[i]`` after ``pinocchio.forwardKinematics``), joined to its parent joint's.
    Each leaf joint (one that is no other's parent) gets a tip: the point of its body
    farthest from the joint among its frames (a tool frame such as the Panda's
    ``panda_hand_tcp``, placed by ``updateFramePlacements``) and its centre of mass (the
    two-link URDF's point mass at ``l2``). The end effector is the tip of the last joint.

    Parameters
    ----------
    robot : PinocchioRobot
        The robot (:mod:`robosmc.robots.pinocchio_robot`).
    """
    pin = importlib.import_module("pinocchio")
    model = robot.model
    data = model.createData()
    nj = int(model.njoints)
    parents = [-1] + [int(model.parents[i]) for i in range(1, nj)]
    leaves = [j for j in range(1, nj) if j not in parents[1:]]
    tips: list[tuple[int, int | None]] = []  # (joint, frame id or None for the centre of mass)
    for j in leaves:
        frames = [k for k, f in enumerate(model.frames) if f.parentJoint == j]
        best = max(frames, key=lambda k: np.linalg.norm(model.frames[k].placement.translation))
        reach = float(np.linalg.norm(model.frames[best].placement.translation))
        lever = float(np.linalg.norm(model.inertias[j].lever))
        if max(reach, lever) > 0.0:
            tips.append((j, best if reach >= lever else None))
    tip_of = {j: nj + m for m, (j, _) in enumerate(tips)}
    last = max(leaves)

    def points(q: Array) -> Array:
        out = np.empty((q.shape[0], nj + len(tips), 3))
        for k in range(q.shape[0]):
            pin.forwardKinematics(model, data, q[k])
            pin.updateFramePlacements(model, data)
            for i in range(nj):
                out[k, i] = data.oMi[i].translation
            for m, (j, frame) in enumerate(tips):
                if frame is None:
                    out[k, nj + m] = data.oMi[j].act(model.inertias[j].lever)
                else:
                    out[k, nj + m] = data.oMf[frame].translation
        return out

    return Skeleton(tuple(parents + [j for j, _ in tips]), tip_of.get(last, last), 3, points)


def mujoco_skeleton(plant: Any) -> Skeleton:
    """A MuJoCo model's 3-D stick figure from MuJoCo's own kinematics (``mj_kinematics``).

    Vertex 0 is the world origin and vertex ``1 + j`` the anchor of joint ``j``
    (``mjData.xanchor``), joined to the joint that moves its body's parent (the previous
    joint of the same body, where a body has several; the origin for a joint on a body
    welded to the world). Each leaf joint (no other joint below it) gets a tip: of the
    points carried by its body and the bodies welded to it (their origins, centres of mass,
    geoms and sites), the farthest from the joint's anchor at the model's reference pose
    ``qpos0`` (the point mass at ``l2`` of the paper's arm, the Panda's hand). The end
    effector is the tip of the last joint.

    Parameters
    ----------
    plant : MujocoModel
        The model (:mod:`robosmc.robots.mujoco_robot`); a copy with its own ``MjData`` is
        used, the plant's own data is not touched.
    """
    from robosmc.robots.mujoco_robot import mujoco_module

    mujoco = mujoco_module()
    model = plant.model
    data = mujoco.MjData(model)
    nj, nb = int(model.njnt), int(model.nbody)
    body_parent = np.asarray(model.body_parentid, dtype=np.int64)
    weld = np.asarray(model.body_weldid, dtype=np.int64)
    joint_body = np.asarray(model.jnt_bodyid, dtype=np.int64)
    last_joint = np.full(nb, -1, dtype=np.int64)  # the last joint of each body (-1: none)
    parents = [-1]
    for j in range(nj):
        b = int(joint_body[j])
        parent = int(last_joint[b])
        up = int(body_parent[b])
        while parent < 0 and up > 0:
            parent = int(last_joint[up])
            up = int(body_parent[up])
        parents.append(parent + 1)  # the origin (0) where no joint moves the parent
        last_joint[b] = j
    has_child = {parents[1 + j] - 1 for j in range(nj)}
    leaves = [j for j in range(nj) if j not in has_child]
    mujoco.mj_kinematics(model, data)

    def carried(b: int) -> list[tuple[int, Array]]:
        # (body, point in that body's frame) of every point welded to body b.
        out: list[tuple[int, Array]] = []
        for c in range(nb):
            if weld[c] == weld[b]:
                out.append((c, np.zeros(3)))
                out.append((c, np.array(model.body_ipos[c], dtype=float)))
        for g in range(int(model.ngeom)):
            c = int(model.geom_bodyid[g])
            if weld[c] == weld[b]:
                out.append((c, np.array(model.geom_pos[g], dtype=float)))
        for k in range(int(model.nsite)):
            c = int(model.site_bodyid[k])
            if weld[c] == weld[b]:
                out.append((c, np.array(model.site_pos[k], dtype=float)))
        return out

    def world(c: int, local: Array) -> Array:
        return data.xpos[c] + data.xmat[c].reshape(3, 3) @ local

    tips: list[tuple[int, int, Array]] = []  # (joint, body, point in the body's frame)
    for j in leaves:
        anchor = np.array(data.xanchor[j])
        points = carried(int(joint_body[j]))
        c, local = max(points, key=lambda pt: float(np.linalg.norm(world(*pt) - anchor)))
        if np.linalg.norm(world(c, local) - anchor) > 0.0:
            tips.append((j, c, local))
    tip_of = {j: 1 + nj + m for m, (j, _, _) in enumerate(tips)}
    last = max(leaves)

    def points(q: Array) -> Array:
        out = np.empty((q.shape[0], 1 + nj + len(tips), 3))
        for k in range(q.shape[0]):
            data.qpos[:] = q[k]
            mujoco.mj_kinematics(model, data)
            out[k, 0] = 0.0
            out[k, 1 : 1 + nj] = data.xanchor
            for m, (_, c, local) in enumerate(tips):
                out[k, 1 + nj + m] = world(c, local)
        return out

    vertex_parents = tuple(parents + [1 + j for j, _, _ in tips])
    return Skeleton(vertex_parents, tip_of.get(last, 1 + last), 3, points)


def skeleton_of(robot_cfg: Any) -> Skeleton:
    """The stick figure of a scenario's ``[robot]`` section (its true robot).

    The two-link arm draws with the link lengths of the section
    (:class:`~robosmc.robots.two_link.TwoLinkParams`), a URDF robot through Pinocchio, a
    MuJoCo plant through MuJoCo (:func:`mujoco_skeleton`).

    Raises
    ------
    ConfigError
        Naming the ``robot`` field whose model does not load.
    """
    from robosmc.robots.build import build_robots, load_true_robot

    if robot_cfg.kind == "two_link":
        return two_link_skeleton(build_robots(robot_cfg)[0].params)
    if robot_cfg.kind == "mujoco":
        from robosmc.robots.mujoco_robot import load_plant

        return mujoco_skeleton(load_plant(robot_cfg))
    return urdf_skeleton(load_true_robot(robot_cfg))


# --------------------------------------------------------------------------- frames


def frame_indices(t: Array, fps: float, max_frames: int) -> Array:
    """Sample indices of an animation's frames.

    One frame every ``1 / fps`` s of the run when that gives at most ``max_frames``
    frames, else ``max_frames`` frames; in both cases evenly spread from the first sample
    to the last, both included.

    Parameters
    ----------
    t : array (N + 1,)
        Sample times [s], increasing.
    fps : float
        Frames per second of the file.
    max_frames : int
        Most frames.

    Returns
    -------
    array of int
        ``min(max_frames, floor((t[-1] - t[0]) fps) + 1)`` indices (at least 2 when the
        run has 2 samples), the nearest sample to each frame time.
    """
    t = np.asarray(t, dtype=float)
    if t.shape[0] < 2:
        return np.zeros(t.shape[0], dtype=int)
    span = float(t[-1] - t[0])
    n = max(2, min(int(max_frames), math.floor(span * fps + 1e-9) + 1))
    times = np.linspace(t[0], t[-1], n)
    return np.rint(np.interp(times, t, np.arange(t.shape[0]))).astype(int)


@dataclass(frozen=True)
class Animation:
    """A written animation.

    Attributes
    ----------
    path : Path
        The file.
    n_frames : int
        Its frame count.
    fps : float
        Its frames per second.
    frame_step : float
        Run time between frames [s].
    laws : tuple of str
        The laws drawn, in the legend's order.
    """

    path: Path
    n_frames: int
    fps: float
    frame_step: float
    laws: tuple[str, ...]

    @property
    def speed(self) -> float:
        """Playback speed as a multiple of real time (1 when a frame is 1 / fps s apart)."""
        return self.frame_step * self.fps


def _shared_runs(results: Any) -> list[SimResult]:
    """The runs as a list, checked to share their robot, reference and time grid."""
    runs = [results] if not isinstance(results, Sequence) else list(results)
    if not runs:
        raise ValueError("need at least one run")
    first = runs[0]
    for r in runs[1:]:
        if r.scenario.robot != first.scenario.robot or r.t.shape != first.t.shape:
            raise ValueError("the runs must share their robot and time grid")
        if not np.array_equal(r.q_ref, first.q_ref):
            raise ValueError("the runs must share their reference")
    return runs


def _square_limits(points: Array, margin: float = 0.08) -> tuple[Array, float]:
    """Centre and half-width of a cube (square) holding every point (rows), with a margin."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    half = max(float(np.max(hi - lo)) / 2.0, 0.05) * (1.0 + margin)
    return (lo + hi) / 2.0, half


def animate_run(
    results: SimResult | Sequence[SimResult],
    path: str | Path,
    options: AnimationOptions | None = None,
    *,
    skeleton: Skeleton | None = None,
) -> Animation:
    """Write the animation of one run, or of several laws on one scenario, overlaid.

    Parameters
    ----------
    results : SimResult or sequence of SimResult
        The runs; several must share the robot, the reference and the time grid (the laws
        of ``robosmc run`` with ``[compare]``). Each is drawn in its law's colour.
    path : str or Path
        The file to write (its parent must exist).
    options : AnimationOptions, optional
        Frame rate, frame count, format and size; default :class:`AnimationOptions`.
    skeleton : Skeleton, optional
        The robot's stick figure, if already built (default: :func:`skeleton_of` the runs'
        robot section).

    Returns
    -------
    Animation
        The file and its frame count, rate and speed.

    Raises
    ------
    ValueError
        For runs that do not share their robot, reference samples or time grid.
    """
    runs = _shared_runs(results)
    opts = options if options is not None else AnimationOptions()
    first = runs[0]
    sk = skeleton if skeleton is not None else skeleton_of(first.scenario.robot)
    t = first.t
    idx = frame_indices(t, opts.fps, opts.max_frames)
    path_idx = np.unique(np.rint(np.linspace(0, t.shape[0] - 1, PATH_POINTS)).astype(int))
    ref_pose = sk.positions(first.q_ref[idx])
    ref_path = sk.positions(first.q_ref[path_idx])[:, sk.tip]
    poses = [sk.positions(r.q[idx]) for r in runs]
    trails = [sk.positions(r.q[path_idx])[:, sk.tip] for r in runs]
    every = [ref_pose, *poses, ref_path[:, None], *(tr[:, None] for tr in trails)]
    center, half = _square_limits(np.concatenate([x.reshape(-1, sk.dim) for x in every]))

    fig = new_figure(opts.size, opts.size)
    fig.set_layout_engine(None)  # a fixed layout: no layout pass per frame, no jitter
    fig.set_dpi(opts.dpi)
    three_d = sk.dim == 3
    ax = fig.add_subplot(projection="3d") if three_d else fig.add_subplot()
    fig.subplots_adjust(
        left=0.0 if three_d else 0.15, right=1.0 if three_d else 0.97, bottom=0.2, top=0.92
    )
    _axes_limits(ax, center, half, three_d)
    fig.text(0.02, 0.96, first.scenario.name, fontsize=8, va="top")

    def line(xyz: Array, **kw: Any) -> Any:
        return ax.plot(*(xyz[..., i] for i in range(sk.dim)), **kw)[0]

    segs = [v for v in range(len(sk.parents)) if sk.parents[v] >= 0]

    def chain(pose: Array) -> Array:
        # One polyline through every segment: parent, child, NaN (a break).
        out = np.full((3 * len(segs), sk.dim), np.nan)
        out[0::3] = pose[[sk.parents[v] for v in segs]]
        out[1::3] = pose[segs]
        return out

    line(ref_path, color=REFERENCE_COLOR, lw=0.8, ls="--", label="reference path")
    ref_art = line(chain(ref_pose[0]), color=REFERENCE_POSE_COLOR, lw=3.0, label="q_ref(t)")
    trail_arts, arm_arts = [], []
    for r, pose in zip(runs, poses, strict=True):
        color = color_of(r.controller)
        trail_arts.append(line(pose[:1, sk.tip], color=color, lw=0.8, alpha=0.8))
        arm_arts.append(
            line(
                chain(pose[0]), color=color, lw=2.0, marker="o", ms=3, label=label_of(r.controller)
            )
        )
    clock = fig.text(0.98, 0.96, "", fontsize=8, ha="right", va="top")
    fig.legend(loc="lower center", ncols=2, fontsize=6, frameon=False)

    def set_xyz(art: Any, xyz: Array) -> None:
        if three_d:
            art.set_data_3d(xyz[:, 0], xyz[:, 1], xyz[:, 2])
        else:
            art.set_data(xyz[:, 0], xyz[:, 1])

    moving = [ref_art, clock, *trail_arts, *arm_arts]

    def update(f: int) -> None:
        k = idx[f]
        set_xyz(ref_art, chain(ref_pose[f]))
        done = path_idx <= k
        for trail_art, arm_art, pose, trail in zip(
            trail_arts, arm_arts, poses, trails, strict=True
        ):
            set_xyz(arm_art, chain(pose[f]))
            set_xyz(trail_art, np.vstack([trail[done], pose[f, sk.tip][None]]))
        clock.set_text(f"t = {t[k]:.2f} s")

    path = Path(path)
    if opts.format == "gif":
        _write_gif(fig, moving, update, len(idx), path, opts.fps)
    else:
        _write_mp4(fig, update, len(idx), path, opts)
    step = float(t[idx[-1]] - t[idx[0]]) / max(len(idx) - 1, 1)
    return Animation(path, len(idx), float(opts.fps), step, tuple(r.controller for r in runs))


def _write_gif(
    fig: Any, moving: list[Any], update: Callable[[int], None], n: int, path: Path, fps: float
) -> None:
    """Draw the still parts once, then only the moving artists of each frame (blitting)."""
    from PIL import Image

    for art in moving:
        art.set_animated(True)  # left out of the full draw
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for f in range(n):
        update(f)
        canvas.restore_region(background)
        for art in moving:
            fig.draw_artist(art)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        frames.append(
            Image.fromarray(rgb.copy()).quantize(
                colors=64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
            )
        )
    frames[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=round(1000.0 / fps),
        loop=0,
        optimize=True,
    )


def _write_mp4(
    fig: Any, update: Callable[[int], None], n: int, path: Path, opts: AnimationOptions
) -> None:
    """Every frame drawn in full and piped to ffmpeg by matplotlib's writer."""
    from matplotlib.animation import FFMpegWriter

    writer = FFMpegWriter(fps=opts.fps)
    with writer.saving(fig, str(path), dpi=opts.dpi):
        for f in range(n):
            update(f)
            writer.grab_frame()


def _axes_limits(ax: Any, center: Array, half: float, three_d: bool) -> None:
    if three_d:
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_zlim(center[2] - half, center[2] + half)
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.locator_params(nbins=4)
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
        ax.set_zlabel("z [m]", fontsize=7)
    else:
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_aspect("equal")
        ax.locator_params(nbins=5)
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m] (up)", fontsize=7)
        ax.grid(alpha=0.3)
    ax.tick_params(labelsize=6)


# --------------------------------------------------------------------------- report


def report_lines(anim: Animation, folder: str | Path | None = None) -> list[str]:
    """Markdown lines that embed ``anim`` in a report, with what it shows.

    Parameters
    ----------
    anim : Animation
        The written animation.
    folder : str or Path, optional
        The report's folder: the link is relative to it (default: the file's name).
    """
    name = anim.path.name if folder is None else str(anim.path.relative_to(folder))
    laws = ", ".join(label_of(law) for law in anim.laws)
    speed = "real time" if abs(anim.speed - 1.0) < 0.05 else f"{anim.speed:.3g}× real time"
    embed = f"![animation: {laws}]({name})" if name.endswith(".gif") else f"[{name}]({name})"
    return [
        embed,
        "",
        f"The arm at q(t) under {laws} (colour), the reference pose q_ref(t) (grey) and "
        f"the end effector's path under q_ref (dashed): {anim.n_frames} frames, one every "
        f"{anim.frame_step:.3g} s of the run, at {anim.fps:g} frames/s ({speed}).",
        "",
    ]


# --------------------------------------------------------------------------- Rerun


def rerun_available() -> bool:
    """Whether the optional ``rerun-sdk`` is installed."""
    return importlib.util.find_spec("rerun") is not None


def require_rerun() -> None:
    """Raise :class:`~robosmc.errors.ConfigError` (``rerun``) unless rerun-sdk is installed."""
    if not rerun_available():
        raise ConfigError("rerun", f"a Rerun recording needs rerun-sdk; {RERUN_HINT}")


def check_rerun_path(path: str | Path, out: str | Path | None = None) -> Path:
    """``path`` as a Rerun recording can be written to it, checked before any run.

    Parameters
    ----------
    path : str or Path
        The recording's file.
    out : str or Path, optional
        The command's output folder, written before the recording: the recording may go
        into it before it exists.

    Raises
    ------
    ConfigError
        Naming ``rerun``: not a ``.rrd`` file, a folder, or in a folder that does not exist
        or cannot be written.
    """
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError("rerun", f"a Rerun recording is a .rrd file, got {str(path)!r}")
    if path.is_dir():
        raise ConfigError("rerun", f"{path} is a folder, not a file")
    folder = path.parent
    if out is not None and folder.resolve() == Path(out).resolve():
        return path  # the output folder: made (or refused) before the recording is written
    if not folder.is_dir():
        raise ConfigError("rerun", f"folder {folder} does not exist (for {path.name})")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError("rerun", f"{path} cannot be written")
    return path


def _rerun() -> Any:
    require_rerun()
    return importlib.import_module("rerun")


def record_rerun(
    results: SimResult | Sequence[SimResult],
    path: str | Path,
    *,
    fps: float = RERUN_FPS,
    max_samples: int = RERUN_MAX_SAMPLES,
    skeleton: Skeleton | None = None,
) -> Path:
    """Write a Rerun recording (``.rrd``) of runs, for the Rerun viewer (``rerun FILE.rrd``).

    On the timeline ``t`` (the run's time [s]):

    - ``signals/q_ref/joint<j>`` and, per law, ``signals/<law>/{q,tau,d_hat}/joint<j>``:
      scalars [rad, N m, rad/s²] (``d_hat`` for the proposed law only), at most
      ``max_samples`` samples evenly spread over the run;
    - ``robot/q_ref`` and ``robot/<law>``: the stick figure of :func:`skeleton_of` (``links``,
      line strips) and its vertices, the joints' positions (``joints``), ``fps`` poses per
      second of the run; the two-link arm in the x-z plane (z up);
    - ``robot/reference_path``: the end effector's path under ``q_ref`` (static).

    Parameters
    ----------
    results : SimResult or sequence of SimResult
        The runs; several must share their robot, reference and time grid.
    path : str or Path
        The file to write.
    fps : float
        Robot poses per second of the run.
    max_samples : int
        Most samples of each signal.
    skeleton : Skeleton, optional
        The robot's stick figure, if already built (default: :func:`skeleton_of`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        Naming ``rerun`` when rerun-sdk is not installed.
    """
    rr = _rerun()
    runs = _shared_runs(results)
    first = runs[0]
    sk = skeleton if skeleton is not None else skeleton_of(first.scenario.robot)
    t = first.t
    path = Path(path)
    rec = rr.RecordingStream("robosmc")
    rec.save(str(path))
    sig = np.unique(np.rint(np.linspace(0, t.shape[0] - 1, max_samples)).astype(int))
    at = [rr.TimeColumn("t", duration=t[sig])]

    def scalars(entity: str, values: Array) -> None:
        for j in range(values.shape[1]):
            column = rr.Scalars.columns(scalars=np.ascontiguousarray(values[sig, j]))
            rec.send_columns(f"{entity}/joint{j + 1}", indexes=at, columns=column)

    scalars("signals/q_ref", first.q_ref)
    for r in runs:
        for name in ("q", "tau", "d_hat"):
            values = getattr(r, name)
            if values is not None:
                scalars(f"signals/{r.controller}/{name}", values)

    def to_3d(xy: Array) -> Array:  # a planar figure in the x-z plane, z up
        return xy if sk.dim == 3 else np.insert(xy, 1, 0.0, axis=-1)

    idx = frame_indices(t, fps, t.shape[0])
    at_frames = [rr.TimeColumn("t", duration=t[idx])]
    segs = [v for v in range(len(sk.parents)) if sk.parents[v] >= 0]
    pairs = np.array([[sk.parents[v], v] for v in segs])
    for name, q in [("q_ref", first.q_ref), *((r.controller, r.q) for r in runs)]:
        pose = to_3d(sk.positions(q[idx]))  # (frames, vertices, 3)
        strips = pose[:, pairs].reshape(-1, 2, 3)
        links = rr.LineStrips3D.columns(strips=strips).partition([len(segs)] * len(idx))
        joints = rr.Points3D.columns(positions=pose.reshape(-1, 3))
        rec.send_columns(f"robot/{name}/links", indexes=at_frames, columns=links)
        rec.send_columns(
            f"robot/{name}/joints",
            indexes=at_frames,
            columns=joints.partition([pose.shape[1]] * len(idx)),
        )
    path_idx = np.unique(np.rint(np.linspace(0, t.shape[0] - 1, PATH_POINTS)).astype(int))
    ref_path = to_3d(sk.positions(first.q_ref[path_idx])[:, sk.tip])
    rec.log("robot/reference_path", rr.LineStrips3D([ref_path]), static=True)
    rec.flush()
    rec.disconnect()
    return path

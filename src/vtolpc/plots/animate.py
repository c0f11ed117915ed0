"""An animation of one run: the vehicle as a 3-D body flying its trajectory.

Each frame draws the vehicle at one sample of a :class:`~vtolpc.sim.trajectory.Trajectory`: its
four arms and rotors in the body plane ``(b1, b2)``, its body axes ``b1, b2, b3`` (the columns of
``R``, eq. 1), and the thrust vector ``u (-b3)`` (eq. 2), over the path flown so far (a trail) and
the set point ``x*``. A caption gives the time, ``|x - x*|`` and the attitude error
``angle(R*^T R)``.

Frames are spaced in *video* time: ``fps`` frames per second of video, each advancing the run by
``speed / fps`` seconds, so a 45 s run at ``speed=3`` and ``fps=25`` is 375 frames (15 s of video);
each frame shows the nearest logged sample. The vehicle is drawn at a display scale (a fixed
fraction of the scene's extent, or ``arm_length`` metres), not at its physical size, so that it
stays visible over a path of tens of metres.

The inertial frame has ``e3`` pointing down (paper Sec. III); as in every figure of
:mod:`vtolpc.plots`, the vertical axis is the altitude ``-z``. Drawing uses a
:class:`matplotlib.figure.Figure` on the Agg canvas and never touches ``matplotlib.pyplot``. GIFs
are written by Pillow (``PillowWriter``); MP4 needs ``ffmpeg`` on the ``PATH``.
:func:`animate_side_by_side` draws several runs in one video, one panel each, on a common clock
(the paper's two cases of Fig. 3, Sec. VII).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D

from vtolpc.sim.trajectory import Trajectory

__all__ = ["animate", "animate_side_by_side", "frame_indices", "vehicle_outline", "VehicleOutline", "ANIMATION_FORMATS"]

ANIMATION_FORMATS = (".gif", ".mp4")
"""File types :func:`animate` writes (by the path's suffix)."""

_UP = np.diag([1.0, 1.0, -1.0])  # inertial (e1, e2, e3) -> plotted (e1, e2, -e3): altitude up
_ROTOR_POINTS = 24  # vertices of each rotor disc's outline
_ROTOR_RADIUS = 0.45  # rotor radius, a fraction of the arm length
_AXIS_LENGTH = 1.3  # body-axis arrows, a fraction of the arm length
_THRUST_LENGTH = 1.5  # thrust arrow at hover thrust (m g), a fraction of the arm length
_SCALE = 0.08  # default arm length, a fraction of the scene's largest extent
_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")  # b1, b2, b3
_ROTOR_COLOURS = ("tab:red", "0.25", "0.25", "0.25")  # the front rotor (along b1) in red


class VehicleOutline(NamedTuple):
    """The drawn vehicle at one sample, in plotted coordinates ``(x, y, -z)``.

    Attributes
    ----------
    centre : (3,) the position ``x``.
    rotors : (4, 3) rotor centres ``x + L R d_i``, ``d_i = (+-e1, +-e2)`` (front, left, back, right).
    discs : (4, K, 3) closed outlines of the rotor discs, in the body plane ``(b1, b2)``.
    axes : (3, 3) rows ``b1, b2, b3`` scaled to the drawn axis length.
    thrust : (3,) the thrust vector ``-(u / m g) b3``, scaled to the drawn thrust length.
    """

    centre: np.ndarray
    rotors: np.ndarray
    discs: np.ndarray
    axes: np.ndarray
    thrust: np.ndarray


_ARM_DIRECTIONS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_DISC_ANGLES = np.linspace(0.0, 2.0 * np.pi, _ROTOR_POINTS + 1)
_DISC_UNIT = np.stack([np.cos(_DISC_ANGLES), np.sin(_DISC_ANGLES), np.zeros_like(_DISC_ANGLES)], axis=-1)


def vehicle_outline(position, attitude, arm_length: float, thrust_ratio: float = 1.0) -> VehicleOutline:
    """Where the vehicle's parts are drawn for position ``x`` and attitude ``R`` (eq. 1).

    Parameters
    ----------
    position : (3,) array
        ``x``, inertial frame (m, ``e3`` down).
    attitude : (3, 3) array
        ``R``, body to inertial.
    arm_length : float
        Drawn arm length ``L`` (> 0), in the units of ``position``.
    thrust_ratio : float
        ``u / (m g)``: the thrust as a multiple of the hover thrust (sets the arrow's length).

    Returns
    -------
    VehicleOutline
        Every part in plotted coordinates ``(x, y, -z)``.
    """
    if not arm_length > 0:
        raise ValueError(f"arm_length must be > 0 (the drawn arm, in metres), got {arm_length!r}.")
    to_plot = _UP @ np.asarray(attitude, dtype=float)  # body frame -> plotted frame
    centre = _UP @ np.asarray(position, dtype=float)
    rotors = centre + arm_length * _ARM_DIRECTIONS @ to_plot.T
    discs = rotors[:, None, :] + (_ROTOR_RADIUS * arm_length) * (_DISC_UNIT @ to_plot.T)[None]
    axes = _AXIS_LENGTH * arm_length * to_plot.T
    thrust = -_THRUST_LENGTH * arm_length * float(thrust_ratio) * to_plot[:, 2]
    return VehicleOutline(centre, rotors, discs, axes, thrust)


def frame_indices(t, fps: float, speed: float) -> np.ndarray:
    """The sample shown in each frame: frames ``speed / fps`` s of run time apart, from ``t[0]`` to ``t[-1]``.

    Parameters
    ----------
    t : (N,) increasing sample times (s).
    fps : float
        Frames per second of video (> 0).
    speed : float
        Seconds of run per second of video (> 0).

    Returns
    -------
    (F,) int array
        Indices into ``t`` (the sample nearest each frame's time), ``F = floor((t[-1] - t[0]) fps / speed) + 1``.
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}.")
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive multiple of real time (e.g. 3 for 3x), got {speed!r}.")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 1:
        raise ValueError("the trajectory has no samples to animate; simulate a run with t_final > 0.")
    n = int(math.floor((t[-1] - t[0]) * fps / speed + 1e-9)) + 1
    times = t[0] + np.arange(n) * (speed / fps)
    right = np.clip(np.searchsorted(t, times), 1, max(len(t) - 1, 1))
    left = right - 1
    nearest = np.where(np.abs(t[left] - times) <= np.abs(t[np.minimum(right, len(t) - 1)] - times), left, right)
    return np.clip(nearest, 0, len(t) - 1)


def _target(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    target = traj.meta.get("target", {})
    return np.asarray(target.get("position", np.zeros(3)), float), np.asarray(target.get("attitude", np.eye(3)), float)


def _thrust_ratio(traj: Trajectory) -> np.ndarray:
    """``u / (m g)`` from the plant in ``meta`` (else ``u`` over its median: 1 near hover)."""
    plant = traj.meta.get("plant", {})
    hover = plant.get("mass", 0.0) * plant.get("gravity", 0.0)
    if not hover > 0:
        hover = float(np.median(traj.u)) or 1.0
    return np.asarray(traj.u, float) / hover


def _scene_limits(points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of the cube (equal scales) that holds ``points`` with ``margin``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    half = 0.5 * max(float(np.max(hi - lo)), 1e-3) + margin
    mid = 0.5 * (lo + hi)
    return mid - half, mid + half


def _figure(size: tuple[float, float], title: str) -> Figure:
    """A figure on the Agg canvas with ``title`` above its panels."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.08, top=0.95)
    fig.suptitle(title, fontsize=10, y=0.99)
    return fig


def _arm_length(traj: Trajectory, arm_length: float | None) -> float:
    """The drawn arm: ``arm_length`` if given, else 8 % of the scene's largest extent."""
    if arm_length is None:
        extent = np.ptp(np.vstack([traj.x, _target(traj)[0]]), axis=0).max()
        arm_length = _SCALE * max(float(extent), 1.0)
    if not arm_length > 0:
        raise ValueError(f"arm_length must be > 0 (the drawn arm, in metres), got {arm_length!r}.")
    return float(arm_length)


class _Scene:
    """One panel of ``fig`` (the ``panel``-th of ``panels`` side by side) and its artists;
    :meth:`show` moves them to one sample."""

    def __init__(
        self, fig: Figure, traj: Trajectory, arm_length: float, panel: int = 0, panels: int = 1, label: str = ""
    ):
        self.traj = traj
        self.arm = arm_length
        self.path = traj.x @ _UP
        self.ratio = _thrust_ratio(traj)
        self.target_x, self.target_R = _target(traj)
        self.error_x = traj.position_error(self.target_x)
        self.error_R = traj.attitude_error_deg(self.target_R)

        ax: Axes3D = fig.add_subplot(1, panels, panel + 1, projection="3d")
        lo, hi = _scene_limits(np.vstack([self.path, _UP @ self.target_x]), 2.0 * arm_length)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("altitude −z (m)")
        if label:
            ax.set_title(label, fontsize=9)
        ax.plot(*self.path.T, color="0.8", lw=0.8)  # the whole path, faint
        tx = _UP @ self.target_x
        ax.plot(
            [tx[0]], [tx[1]], [tx[2]], marker="*", color="gold", markersize=14, markeredgecolor="k", linestyle="none"
        )
        (self.trail,) = ax.plot([], [], [], color="tab:purple", lw=1.5)  # not b3's blue
        (self.arms,) = ax.plot([], [], [], color="k", lw=2.5, solid_capstyle="round")
        self.discs = [ax.plot([], [], [], color=c, lw=1.5)[0] for c in _ROTOR_COLOURS]
        self.body_axes = [ax.plot([], [], [], color=c, lw=1.8)[0] for c in _AXIS_COLOURS]
        (self.thrust,) = ax.plot([], [], [], color="darkorange", lw=2.5)
        self.narrow = panels > 1  # the caption on two lines
        self.caption = fig.text((0.02 + panel) / panels, 0.02, "", fontsize=8, family="monospace", va="bottom")
        self.ax = ax

    def show(self, k: int) -> None:
        traj = self.traj
        body = vehicle_outline(traj.x[k], traj.R[k], self.arm, self.ratio[k])
        c = body.centre
        self.trail.set_data_3d(*self.path[: k + 1].T)
        cross = np.array([body.rotors[0], body.rotors[2], [np.nan] * 3, body.rotors[1], body.rotors[3]])
        self.arms.set_data_3d(*cross.T)
        for line, disc in zip(self.discs, body.discs):
            line.set_data_3d(*disc.T)
        for line, axis in zip(self.body_axes, body.axes):
            line.set_data_3d(*np.stack([c, c + axis]).T)
        self.thrust.set_data_3d(*np.stack([c, c + body.thrust]).T)
        sep = "\n" if self.narrow else "  "
        self.caption.set_text(
            f"t = {traj.t[k]:6.2f} s  |x - x*| = {self.error_x[k]:6.3f} m{sep}attitude error = {self.error_R[k]:5.1f} deg"
        )


def _writer(path: pathlib.Path, fps: float):
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(
                f"writing {path.name!r} needs ffmpeg, which is not on the PATH: install ffmpeg or write a .gif."
            )
        return animation.FFMpegWriter(fps=fps)
    raise ValueError(f"unknown animation file type {path.suffix!r} for {path.name!r}: use .gif or .mp4.")


def animate(
    trajectory: Trajectory,
    path,
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    arm_length: float | None = None,
    size: tuple[float, float] = (6.0, 5.0),
    dpi: int = 80,
    title: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> pathlib.Path:
    """Write an animation of ``trajectory`` to ``path`` (``.gif`` by Pillow, ``.mp4`` by ffmpeg).

    Parameters
    ----------
    trajectory : Trajectory
        The run (``simulate``'s result, or :meth:`Trajectory.load` of a ``.npz``).
    path : str or Path
        Output file; its suffix picks the format (``.gif`` or ``.mp4``).
    fps : float
        Frames per second of video.
    speed : float
        Seconds of run per second of video (``3`` plays a 45 s run in 15 s, 375 frames at 25 fps).
    arm_length : float, optional
        Drawn arm length in metres; default 8 % of the scene's largest extent.
    size : (float, float)
        Figure size in inches; the frames are ``size * dpi`` pixels.
    dpi : int
        Pixels per inch.
    title : str, optional
        Title above the axes; default the scenario's name from ``meta``.
    progress : callable, optional
        Called as ``progress(frames_written, frames_total)`` after each frame.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        An unknown suffix, ``.mp4`` without ffmpeg, or a non-positive ``fps``, ``speed`` or ``arm_length``.
    """
    path = pathlib.Path(path)
    writer = _writer(path, fps)
    frames = frame_indices(trajectory.t, fps, speed)
    arm = _arm_length(trajectory, arm_length)
    name = title if title is not None else str(trajectory.meta.get("scenario", {}).get("name", "") or "vtolpc run")
    fig = _figure(size, f"{name}  ({speed:g}x)")
    scene = _Scene(fig, trajectory, arm)
    return _write(fig, [scene], frames[:, None], writer, path, dpi, progress)


def animate_side_by_side(
    trajectories: Mapping[str, Trajectory],
    path,
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    size_per_run: tuple[float, float] = (5.0, 5.0),
    dpi: int = 80,
    title: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> pathlib.Path:
    """Write one animation of several runs, one panel each, left to right, on a common clock.

    Each panel is the scene of :func:`animate` (its own axes and arm length) with its label above
    it; frame ``j`` shows every run at time ``j speed / fps`` after its start, and a run that ended
    earlier stays at its last sample. With the two cases of Fig. 3 (Sec. VII) it shows the upright
    and the upside-down start recovering together.

    Parameters
    ----------
    trajectories : mapping of str to Trajectory
        Panel label to run, in panel order (at least one).
    path : str or Path
        Output file, ``.gif`` or ``.mp4`` (as :func:`animate`).
    fps, speed, dpi
        As :func:`animate`.
    size_per_run : (float, float)
        Size of each panel in inches.
    title : str
        Title above the panels (the speed is appended).
    progress : callable, optional
        Called as ``progress(frames_written, frames_total)`` after each frame.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        No trajectories, or as :func:`animate`.
    """
    path = pathlib.Path(path)
    writer = _writer(path, fps)
    runs = list(trajectories.items())
    if not runs:
        raise ValueError("animate_side_by_side needs at least one trajectory (a mapping label -> Trajectory).")
    per_run = [frame_indices(traj.t, fps, speed) for _, traj in runs]
    count = max(len(f) for f in per_run)
    frames = np.stack([np.concatenate([f, np.full(count - len(f), f[-1])]) for f in per_run], axis=1)
    fig = _figure((size_per_run[0] * len(runs), size_per_run[1]), f"{title}  ({speed:g}x)".strip())
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.16, top=0.85, wspace=0.2)  # room for the labels and captions
    scenes = [_Scene(fig, traj, _arm_length(traj, None), j, len(runs), label) for j, (label, traj) in enumerate(runs)]
    return _write(fig, scenes, frames, writer, path, dpi, progress)


def _write(
    fig: Figure, scenes: list, frames: np.ndarray, writer, path: pathlib.Path, dpi: int, progress
) -> pathlib.Path:
    """Write the video of ``fig`` with ``writer``: frame ``j`` shows scene ``i`` at its sample ``frames[j, i]``."""
    with writer.saving(fig, str(path), dpi):
        for j, row in enumerate(frames):
            for scene, k in zip(scenes, row):
                scene.show(int(k))
            writer.grab_frame()
            if progress is not None:
                progress(j + 1, len(frames))
    return path

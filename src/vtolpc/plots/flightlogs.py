"""Figures of a replayed or re-flown flight log: commands against the firmware's, positions against the real ones.

:func:`replay_figure`: thrust, the three torques and the desired roll and pitch, the controller's
against the firmware's logged commands, with the vehicle's actuator limits drawn (thrust
``[4 c r_min, 4 c r_max]``; at the logged thrust the largest torque about one axis,
:func:`torque_limits`). :func:`refly_figure`: the set point, the real (motion-capture) position and
the simulated one, per axis.
"""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

from vtolpc.flightlogs.log import FlightLog
from vtolpc.flightlogs.refly import ReflyResult
from vtolpc.flightlogs.replay import ReplayResult
from vtolpc.geometry.rotations import rpy_from_rotation
from vtolpc.model.actuators import QuadrotorMixer

__all__ = ["torque_limits", "replay_figure", "refly_figure", "save_figure"]

_DPI = 120


def torque_limits(mixer: QuadrotorMixer, thrust) -> np.ndarray:
    """The largest torque about each body axis alone at the collective ``thrust`` (N), shape (N, 3).

    With each rotor at ``r_h = u / (4 c)`` and the limits ``[r_min, r_max]``, roll (or pitch) moves
    two opposite rotors by ``+-delta``, ``tau = 2 c d delta``; yaw moves all four by ``+-delta``,
    ``tau = 4 delta``; ``delta = min(r_max - r_h, r_h - r_min)`` (0 where the thrust itself is
    out of range)."""
    c, d = float(mixer.c), float(mixer.d)
    r_h = np.asarray(thrust, dtype=float) / (4.0 * c)
    delta = np.clip(np.minimum(float(mixer.rotor_max) - r_h, r_h - float(mixer.rotor_min)), 0.0, None)
    return np.stack([2 * c * d * delta, 2 * c * d * delta, 4 * delta], axis=-1)


def replay_figure(log: FlightLog, result: ReplayResult, label: str, mixer: QuadrotorMixer | None) -> Figure:
    """Thrust, torques and desired roll / pitch: ``label`` against the firmware, limits dashed."""
    fig = Figure(figsize=(11, 9), constrained_layout=True)
    axes = fig.subplots(3, 2, sharex=True).ravel()
    t = result.t
    ax = axes[0]
    if log.thrust is not None:
        ax.plot(t, log.thrust, color="0.5", lw=1.0, label="firmware (logged)")
    ax.plot(t, result.thrust, lw=1.0, label=label)
    if mixer is not None:
        for bound in (4 * float(mixer.c) * float(mixer.rotor_min), 4 * float(mixer.c) * float(mixer.rotor_max)):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
    ax.set_ylabel("thrust (N)")
    ax.legend(loc="best", fontsize=8)
    limit = None
    if mixer is not None:
        limit = torque_limits(mixer, log.thrust if log.thrust is not None else result.thrust)
    for i, name in enumerate(("roll torque", "pitch torque", "yaw torque")):
        ax = axes[1 + i]
        if log.torque is not None:
            ax.plot(t, log.torque[:, i], color="0.5", lw=1.0)
        ax.plot(t, result.torque[:, i], lw=1.0)
        if limit is not None:
            ax.plot(t, limit[:, i], "k--", lw=0.8)
            ax.plot(t, -limit[:, i], "k--", lw=0.8)
        ax.set_ylabel(f"{name} (N m)")
    rpy = np.degrees(np.asarray(rpy_from_rotation(result.Rr)))
    logged = None if log.R_cmd is None else np.degrees(np.asarray(rpy_from_rotation(log.R_cmd)))
    for j, name in enumerate(("desired roll", "desired pitch")):
        ax = axes[4 + j]
        if logged is not None:
            ax.plot(t, logged[:, j], color="0.5", lw=1.0)
        ax.plot(t, rpy[:, j], lw=1.0)
        ax.set_ylabel(f"{name} (deg)")
        ax.set_xlabel("t (s)")
    fig.suptitle(f"{log.name}: {label} replayed on the logged states (grey: the firmware; dashed: actuator limits)")
    return fig


def refly_figure(log: FlightLog, result: ReflyResult, label: str) -> Figure:
    """Per axis (e3 down): the set point, the real position and the simulated one."""
    fig = Figure(figsize=(10, 8), constrained_layout=True)
    axes = fig.subplots(3, 1, sharex=True)
    n = result.t.size
    for i, ax in enumerate(axes):
        if log.x_sp is not None:
            ax.plot(result.t, log.x_sp[:n, i], color="0.6", ls=":", label="set point")
        ax.plot(result.t, result.x_real[:, i], color="0.3", lw=1.0, label=result.real_source)
        ax.plot(result.t, result.x_sim[:, i], lw=1.0, label=f"simulated ({label})")
        ax.set_ylabel(f"{'xyz'[i]} (m)")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{log.name} re-flown: RMS {1e3 * result.rms:.1f} mm, max {1e3 * result.max:.1f} mm")
    return fig


def save_figure(fig: Figure, path) -> pathlib.Path:
    """Write ``fig`` to ``path`` (its suffix is the format)."""
    path = pathlib.Path(path)
    fig.savefig(path, dpi=_DPI, format=path.suffix[1:])
    return path

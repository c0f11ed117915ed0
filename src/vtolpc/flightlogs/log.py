"""One flight-log type for every source, in vtolpc's conventions.

e3 **down** (the world and body frames of eq. 1-2; :mod:`vtolpc.flightlogs.frames`), SI units
(m, m/s, rad, rad/s, N, N m, s), attitudes as rotation matrices whose columns are the body axes
(and scalar-first quaternions on request). Time starts at the first sample. What a log does not
hold is ``None``, and :meth:`FlightLog.require` refuses a command that needs it, naming the
variables of the file that are missing.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.geometry.rotations import quaternion_from_rotation

__all__ = ["FlightLog", "GROUPS"]

GROUPS = ("state", "setpoint", "commands", "mocap")
"""The parts of a log a command may need: the measured state, the set point, the firmware's
commands (thrust, torque, desired attitude) and the motion-capture pose."""


@dataclasses.dataclass(frozen=True)
class FlightLog:
    """A flight log in vtolpc's conventions; ``N`` samples.

    Attributes
    ----------
    name : str
        The file's name.
    source : str
        ``"crazyflie"`` or ``"px4"``.
    t : (N,)
        Time since the first sample (s), strictly increasing.
    x, v : (N, 3)
        The on-board estimate of position (m) and velocity (m/s), e3 down.
    R : (N, 3, 3)
        The estimated attitude.
    w : (N, 3)
        The body rates (rad/s).
    x_sp, v_sp : (N, 3) or None
        The set point's position and velocity.
    yaw_sp : (N,) or None
        The set point's yaw about e3 (rad).
    thrust : (N,) or None
        The commanded collective thrust (N), along ``-b3``.
    torque : (N, 3) or None
        The commanded body torque (N m).
    R_cmd : (N, 3, 3) or None
        The controller's desired attitude.
    w_cmd : (N, 3) or None
        The controller's reference body rates (rad/s).
    mocap_x : (N, 3) or None
        The motion-capture position (m), where logged (samples without a pose are NaN).
    missing : dict
        Group (of :data:`GROUPS`) -> the file's variables that were needed for it and absent.
    start_time : float
        The first sample's time on the vehicle's clock (s).
    """

    name: str
    source: str
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    R: np.ndarray
    w: np.ndarray
    x_sp: np.ndarray | None = None
    v_sp: np.ndarray | None = None
    yaw_sp: np.ndarray | None = None
    thrust: np.ndarray | None = None
    torque: np.ndarray | None = None
    R_cmd: np.ndarray | None = None
    w_cmd: np.ndarray | None = None
    mocap_x: np.ndarray | None = None
    missing: dict = dataclasses.field(default_factory=dict)
    start_time: float = 0.0

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise FlightLogError(f"{self.name}: a flight log needs at least two samples, got {t.size}.")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise FlightLogError(
                f"{self.name}: timestamps must increase, but sample {k + 1} ({t[k + 1]:.6f} s) is not after sample {k}."
            )
        n = t.size
        for field in ("x", "v", "w", "x_sp", "v_sp", "torque", "w_cmd", "mocap_x"):
            a = getattr(self, field)
            if a is not None and np.shape(a) != (n, 3):
                raise FlightLogError(f"{self.name}: {field} must have shape ({n}, 3), got {np.shape(a)}.")
        for field in ("R", "R_cmd"):
            a = getattr(self, field)
            if a is not None and np.shape(a) != (n, 3, 3):
                raise FlightLogError(f"{self.name}: {field} must have shape ({n}, 3, 3), got {np.shape(a)}.")
        for field in ("yaw_sp", "thrust"):
            a = getattr(self, field)
            if a is not None and np.shape(a) != (n,):
                raise FlightLogError(f"{self.name}: {field} must have shape ({n},), got {np.shape(a)}.")

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """``t[-1]`` (s)."""
        return float(self.t[-1])

    @property
    def rate(self) -> float:
        """The mean sample rate (Hz)."""
        return (len(self) - 1) / self.duration

    def quaternions(self) -> np.ndarray:
        """The attitudes as scalar-first unit quaternions ``(w, x, y, z)``, ``w >= 0``, shape (N, 4)."""
        return np.asarray(quaternion_from_rotation(self.R))

    def has(self, group: str) -> bool:
        """Whether the log holds ``group`` (one of :data:`GROUPS`)."""
        fields = {
            "state": ("x",),
            "setpoint": ("x_sp", "v_sp"),
            "commands": ("thrust", "torque"),
            "mocap": ("mocap_x",),
        }[group]
        return all(getattr(self, f) is not None for f in fields)

    def require(self, *groups: str, command: str = "this command") -> FlightLog:
        """The log itself if it holds every group, else a :class:`FlightLogError` that names the
        missing variables of the file."""
        for group in groups:
            if not self.has(group):
                names = ", ".join(self.missing.get(group, ())) or group
                raise FlightLogError(
                    f"{self.name}: {command} needs the {group} ({names}), which this log does not hold."
                )
        return self

    def window(self, start: int, stop: int) -> FlightLog:
        """Samples ``start:stop``, with time restarted at the first of them."""
        sl = slice(start, stop)
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            a = getattr(self, f.name)
            if isinstance(a, np.ndarray):
                changes[f.name] = a[sl]
        t0 = float(self.t[sl][0])
        changes["t"] = self.t[sl] - t0
        changes["start_time"] = self.start_time + t0
        return dataclasses.replace(self, **changes)

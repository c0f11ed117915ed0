"""PX4 ULog flight logs, read with :mod:`pyulog`, as a :class:`~vtolpc.flightlogs.log.FlightLog`.

PX4 already uses vtolpc's conventions: a north-east-down world, a forward-right-down body frame and
scalar-first Hamilton quaternions (``q[0]`` is ``w``), timestamps in microseconds since boot. The
log's topics are resampled on the times of ``vehicle_local_position`` (the state's time base):
linear interpolation for vectors, normalised linear interpolation of sign-aligned quaternions for
attitudes, each held at its first and last sample outside its own span.

=============================  ===============================================================
FlightLog field                topic (fields)
=============================  ===============================================================
``x``, ``v``                   ``vehicle_local_position`` (``x y z``, ``vx vy vz``)
``R``                          ``vehicle_attitude`` (``q[0..3]``)
``w``                          ``vehicle_angular_velocity`` (``xyz[0..2]``), else
                               ``vehicle_attitude`` (``rollspeed pitchspeed yawspeed``), else
                               ``sensor_combined`` (``gyro_rad[0..2]``)
``x_sp``, ``v_sp``, ``yaw_sp`` ``vehicle_local_position_setpoint`` (``x y z``, ``vx vy vz``, ``yaw``)
``R_cmd``                      ``vehicle_attitude_setpoint`` (``q_d[0..3]``)
``w_cmd``                      ``vehicle_rates_setpoint`` (``roll pitch yaw``)
=============================  ===============================================================

PX4 logs its thrust and torque commands normalised to ``[-1, 1]`` (``actuator_controls_0``), not in
newtons: ``thrust`` and ``torque`` stay ``None`` (a replay against them would need the vehicle's
thrust curve, which the log does not hold).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pyulog import ULog

from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.flightlogs.log import FlightLog
from vtolpc.geometry.rotations import rotation_from_quaternion

__all__ = ["load_px4", "interpolate_quaternions"]

_US = 1e-6
_RATE_SOURCES = (
    ("vehicle_angular_velocity", ("xyz[0]", "xyz[1]", "xyz[2]")),
    ("vehicle_attitude", ("rollspeed", "pitchspeed", "yawspeed")),
    ("sensor_combined", ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]")),
)


def _topic(ulog, name: str):
    found = [d for d in ulog.data_list if d.name == name]
    if not found:
        return None
    return min(found, key=lambda d: d.multi_id).data


def _fields(data, fields, label: str, missing: list):
    if data is None or any(f not in data for f in fields):
        missing.extend(f"{label}.{f}" for f in fields if data is None or f not in data)
        return None
    return np.stack([np.asarray(data[f], dtype=float) for f in fields], axis=-1)


def _resample(times, data_t, values):
    return np.stack([np.interp(times, data_t, values[:, i]) for i in range(values.shape[1])], axis=-1)


def interpolate_quaternions(times, data_t, q) -> np.ndarray:
    """Scalar-first unit quaternions ``q`` (n, 4) at ``data_t`` resampled at ``times``: each sample
    sign-aligned with the one before (``q`` and ``-q`` are one rotation), interpolated linearly
    component-wise and normalised (held at the ends)."""
    q = np.asarray(q, dtype=float).copy()
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0.0:
            q[k] = -q[k]
    out = _resample(times, data_t, q)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def load_px4(path) -> FlightLog:
    """The :class:`FlightLog` of the ULog file ``path`` (see the module's table)."""
    path = Path(path)
    try:
        ulog = ULog(str(path))
    except (OSError, ValueError, IndexError, KeyError, TypeError) as exc:
        raise FlightLogError(f"{path}: not a readable PX4 ULog file ({type(exc).__name__}: {exc}).") from None
    where = path.name
    miss: dict[str, list] = {g: [] for g in ("state", "setpoint", "commands", "mocap")}
    lp = _topic(ulog, "vehicle_local_position")
    att = _topic(ulog, "vehicle_attitude")
    pos = _fields(lp, ("x", "y", "z"), "vehicle_local_position", miss["state"])
    vel = _fields(lp, ("vx", "vy", "vz"), "vehicle_local_position", miss["state"])
    quat = _fields(att, ("q[0]", "q[1]", "q[2]", "q[3]"), "vehicle_attitude", miss["state"])
    rates, rate_t = None, None
    for topic, fields in _RATE_SOURCES:
        data = _topic(ulog, topic)
        rates = _fields(data, fields, topic, [])
        if rates is not None:
            rate_t = np.asarray(data["timestamp"], dtype=float) * _US
            break
    if rates is None:
        miss["state"].append("vehicle_angular_velocity.xyz[0..2] (or vehicle_attitude rates, sensor_combined.gyro_rad)")
    if miss["state"]:
        raise FlightLogError(f"{where}: the log lacks the state {', '.join(miss['state'])}; every command needs it.")
    t = np.asarray(lp["timestamp"], dtype=float) * _US
    keep = np.concatenate([[True], np.diff(t) > 0])  # repeated stamps: keep the first
    t, pos, vel = t[keep], pos[keep], vel[keep]
    att_t = np.asarray(att["timestamp"], dtype=float) * _US
    R = np.asarray(rotation_from_quaternion(interpolate_quaternions(t, att_t, quat)))
    w = _resample(t, rate_t, rates)
    sp = _topic(ulog, "vehicle_local_position_setpoint")
    sp_x = _fields(sp, ("x", "y", "z"), "vehicle_local_position_setpoint", miss["setpoint"])
    sp_v = _fields(sp, ("vx", "vy", "vz"), "vehicle_local_position_setpoint", miss["setpoint"])
    sp_yaw = _fields(sp, ("yaw",), "vehicle_local_position_setpoint", miss["setpoint"])
    if sp_x is not None and sp_v is not None:
        sp_t = np.asarray(sp["timestamp"], dtype=float) * _US
        sp_x, sp_v = _resample(t, sp_t, sp_x), _resample(t, sp_t, sp_v)
        sp_yaw = None if sp_yaw is None else _resample(t, sp_t, sp_yaw)[:, 0]
    else:
        sp_x = sp_v = sp_yaw = None
    ats = _topic(ulog, "vehicle_attitude_setpoint")
    q_d = _fields(ats, ("q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]"), "vehicle_attitude_setpoint", miss["commands"])
    R_cmd = None
    if q_d is not None:
        R_cmd = np.asarray(
            rotation_from_quaternion(interpolate_quaternions(t, np.asarray(ats["timestamp"], float) * _US, q_d))
        )
    rsp = _topic(ulog, "vehicle_rates_setpoint")
    w_cmd = _fields(rsp, ("roll", "pitch", "yaw"), "vehicle_rates_setpoint", miss["commands"])
    if w_cmd is not None:
        w_cmd = _resample(t, np.asarray(rsp["timestamp"], float) * _US, w_cmd)
    miss["commands"].append("thrust (N) and torque (N m): PX4 logs them normalised (actuator_controls_0)")
    miss["mocap"].append("a motion-capture pose (PX4 logs hold the estimator's state)")
    return FlightLog(
        name=where,
        source="px4",
        t=t - t[0],
        x=pos,
        v=vel,
        R=R,
        w=w,
        x_sp=sp_x,
        v_sp=sp_v,
        yaw_sp=sp_yaw,
        R_cmd=R_cmd,
        w_cmd=w_cmd,
        missing={g: tuple(v) for g, v in miss.items() if v},
        start_time=float(t[0]),
    )

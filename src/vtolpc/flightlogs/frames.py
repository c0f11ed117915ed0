r"""The frame conversion at the edge of a flight log: z-up (ENU world, FLU body) to vtolpc's e3 down.

The Crazyflie logs in a world frame with ``z`` up (x forward, y left: ENU-like) and a body frame
x forward, y left, z up (FLU). vtolpc's world has e3 **down** and its thrust acts along ``-b3``
(paper eq. 1), so both frames are turned half a turn about their x axis:

.. math::
    P = \operatorname{diag}(1, -1, -1) = \exp(\pi\,\hat e_1), \qquad
    x = P x_{\uparrow}, \quad v = P v_{\uparrow}, \quad R = P R_{\uparrow} P, \quad
    \omega = P \omega_{\uparrow}, \quad \tau = P \tau_{\uparrow}. \tag{F1}

``P`` is a rotation (``det P = 1``), so a cross product, ``vee`` and the geodesic distance are
preserved: ``P (a \times b) = (P a) \times (P b)``. The thrust magnitude is unchanged; the
firmware's thrust along ``+b3_up`` is a thrust along ``-b3`` here. The yaw about the vertical
changes sign, ``psi = -psi_up`` (ZYX angles: ``roll = roll_up``, ``pitch = -pitch_up``,
``yaw = -yaw_up``), and a scalar-first unit quaternion ``(w, x, y, z)`` of ``R_up`` becomes
``(w, x, -y, -z)`` (F2). The world x axis is kept, so in vtolpc's frame y points right of the
Crazyflie's x axis and z down: a right-handed north-east-down-like frame when x is north.

PX4 logs are already north-east-down (world) and forward-right-down (body), scalar-first: they
need no conversion.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Z_UP_TO_DOWN", "vector_from_z_up", "rotation_from_z_up", "quaternion_from_z_up", "rotation_from_rpy_z_up"]

Z_UP_TO_DOWN = np.diag([1.0, -1.0, -1.0])
"""``P`` of eq. (F1): half a turn about x, its own inverse."""


def vector_from_z_up(a) -> np.ndarray:
    """``P a`` (F1) for vectors stacked on the last axis (positions, velocities, rates, torques)."""
    return np.asarray(a, dtype=float) * np.array([1.0, -1.0, -1.0])


def rotation_from_z_up(R) -> np.ndarray:
    """``P R P`` (F1) for rotations stacked on the leading axes, shape ``(..., 3, 3)``."""
    s = np.array([1.0, -1.0, -1.0])
    return np.asarray(R, dtype=float) * s[:, None] * s[None, :]


def quaternion_from_z_up(q) -> np.ndarray:
    """A scalar-first unit quaternion ``(w, x, y, z)`` of ``R_up`` -> that of ``P R_up P`` (F2)."""
    return np.asarray(q, dtype=float) * np.array([1.0, 1.0, -1.0, -1.0])


def rotation_from_rpy_z_up(rpy) -> np.ndarray:
    """The vtolpc-frame rotation of z-up ZYX angles ``(roll, pitch, yaw)`` (rad), shape ``(..., 3)``.

    ``R_up = Rz(yaw) Ry(pitch) Rx(roll)`` (the Crazyflie's ``quat2rpy`` convention), then (F1).
    Written out in NumPy (the angles of a whole log at once, no JAX).
    """
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )
    return rotation_from_z_up(R)

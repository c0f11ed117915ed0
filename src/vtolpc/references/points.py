r"""References with a constant velocity: a set point and a straight line.

* :class:`SetPoint`: ``x*(t) = p``, ``psi*(t) = psi_0`` (R1); the set point of the paper,
  :class:`vtolpc.Target` with ``R* = Rz(psi_0)`` (:meth:`SetPoint.target`).
* :class:`Line`: ``x*(t) = p_0 + u (t - t_0)`` (R2), constant velocity ``u``, for all ``t``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from vtolpc.geometry.rotations import rotation_from_rpy
from vtolpc.geometry.types import ScalarLike, Vector3, Vector3Like
from vtolpc.model.target import Target
from vtolpc.references.checks import finite_scalar
from vtolpc.references.heading import (
    AbstractHeading,
    AbstractPathReference,
    ConstantHeading,
    as_heading,
)
from vtolpc.validation import finite_vector

__all__ = ["Line", "SetPoint"]


class SetPoint(AbstractPathReference):
    """A constant reference, eq. (R1): hover at ``position`` with yaw ``heading``.

    Parameters
    ----------
    position : (3,)
        ``p`` (m), e3 down.
    heading : float
        ``psi_0`` (rad), the yaw about e3.
    """

    point: jnp.ndarray
    heading_rule: AbstractHeading

    def __init__(self, position: Vector3Like = (0.0, 0.0, 0.0), heading: float | str | AbstractHeading = 0.0):
        self.point = jnp.asarray(finite_vector(position, "SetPoint position"))
        self.heading_rule = as_heading(heading, "SetPoint")

    def position(self, t: ScalarLike) -> Vector3:
        return self.point + 0.0 * t

    @classmethod
    def from_target(cls, target: Target) -> SetPoint:
        """The set point of a :class:`vtolpc.Target`: ``p = x*``, ``psi_0 = atan2(R*_21, R*_11)``."""
        R = np.asarray(target.attitude)
        return cls(np.asarray(target.position), float(np.arctan2(R[1, 0], R[0, 0])))

    def target(self) -> Target:
        """The :class:`vtolpc.Target` ``(x* = p, R* = Rz(psi_0))`` (a constant heading only)."""
        if not isinstance(self.heading_rule, ConstantHeading):
            raise ValueError("SetPoint.target needs a constant heading (a yaw angle), not a heading rule.")
        yaw = float(self.heading_rule.psi)
        return Target(np.asarray(self.point), np.asarray(rotation_from_rpy(0.0, 0.0, yaw)))


class Line(AbstractPathReference):
    """A straight line at constant velocity, eq. (R2): ``x*(t) = start + velocity (t - start_time)``.

    Parameters
    ----------
    start : (3,)
        ``p_0 = x*(t_0)`` (m).
    velocity : (3,)
        ``u`` (m/s); a climb has ``u_3 < 0`` (e3 down).
    start_time : float
        ``t_0`` (s).
    heading : float, ``"velocity"`` or AbstractHeading
        A constant yaw (rad), or along the horizontal velocity (needs ``(u_1, u_2) != 0``).
    """

    start: jnp.ndarray
    rate: jnp.ndarray
    start_time: jnp.ndarray
    heading_rule: AbstractHeading

    def __init__(
        self,
        start: Vector3Like,
        velocity: Vector3Like,
        start_time: float = 0.0,
        heading: float | str | AbstractHeading = 0.0,
    ):
        self.start = jnp.asarray(finite_vector(start, "Line start"))
        self.rate = jnp.asarray(finite_vector(velocity, "Line velocity"))
        self.start_time = jnp.asarray(finite_scalar(start_time, "Line start_time"))
        self.heading_rule = as_heading(heading, "Line")

    def position(self, t: ScalarLike) -> Vector3:
        return self.start + self.rate * (t - self.start_time)

    def span(self) -> tuple[float, float]:
        t0 = float(self.start_time)
        return t0, t0

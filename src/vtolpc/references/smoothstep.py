r"""A C^4 transition between two set points: the degree-9 smoothstep.

.. math::
    s(\tau) = \tau^5\,(126 - 420\tau + 540\tau^2 - 315\tau^3 + 70\tau^4), \qquad
    \tau = \operatorname{hold}\Big(\frac{t - t_0}{D}, 0, 1\Big), \tag{R7}

    x^*(t) = p_0 + s(\tau)\,(p_1 - p_0), \qquad \psi^*(t) = \psi_0 + s(\tau)\,(\psi_1 - \psi_0).

``s`` is the unique degree-9 polynomial with ``s(0) = 0``, ``s(1) = 1`` and ``s^{(k)}(0) =
s^{(k)}(1) = 0`` for ``k = 1..4`` (its derivative is ``630 tau^4 (1 - tau)^4``), so the reference is
C^4 for all ``t`` (held constant before ``t_0`` and after ``t_0 + D``): velocity, acceleration, jerk
and snap are exactly zero at both ends. The peak speed is ``(315/128) |p_1 - p_0| / D`` at
``tau = 1/2``. The yaw moves the way it is given (``psi_1 - psi_0`` is not wrapped).
"""

from __future__ import annotations

import jax.numpy as jnp

from vtolpc.geometry.types import Scalar, ScalarLike, Vector3, Vector3Like
from vtolpc.references.base import AbstractReference, hold
from vtolpc.references.checks import finite_scalar
from vtolpc.references.heading import ConstantHeading
from vtolpc.references.points import SetPoint
from vtolpc.validation import finite_vector, positive_scalar

__all__ = ["SmoothStep", "smoothstep9"]

_SMOOTHSTEP9 = (126.0, -420.0, 540.0, -315.0, 70.0)


def smoothstep9(tau: ScalarLike) -> Scalar:
    """``s(tau)`` of eq. (R7) on ``[0, 1]`` (Horner's scheme)."""
    value = _SMOOTHSTEP9[-1]
    for c in _SMOOTHSTEP9[-2::-1]:
        value = value * tau + c
    return tau**5 * value


def _set_point(value: SetPoint | Vector3Like, name: str) -> SetPoint:
    point = value if isinstance(value, SetPoint) else SetPoint(finite_vector(value, f"SmoothStep {name}"))
    if not isinstance(point.heading_rule, ConstantHeading):
        raise ValueError(f"SmoothStep {name} must be a SetPoint with a constant heading (a yaw angle) or a position.")
    return point


class SmoothStep(AbstractReference):
    """From set point ``start`` to set point ``end`` over ``duration``, eq. (R7).

    Parameters
    ----------
    start, end : SetPoint or (3,)
        ``(p_0, psi_0)`` and ``(p_1, psi_1)``; a bare position has yaw 0.
    duration : float
        ``D > 0`` (s).
    start_time : float
        ``t_0`` (s).
    """

    start: SetPoint
    end: SetPoint
    rate: jnp.ndarray
    start_time: jnp.ndarray

    def __init__(
        self, start: SetPoint | Vector3Like, end: SetPoint | Vector3Like, duration: float, start_time: float = 0.0
    ):
        self.start = _set_point(start, "start")
        self.end = _set_point(end, "end")
        self.rate = jnp.asarray(1.0 / positive_scalar(duration, "SmoothStep duration"))
        self.start_time = jnp.asarray(finite_scalar(start_time, "SmoothStep start_time"))

    def progress(self, t: ScalarLike) -> Scalar:
        """``s(tau(t))`` in ``[0, 1]``, eq. (R7)."""
        return smoothstep9(hold((t - self.start_time) * self.rate, 0.0, 1.0))

    def position(self, t: ScalarLike) -> Vector3:
        p0, p1 = self.start.point, self.end.point
        return p0 + self.progress(t) * (p1 - p0)

    def heading(self, t: ScalarLike) -> Scalar:
        psi0, psi1 = self.start.heading_rule.psi, self.end.heading_rule.psi
        return psi0 + self.progress(t) * (psi1 - psi0)

    def span(self) -> tuple[float, float]:
        t0 = float(self.start_time)
        return t0, t0 + float(1.0 / self.rate)

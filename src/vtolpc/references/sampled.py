r"""A reference through samples: quintic Hermite interpolation of positions, velocities and accelerations.

Given samples ``(t_k, p_k, v_k, a_k)``, segment ``k`` is the unique quintic with those values and
first two derivatives at both of its ends (the Hermite map of :mod:`vtolpc.references.polynomial`,
three orders):

.. math::
    x^*(t) = \sum_{i=0}^{5} b_{k,i}\, s^i,\quad s = \frac{t - t_k}{T_k}, \qquad
    b_k = H \,(p_k, T_k v_k, T_k^2 a_k, p_{k+1}, T_k v_{k+1}, T_k^2 a_{k+1}) \tag{S1}

so ``x*``, ``x*'`` and ``x*''`` are continuous and equal the samples at the knots (the curve is
C2; its jerk and snap, which ``wr`` and ``wr'`` of eq. (6) need, are those of each quintic).
The heading is a yaw curve through ``(t_k, psi_k, psi'_k, psi''_k)`` by the same map, or a
constant. Consistent samples matter: a position and a velocity that disagree (a quantised log)
make the quintic oscillate between knots; smooth them first (:mod:`vtolpc.flightlogs.setpoints`).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.references.heading import AbstractHeading, AbstractPathReference, SplineHeading, as_heading
from vtolpc.references.polynomial import PiecewisePolynomial, hermite_map
from vtolpc.validation import as_float_array

__all__ = ["SampledReference", "hermite_curve"]

_H = hermite_map(3)


def hermite_curve(
    times: ArrayLike, values: ArrayLike, rates: ArrayLike, accelerations: ArrayLike, owner: str = "SampledReference"
) -> PiecewisePolynomial:
    """The C2 piecewise quintic (S1) through ``values``, ``rates``, ``accelerations`` (n, dim) at ``times`` (n,)."""
    t = as_float_array(times, f"{owner} times")
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"{owner} times must be at least two finite, strictly increasing times (s).")
    parts = []
    for label, a in (("values", values), ("rates", rates), ("accelerations", accelerations)):
        a = as_float_array(a, f"{owner} {label}")
        a = a[:, None] if a.ndim == 1 else a
        if a.shape[0] != t.size or a.ndim != 2 or not np.all(np.isfinite(a)):
            raise ValueError(f"{owner} {label} must be finite with one row per time ({t.size}), got shape {a.shape}.")
        parts.append(a)
    p, v, acc = parts
    T = np.diff(t)[:, None]
    d = np.stack([p[:-1], T * v[:-1], T**2 * acc[:-1], p[1:], T * v[1:], T**2 * acc[1:]], axis=1)
    return PiecewisePolynomial(t, np.einsum("ij,njd->nid", _H, d))


class SampledReference(AbstractPathReference):
    """The reference (S1) through sampled positions (m), velocities (m/s) and accelerations (m/s^2).

    Parameters
    ----------
    times : (n,)
        Strictly increasing sample times (s), ``n >= 2``.
    positions, velocities, accelerations : (n, 3)
        ``x*``, ``x*'``, ``x*''`` at the samples (e3 down).
    heading : float, AbstractHeading or (n, 3)
        A constant yaw (rad), a heading rule, or the yaw samples ``(psi, psi', psi'')`` per time
        (rad, rad/s, rad/s^2), interpolated by (S1) too.

    Outside ``[t_0, t_{n-1}]`` the reference holds its end position.
    """

    continuity: ClassVar[int] = 2  # (S1) joins its quintics with continuous x*, x*', x*'' only

    curve: PiecewisePolynomial
    heading_rule: AbstractHeading

    def __init__(
        self,
        times: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike,
        accelerations: ArrayLike,
        heading: float | AbstractHeading | ArrayLike = 0.0,
    ):
        self.curve = hermite_curve(times, positions, velocities, accelerations)
        if self.curve.coefficients.shape[-1] != 3:
            raise ValueError("SampledReference positions must have three components (x, y, z).")
        if np.ndim(heading) == 2:
            yaw = as_float_array(heading, "SampledReference heading")
            self.heading_rule = SplineHeading(hermite_curve(times, yaw[:, 0], yaw[:, 1], yaw[:, 2]))
        else:
            self.heading_rule = as_heading(heading, "SampledReference")

    def position(self, t: ScalarLike) -> Vector3:
        return self.curve(t)

    def span(self) -> tuple[float, float]:
        return float(self.curve.breaks[0]), float(self.curve.breaks[-1])

    @property
    def times(self) -> jnp.ndarray:
        """The sample times (s)."""
        return self.curve.breaks

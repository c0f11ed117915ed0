r"""Periodic curves in a plane: circle, ellipse, figure eight, and the climbing circle (helix).

With the plane's orthonormal axes ``(u, w)``, the centre ``c``, the period ``T`` and the phase
``phi``, the angle ``theta(t) = 2 pi t / T + phi`` runs once round per period and

.. math::
    \text{Circle (R3):}\quad & x^*(t) = c + r(\cos\theta\, u + \sin\theta\, w), \\
    \text{Ellipse (R4):}\quad & x^*(t) = c + a\cos\theta\, u + b\sin\theta\, w, \\
    \text{Lemniscate of Gerono (R5):}\quad & x^*(t) = c + a\sin\theta\, u + b\sin 2\theta\, w, \\
    \text{Helix (R6):}\quad & x^*(t) = c + r(\cos\theta\, e_1 + \sin\theta\, e_2) - \dot h\, t\, e_3 .

The plane ``"xy"`` (``u = e1``, ``w = e2``, horizontal) is the default: with e3 down the motion is
clockwise seen from above, i.e. a positive yaw rate, and a velocity-aligned heading is
``theta + pi/2`` on a circle. ``"xz"`` and ``"yz"`` are vertical planes; any other plane is given by
two vectors (orthonormalised in order). The figure eight is Gerono's, not Bernoulli's: its
coordinates are trigonometric polynomials, so every derivative is bounded and its horizontal
speed never vanishes in a horizontal plane (``a cos theta`` and ``2 b cos 2 theta`` are never
zero together). A helix climbs for ``h' > 0`` (its altitude ``-z`` grows; e3 is down).
"""

from __future__ import annotations

import abc

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from vtolpc.geometry.types import Scalar, ScalarLike, Vector3, Vector3Like
from vtolpc.references.checks import finite_scalar
from vtolpc.references.heading import AbstractHeading, AbstractPathReference, as_heading
from vtolpc.validation import as_float_array, finite_vector, positive_scalar

__all__ = ["Circle", "Ellipse", "Helix", "Lemniscate", "plane_axes"]

_PLANES = {
    "xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
}


def plane_axes(plane: str | Float[ArrayLike, "2 3"], name: str) -> np.ndarray:
    """The orthonormal axes ``(u, w)`` (shape (2, 3)) of ``"xy"``, ``"xz"``, ``"yz"`` or two vectors."""
    if isinstance(plane, str):
        if plane not in _PLANES:
            raise ValueError(f"{name} must be 'xy', 'xz', 'yz' or two 3-vectors spanning the plane, got {plane!r}.")
        return np.array(_PLANES[plane])
    axes = as_float_array(plane, name)
    if axes.shape != (2, 3) or not np.all(np.isfinite(axes)):
        raise ValueError(f"{name} must be 'xy', 'xz', 'yz' or two finite 3-vectors (shape (2, 3)), got {plane!r}.")
    u, w = axes
    u_norm = np.linalg.norm(u)
    w = w - (w @ u) * u / u_norm**2 if u_norm > 0 else w
    w_norm = np.linalg.norm(w)
    if u_norm == 0 or w_norm <= 1e-9 * np.linalg.norm(axes[1]):
        raise ValueError(f"{name} vectors must be nonzero and not parallel, got {axes.tolist()}.")
    return np.stack([u / u_norm, w / w_norm])


def _circle(radius: Scalar, theta: Scalar) -> tuple[Scalar, Scalar]:
    return radius * jnp.cos(theta), radius * jnp.sin(theta)


class AbstractPlanarOrbit(AbstractPathReference):
    """A periodic curve ``c + f(theta) u + g(theta) w``; subclasses give :meth:`coordinates`."""

    centre: jnp.ndarray
    axes: jnp.ndarray
    rate: jnp.ndarray
    phase: jnp.ndarray
    heading_rule: AbstractHeading

    def _init_orbit(
        self,
        name: str,
        centre: Vector3Like,
        period: float,
        plane: str | Float[ArrayLike, "2 3"],
        phase: float,
        heading: float | str | AbstractHeading,
    ) -> None:
        self.centre = jnp.asarray(finite_vector(centre, f"{name} centre"))
        self.rate = jnp.asarray(2.0 * np.pi / positive_scalar(period, f"{name} period"))
        self.axes = jnp.asarray(plane_axes(plane, f"{name} plane"))
        self.phase = jnp.asarray(finite_scalar(phase, f"{name} phase"))
        self.heading_rule = as_heading(heading, name)

    @abc.abstractmethod
    def coordinates(self, theta: Scalar) -> tuple[Scalar, Scalar]:
        """``(f(theta), g(theta))``: the curve in the plane's axes (m)."""

    @property
    def period(self) -> float:
        """``T`` (s)."""
        return float(2.0 * np.pi / self.rate)

    def position(self, t: ScalarLike) -> Vector3:
        f, g = self.coordinates(self.rate * t + self.phase)
        return self.centre + f * self.axes[0] + g * self.axes[1]

    def span(self) -> tuple[float, float]:
        return 0.0, self.period


class Circle(AbstractPlanarOrbit):
    """A circle at constant speed ``2 pi r / T``, eq. (R3).

    Parameters
    ----------
    centre : (3,)
        ``c`` (m).
    radius : float
        ``r > 0`` (m).
    period : float
        ``T > 0`` (s), one revolution.
    plane : ``"xy"``, ``"xz"``, ``"yz"`` or (2, 3)
        The plane's axes ``(u, w)``; default horizontal.
    phase : float
        ``phi`` (rad): ``x*(0) = c + r (cos phi u + sin phi w)``.
    heading : float, ``"velocity"`` or AbstractHeading
        A constant yaw (rad) or along the horizontal velocity (not in a vertical plane: it stops
        at the top and bottom).
    """

    radius: jnp.ndarray

    def __init__(
        self,
        centre: Vector3Like,
        radius: float,
        period: float,
        plane: str | Float[ArrayLike, "2 3"] = "xy",
        phase: float = 0.0,
        heading: float | str | AbstractHeading = 0.0,
    ):
        self.radius = jnp.asarray(positive_scalar(radius, "Circle radius"))
        self._init_orbit("Circle", centre, period, plane, phase, heading)

    def coordinates(self, theta: Scalar) -> tuple[Scalar, Scalar]:
        return _circle(self.radius, theta)


class Ellipse(AbstractPlanarOrbit):
    """An ellipse with semi-axes ``a`` along ``u`` and ``b`` along ``w``, eq. (R4).

    Parameters are those of :class:`Circle` with ``semi_axes = (a, b)``, both ``> 0`` (m), for the
    radius.
    """

    semi_axes: jnp.ndarray

    def __init__(
        self,
        centre: Vector3Like,
        semi_axes: Float[ArrayLike, " 2"],
        period: float,
        plane: str | Float[ArrayLike, "2 3"] = "xy",
        phase: float = 0.0,
        heading: float | str | AbstractHeading = 0.0,
    ):
        ab = as_float_array(semi_axes, "Ellipse semi_axes")
        if ab.shape != (2,) or not np.all(np.isfinite(ab)) or np.any(ab <= 0):
            raise ValueError(f"Ellipse semi_axes must be two finite lengths (a, b) > 0 (m), got {semi_axes!r}.")
        self.semi_axes = jnp.asarray(ab)
        self._init_orbit("Ellipse", centre, period, plane, phase, heading)

    def coordinates(self, theta: Scalar) -> tuple[Scalar, Scalar]:
        return self.semi_axes[0] * jnp.cos(theta), self.semi_axes[1] * jnp.sin(theta)


class Lemniscate(AbstractPlanarOrbit):
    """A figure eight, the lemniscate of Gerono, eq. (R5): ``a sin(theta) u + b sin(2 theta) w``.

    It crosses itself at the centre (``theta = 0, pi``), spans ``[-a, a]`` along ``u`` and
    ``[-b, b]`` along ``w``, and is traversed once per period.

    Parameters
    ----------
    centre, period, plane, phase, heading
        As for :class:`Circle`.
    half_length : float
        ``a > 0`` (m).
    half_width : float, optional
        ``b > 0`` (m); default ``a / 2``, Gerono's own proportions
        (``a sin theta u + a sin theta cos theta w``).
    """

    half_length: jnp.ndarray
    half_width: jnp.ndarray

    def __init__(
        self,
        centre: Vector3Like,
        half_length: float,
        period: float,
        half_width: float | None = None,
        plane: str | Float[ArrayLike, "2 3"] = "xy",
        phase: float = 0.0,
        heading: float | str | AbstractHeading = 0.0,
    ):
        a = positive_scalar(half_length, "Lemniscate half_length")
        self.half_length = jnp.asarray(a)
        self.half_width = jnp.asarray(
            a / 2 if half_width is None else positive_scalar(half_width, "Lemniscate half_width")
        )
        self._init_orbit("Lemniscate", centre, period, plane, phase, heading)

    def coordinates(self, theta: Scalar) -> tuple[Scalar, Scalar]:
        return self.half_length * jnp.sin(theta), self.half_width * jnp.sin(2.0 * theta)


class Helix(AbstractPlanarOrbit):
    """A horizontal circle that climbs at a constant rate, eq. (R6).

    Parameters
    ----------
    centre : (3,)
        ``c`` (m), the circle's centre at ``t = 0``.
    radius, period, phase, heading
        As for :class:`Circle` (the plane is horizontal).
    climb_rate : float
        ``h'`` (m/s): ``z`` decreases at this rate (e3 down), so ``h' > 0`` climbs.
    """

    radius: jnp.ndarray
    climb_rate: jnp.ndarray

    def __init__(
        self,
        centre: Vector3Like,
        radius: float,
        period: float,
        climb_rate: float,
        phase: float = 0.0,
        heading: float | str | AbstractHeading = 0.0,
    ):
        self.radius = jnp.asarray(positive_scalar(radius, "Helix radius"))
        self.climb_rate = jnp.asarray(finite_scalar(climb_rate, "Helix climb_rate"))
        self._init_orbit("Helix", centre, period, "xy", phase, heading)

    def coordinates(self, theta: Scalar) -> tuple[Scalar, Scalar]:
        return _circle(self.radius, theta)

    def position(self, t: ScalarLike) -> Vector3:
        return super().position(t).at[2].add(-self.climb_rate * t)  # climbs: -z is up

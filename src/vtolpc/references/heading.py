r"""Heading rules: how a reference turns its position into a yaw ``psi*(t)``.

Three rules (e3 down, so a positive yaw turns ``b1`` from north ``e1`` towards east ``e2``):

* :class:`ConstantHeading`, ``psi*(t) = psi_0``;
* :class:`VelocityHeading`, ``b1`` along the horizontal velocity,
  ``psi*(t) = atan2(x*_2'(t), x*_1'(t)) + offset`` (H1), defined only where
  ``|(x*_1', x*_2')| > 0``: the reference's constructor rejects a span where it vanishes;
* :class:`SplineHeading`, a yaw curve of its own (e.g. minimum-snap through yaw waypoints).

:func:`as_heading` reads the short forms the references accept: a number (a constant yaw), the
string ``"velocity"``, or a rule.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.geometry.types import Scalar, ScalarLike
from vtolpc.references.base import AbstractReference
from vtolpc.references.checks import finite_scalar
from vtolpc.references.polynomial import PiecewisePolynomial
from vtolpc.validation import positive_scalar

__all__ = [
    "AbstractHeading",
    "AbstractPathReference",
    "ConstantHeading",
    "SplineHeading",
    "VelocityHeading",
    "as_heading",
]

_CHECK_SAMPLES = 4097  # 4096 intervals: quarter periods of a periodic curve fall on the grid


class AbstractHeading(eqx.Module):
    """A rule ``psi*(t)`` given the reference's position curve."""

    @abc.abstractmethod
    def __call__(self, reference: AbstractReference, t: ScalarLike) -> Scalar:
        """The yaw ``psi*(t)`` (rad), scalar."""

    def check(self, reference: AbstractReference) -> None:
        """Raise ``ValueError`` if the rule is undefined somewhere on ``reference.span()``."""


class ConstantHeading(AbstractHeading):
    """``psi*(t) = psi`` (rad)."""

    psi: jnp.ndarray

    def __init__(self, psi: ScalarLike = 0.0):
        a = finite_scalar(psi, "ConstantHeading psi")
        self.psi = jnp.asarray(a)

    def __call__(self, reference: AbstractReference, t: ScalarLike) -> Scalar:
        return self.psi + 0.0 * t  # the dtype and shape of a time function


class VelocityHeading(AbstractHeading):
    r"""``b1`` along the horizontal velocity, eq. (H1): ``psi* = atan2(v_2, v_1) + offset``.

    Parameters
    ----------
    offset : float
        Added yaw (rad): ``pi/2`` points ``b1`` to the right of the motion (e3 down: a positive
        yaw turns clockwise seen from above).
    min_speed : float
        The smallest horizontal speed (m/s) at which the heading counts as defined; the
        constructor of the reference samples its span and rejects it where the speed is lower
        (the heading rate ``(v_1 a_2 - v_2 a_1) / |v_h|^2`` grows without bound as ``|v_h| -> 0``).
    """

    offset: jnp.ndarray
    min_speed: float = eqx.field(static=True)

    def __init__(self, offset: float = 0.0, min_speed: float = 1e-2):
        self.offset = jnp.asarray(finite_scalar(offset, "VelocityHeading offset"))
        self.min_speed = float(positive_scalar(min_speed, "VelocityHeading min_speed"))

    def __call__(self, reference: AbstractReference, t: ScalarLike) -> Scalar:
        v = reference.velocity(t)
        return jnp.arctan2(v[1], v[0]) + self.offset

    def check(self, reference: AbstractReference) -> None:
        start, end = reference.span()
        ts = np.linspace(start, end, _CHECK_SAMPLES if end > start else 1)
        v = np.asarray(jax.vmap(reference.velocity)(jnp.asarray(ts)))
        speed = np.hypot(v[:, 0], v[:, 1])
        k = int(np.argmin(speed))
        if speed[k] < self.min_speed:
            raise ValueError(
                f"{type(reference).__name__} heading 'velocity' is undefined at t = {ts[k]:.6g} s: the horizontal "
                f"speed there is {speed[k]:.3g} m/s, below min_speed = {self.min_speed:g} m/s; give a constant heading "
                "(or yaw waypoints) instead."
            )


class SplineHeading(AbstractHeading):
    """A yaw curve of its own: ``psi*(t) = p(t)`` for a one-component :class:`PiecewisePolynomial`."""

    curve: PiecewisePolynomial

    def __init__(self, curve: PiecewisePolynomial):
        if not isinstance(curve, PiecewisePolynomial) or curve.coefficients.shape[-1] != 1:
            raise ValueError("SplineHeading curve must be a PiecewisePolynomial with one component (the yaw).")
        self.curve = curve

    def __call__(self, reference: AbstractReference, t: ScalarLike) -> Scalar:
        return self.curve(t)[0]


def as_heading(heading: float | str | AbstractHeading, owner: str) -> AbstractHeading:
    """A heading rule from a yaw (rad), ``"velocity"`` or an :class:`AbstractHeading`; ``owner``
    (e.g. ``"Circle"``) starts the error message."""
    if isinstance(heading, AbstractHeading):
        return heading
    if isinstance(heading, str) and heading == "velocity":
        return VelocityHeading()
    if isinstance(heading, str) or np.ndim(heading) != 0:
        raise ValueError(
            f"{owner} heading must be a yaw angle (rad), 'velocity' or an AbstractHeading, got {heading!r}."
        )
    return ConstantHeading(finite_scalar(heading, f"{owner} heading"))


class AbstractPathReference(AbstractReference):
    """A reference whose heading follows a rule (:class:`AbstractHeading`), checked at construction.

    Subclasses set ``heading_rule`` (with :func:`as_heading`) and implement :meth:`position`.
    """

    heading_rule: eqx.AbstractVar[AbstractHeading]

    def __check_init__(self) -> None:
        self.heading_rule.check(self)

    def heading(self, t: ScalarLike) -> Scalar:
        return self.heading_rule(self, t)

r"""The interface of a reference: a desired position and heading as functions of time.

A reference is a curve ``t -> (x*(t), psi*(t))``: a position in the inertial frame (metres, e3
down) and a heading, the yaw ``psi*`` about e3 (rad; ``b1 = (cos psi, sin psi, 0)`` at hover, the
aerospace ZYX yaw of ``vtolpc.rotation_from_rpy``). The paper stabilises a set point; by its
Remark V.5 the same architecture tracks a curve once the point-mass controller is fed the
reference and its derivatives. Those derivatives, up to snap ``x*''''`` (what ``wr'`` of eq. (6)
needs once ``Td`` contains ``x*''``), come from forward-mode automatic differentiation of
:meth:`AbstractReference.position` and :meth:`AbstractReference.heading`: no reference carries
derivative code.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from vtolpc.geometry.types import Scalar, ScalarLike, Vector3

__all__ = [
    "FEEDFORWARD_CONTINUITY",
    "AbstractReference",
    "ReferenceJet",
    "hold",
    "require_continuity",
    "time_derivatives",
]


class ReferenceJet(NamedTuple):
    """A reference and its time derivatives at one instant.

    Attributes
    ----------
    position : (order + 1, 3)
        ``x*, x*', x*'', ...``: row ``k`` is the ``k``-th derivative (m/s^k); with ``order = 4``
        the rows are position, velocity, acceleration, jerk and snap.
    heading : (order + 1,)
        ``psi*, psi*', psi*'', ...`` (rad/s^k).
    """

    position: jnp.ndarray
    heading: jnp.ndarray


def time_derivatives(fn: Callable[[Scalar], Array], t: ScalarLike, order: int) -> tuple[Array, ...]:
    r"""``(f(t), f'(t), ..., f^{(order)}(t))`` by nested forward-mode AD (``jax.jvp``).

    With ``F_k(t) = (f, f', ..., f^{(k)})``, one JVP along the unit time tangent gives
    ``(F_k, F_k')``, whose last tangent is ``f^{(k+1)}``:
    ``F_{k+1}(t) = (F_k(t), d/dt f^{(k)}(t))``. Exact for any ``f`` JAX can differentiate
    (``jnp.searchsorted`` and ``jnp.where`` included: they select, their selection is not
    differentiated).

    Parameters
    ----------
    fn : callable ``t -> array``
        A function of a scalar time.
    t : scalar
        The time (s).
    order : int
        The highest derivative, ``>= 0``.
    """
    if not (isinstance(order, int) and order >= 0):
        raise ValueError(f"order must be an integer >= 0 (the highest time derivative), got {order!r}.")

    def lift(g: Callable[..., tuple[Array, ...]]) -> Callable[..., tuple[Array, ...]]:
        def next_order(s: Scalar) -> tuple[Array, ...]:
            values, rates = jax.jvp(g, (s,), (jnp.ones_like(s),))
            return (*values, rates[-1])

        return next_order

    def g(s: Scalar) -> tuple[Array, ...]:
        return (fn(s),)

    for _ in range(order):
        g = lift(g)
    return g(jnp.asarray(t, dtype=jnp.result_type(float)))


def hold(t: ScalarLike, start: ScalarLike, end: ScalarLike) -> Scalar:
    """``t`` held in ``[start, end]`` by selection (``jnp.where``), so that its time derivative is
    exactly 1 inside (ends included) and 0 outside; ``jnp.clip`` would give 1/2 at the ends."""
    return jnp.where(t < start, start, jnp.where(t > end, end, t))


class AbstractReference(eqx.Module):
    """Interface of a reference ``(x*(t), psi*(t))``.

    Subclasses implement :meth:`position` and :meth:`heading` in JAX (traceable, differentiable
    in ``t`` at least four times) and, when they have a characteristic time span, :meth:`span`.
    Derivatives are never written by hand: :meth:`jet` differentiates the two functions.

    ``continuity`` is the order up to which the derivatives are continuous in time (``C^k``): 4
    by default (the library's analytic curves are smooth; its piecewise ones are built to be
    ``C^4``). A reference made of pieces that join with fewer continuous derivatives declares
    its ``k``; a tracking controller needs ``C^4`` (:func:`require_continuity`).
    """

    continuity: ClassVar[int] = 4

    @abc.abstractmethod
    def position(self, t: ScalarLike) -> Vector3:
        """``x*(t)``, shape (3,), metres, inertial frame (e3 down)."""

    @abc.abstractmethod
    def heading(self, t: ScalarLike) -> Scalar:
        """``psi*(t)``, scalar: the yaw about e3 (rad)."""

    def span(self) -> tuple[float, float]:
        """The time interval that shows the whole reference (s): one period of a periodic curve,
        the transition of a finite manoeuvre. Checks (a velocity-aligned heading, the thrust
        authority) sample it; a reference that is the same at all times returns ``(0, 0)``."""
        return 0.0, 0.0

    def jet(self, t: ScalarLike, order: int = 4) -> ReferenceJet:
        """Position and heading with their first ``order`` time derivatives at ``t``, by AD.

        Parameters
        ----------
        t : scalar
            Time (s). For many times use ``jax.vmap(reference.jet)(ts)``.
        order : int
            Highest derivative; 4 (snap) by default.

        Returns
        -------
        ReferenceJet
            ``position`` of shape ``(order + 1, 3)``, ``heading`` of shape ``(order + 1,)``.
        """
        position = jnp.stack(time_derivatives(self.position, t, order))
        heading = jnp.stack(time_derivatives(self.heading, t, order))
        return ReferenceJet(position, heading)

    def velocity(self, t: ScalarLike) -> Vector3:
        """``x*'(t)`` (m/s), by AD."""
        return time_derivatives(self.position, t, 1)[1]


FEEDFORWARD_CONTINUITY = 4
"""The continuity the eq. (6) feedforward needs of a reference: ``wr`` uses its jerk, ``wr'`` its snap."""


def require_continuity(
    owner: str, reference: AbstractReference, *, allow: bool = False, can_allow: bool = True
) -> None:
    """Refuse, in one line, a reference with fewer than four continuous derivatives.

    The feedforward of a tracking composition is the reference's acceleration (the law), its
    jerk (in ``wr``) and its snap (in ``wr'``); with a ``C^2`` reference the last two jump at
    its joins and the attitude error of eq. (8) is kicked there. ``allow=True`` accepts it
    (flying a recorded set-point stream as the firmware flew it); ``can_allow`` says whether the
    owner takes ``check_smoothness=False``, which the message then offers.
    """
    k = int(getattr(reference, "continuity", FEEDFORWARD_CONTINUITY))
    if k < FEEDFORWARD_CONTINUITY and not allow:
        raise ValueError(
            f"{owner}: the reference {type(reference).__name__} is C{k} (continuous derivatives up to "
            f"order {k}); the eq. (6) feedforward needs C{FEEDFORWARD_CONTINUITY} (wr uses the jerk, wr' the "
            "snap): fit a MinimumSnap through its points"
            + (", or pass check_smoothness=False to fly it with jumps in wr and wr'." if can_allow else ".")
        )

r"""Caps on the saturation levels of eq. (9): hard bounds on the peak thrust and on the tilt of ``Td``.

The nested-saturation law (9) is ``Td = -m (g e3 + sigma(s))`` with ``sigma = M tanh(./M)``
componentwise, so ``|sigma_i| < M_i`` for *every* state. With ``M = (M_h, M_h, M_3)``,
``M_3 < g``:

* the thrust ``u = |Td|`` is below ``m sqrt(2 M_h^2 + (g + M_3)^2)`` (the corner of the box);
* the tilt of ``Td`` from the vertical (the tilt the attitude loop is asked to fly) has
  ``tan < sqrt(2) M_h / (g - M_3)`` (the largest horizontal part over the smallest vertical one).

Both bounds depend on the saturation levels only, not on the other gains nor on the state. So a
peak-thrust limit ``T`` and a tilt limit ``phi`` hold on every run, every sample, every step and
every simulation rate once the levels lie in

.. math::
    M_3 < \min(g, T/m - g), \qquad
    M_h < h(M_3) = \min\Big(\sqrt{((T/m)^2 - (g + M_3)^2)/2},\; \tan\phi\,(g - M_3)/\sqrt 2\Big).

:class:`~vtolpc.tuning.parametrisation.NestedSaturationGains` maps two unconstrained numbers
onto exactly that set (each level a sigmoid
of its parameter times its upper end, ``M_h``'s end a function of ``M_3``), so a gradient step
cannot leave it: the limit is a constraint of the parametrisation, not a penalty that an
optimiser may trade against the objective, and it needs no sample to hold (a penalty on the
peak over training samples says nothing of the samples it has not seen).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp

from vtolpc.validation import SpecError

__all__ = ["LevelCaps", "thrust_bound", "tilt_bound_deg", "check_thrust_cap"]


def thrust_bound(M_h, M_3, mass, gravity):
    """``m sqrt(2 M_h^2 + (g + M_3)^2)`` (N): no state of eq. (9) reaches this thrust."""
    return mass * jnp.sqrt(2.0 * M_h**2 + (gravity + M_3) ** 2)


def tilt_bound_deg(M_h, M_3, gravity):
    """``arctan(sqrt(2) M_h / (g - M_3))`` in degrees: no state of eq. (9) tilts ``Td`` this far."""
    return jnp.degrees(jnp.arctan2(math.sqrt(2.0) * M_h, gravity - M_3))


def check_thrust_cap(max_thrust: float, mass: float, gravity: float, name: str = "max_thrust") -> None:
    """``ValueError`` (a :class:`~vtolpc.SpecError` whose ``field`` is ``name``) when ``max_thrust``
    is not above the hover thrust ``m g``: eq. (9) must hold hover (``Td = -m g e3`` at the set
    point), so no gains meet such a limit."""
    if not max_thrust > mass * gravity:
        raise SpecError(
            f"{name} = {max_thrust:g} N cannot be met by any gains: eq. (9) needs more than the hover thrust "
            f"m g = {mass * gravity:g} N; raise {name}.",
            name,
        )


class LevelCaps(eqx.Module):
    """A peak-thrust limit ``max_thrust`` (N, with the nominal ``mass``) and a tilt limit ``max_tilt_deg``
    of ``Td`` (in ``(0, 90)``), either ``None`` for none. :meth:`top3` and :meth:`top_h` are the
    upper ends of the set of the module docstring, which
    :class:`~vtolpc.tuning.parametrisation.NestedSaturationGains` maps its parameters onto."""

    mass: float = eqx.field(static=True)
    gravity: float = eqx.field(static=True)
    max_thrust: float | None = eqx.field(static=True, default=None)
    max_tilt_deg: float | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.max_thrust is not None:
            check_thrust_cap(self.max_thrust, self.mass, self.gravity)
        if self.max_tilt_deg is not None and not 0.0 < self.max_tilt_deg < 90.0:
            raise ValueError(f"the tilt cap of Td must be in (0, 90) degrees, got {self.max_tilt_deg!r}.")

    @property
    def active(self) -> bool:
        return self.max_thrust is not None or self.max_tilt_deg is not None

    def top3(self) -> float:
        """The upper end of ``M_3``: ``g``, or ``T/m - g`` when that is lower."""
        top = self.gravity
        if self.max_thrust is not None:
            top = min(top, self.max_thrust / self.mass - self.gravity)
        return top

    def top_h(self, M_3):
        """``h(M_3)``, the upper end of ``M_h`` given ``M_3`` (positive for ``M_3 < top3``)."""
        top = jnp.full(jnp.shape(M_3), jnp.inf)
        if self.max_thrust is not None:
            a2 = (self.max_thrust / self.mass) ** 2
            top = jnp.minimum(top, jnp.sqrt(jnp.maximum(a2 - (self.gravity + M_3) ** 2, 0.0) * 0.5))
        if self.max_tilt_deg is not None:
            lean = math.tan(math.radians(self.max_tilt_deg)) / math.sqrt(2.0)
            top = jnp.minimum(top, lean * (self.gravity - M_3))
        return top

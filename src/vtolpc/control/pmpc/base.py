"""The point-mass position controller interface, class PMPC (paper Def. 4.1).

A PMPC is a pair ``(phi, Td)``: an integral state ``z in R^p`` with ``z' = phi(x, v, z)`` and a
desired thrust ``T = Td(x, v, z)`` that globally stabilises the point mass
``x' = v, m v' = m g e3 + T`` with bounded thrust whose vertical component always points up
(``sup e3 . Td < 0``). Laws see the position error ``xt = x - x*``.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

import vtolpc.control.pmpc.authority as _authority
from vtolpc.control.pmpc.authority import HoverEquilibrium
from vtolpc.geometry.types import Vector3
from vtolpc.model.vehicle import Vehicle

__all__ = ["AbstractPMPC"]


class AbstractPMPC(eqx.Module):
    """Interface of a point-mass position controller (class PMPC, Def. 4.1).

    Subclasses implement :meth:`thrust`; dynamic laws (``p > 0``) also set ``integral_dim``
    and implement :meth:`integral_rate`. All methods take the *nominal* vehicle of the
    controller, so that the mass a law compensates is the one the composition uses.
    """

    @property
    def integral_dim(self) -> int:
        """Dimension ``p`` of the integral state (0 for a static law)."""
        return 0

    def initial_integral_state(self) -> Float[Array, " p"]:
        """Initial ``z`` (zeros of shape (p,))."""
        return jnp.zeros((self.integral_dim,))

    @abc.abstractmethod
    def thrust(self, xt: Vector3, v: Vector3, z: Float[Array, " p"], vehicle: Vehicle) -> Vector3:
        """Desired thrust vector ``Td(x, v, z)`` (N, inertial frame), shape (3,)."""

    def integral_rate(self, xt: Vector3, v: Vector3, z: Float[Array, " p"], vehicle: Vehicle) -> Float[Array, " p"]:
        """``phi(x, v, z) = z'``, shape (p,)."""
        return jnp.zeros((self.integral_dim,), jnp.result_type(xt))

    def check_vehicle(self, vehicle: Vehicle) -> None:
        """Raise ``ValueError`` if the law cannot be a PMPC for this vehicle (e.g. ``M3 >= g``)."""

    def hover_equilibrium(self, mass_ratio: float, vehicle: Vehicle) -> HoverEquilibrium:
        """The hover equilibrium when the true mass is ``mass_ratio`` times the nominal one.

        Laws that support the hover-authority analysis override this (see
        :mod:`vtolpc.control.pmpc.authority`).
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement the hover-authority analysis.")

    def check_hover_authority(
        self, vehicle: Vehicle, mass_ratio: float | tuple[float, float] = (0.8, 1.25), **kwargs: Any
    ) -> list[HoverEquilibrium]:
        """:func:`vtolpc.check_hover_authority` for this law and nominal ``vehicle``."""
        return _authority.check_hover_authority(self, vehicle, mass_ratio, **kwargs)

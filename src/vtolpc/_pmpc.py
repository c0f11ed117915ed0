"""Point-mass position controllers, class PMPC (paper Def. 4.1).

A PMPC is a pair ``(phi, Td)``: an integral state ``z in R^p`` with ``z' = phi(x, v, z)`` and a
desired thrust ``T = Td(x, v, z)`` that globally stabilises the point mass
``x' = v, m v' = m g e3 + T`` with bounded thrust whose vertical component always points up
(``sup e3 . Td < 0``). Laws see the position error ``xt = x - x*``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._saturation import AbstractSaturation, TanhSaturation
from ._validation import positive_diagonal, positive_scalar
from ._vehicle import E3, Vehicle

__all__ = ["AbstractPMPC", "NestedSaturation"]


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

    def initial_integral_state(self):
        """Initial ``z`` (zeros of shape (p,))."""
        return jnp.zeros((self.integral_dim,))

    @abc.abstractmethod
    def thrust(self, xt, v, z, vehicle: Vehicle):
        """Desired thrust vector ``Td(x, v, z)`` (N, inertial frame), shape (3,)."""

    def integral_rate(self, xt, v, z, vehicle: Vehicle):
        """``phi(x, v, z) = z'``, shape (p,)."""
        return jnp.zeros((self.integral_dim,))

    def check_vehicle(self, vehicle: Vehicle) -> None:
        """Raise ``ValueError`` if the law cannot be a PMPC for this vehicle (e.g. ``M3 >= g``)."""


def _check_vertical_bound(name: str, sat: AbstractSaturation, scale: float, vehicle: Vehicle):
    m3 = float(np.asarray(sat.bound)[2]) * scale
    g = float(vehicle.gravity)
    if not m3 < g:
        raise ValueError(
            f"{name}: the vertical saturation bound M3 = {m3:g} must be < g = {g:g} so that the "
            "thrust always points up (Def. 4.1, sup e3.Td < 0); lower M3."
        )


class NestedSaturation(AbstractPMPC):
    r"""Static nested-saturation position controller, paper eq. (9).

    .. math::
        T_d(x, v) = -m g e_3 - m\,\sigma\big(K_1 v + \lambda\,\sigma((K_2 \tilde x + K_3 v)/\lambda)\big)

    with ``xt = x - x*``, ``m`` the controller's nominal mass.

    Parameters
    ----------
    K1, K2, K3 : float, (3,) or diagonal (3, 3)
        Positive definite diagonal gains. Paper: ``K1 = 2 I``, ``K2 = 0.4 I``, ``K3 = 0.2 I``.
    lam : float
        Inner saturation level ``lambda > 0`` (a scalar; the paper's "2/5 I" is 0.4).
    saturation : AbstractSaturation
        ``sigma``; default ``TanhSaturation(5.0)`` (the paper's ``M_i = 5``). ``M_3 < g`` is
        checked when the law is composed with a vehicle.
    """

    K1: jnp.ndarray
    K2: jnp.ndarray
    K3: jnp.ndarray
    lam: jnp.ndarray
    saturation: AbstractSaturation

    def __init__(self, K1=2.0, K2=0.4, K3=0.2, lam=0.4, saturation=None):
        self.K1 = jnp.asarray(positive_diagonal(K1, "NestedSaturation K1"))
        self.K2 = jnp.asarray(positive_diagonal(K2, "NestedSaturation K2"))
        self.K3 = jnp.asarray(positive_diagonal(K3, "NestedSaturation K3"))
        self.lam = jnp.asarray(positive_scalar(lam, "NestedSaturation lam"))
        sat = TanhSaturation(5.0) if saturation is None else saturation
        if not isinstance(sat, AbstractSaturation):
            raise TypeError(f"NestedSaturation saturation must be an AbstractSaturation, got {type(sat).__name__}.")
        self.saturation = sat

    def thrust(self, xt, v, z, vehicle):
        sig = self.saturation
        inner = self.lam * sig((self.K2 * xt + self.K3 * v) / self.lam)
        return -vehicle.mass * (vehicle.gravity * E3 + sig(self.K1 * v + inner))

    def check_vehicle(self, vehicle):
        _check_vertical_bound("NestedSaturation", self.saturation, 1.0, vehicle)

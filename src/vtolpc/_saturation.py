"""Saturation functions (paper Sec. VI, SPEC section 5).

A saturation ``sigma(s) = (sigma_1(s_1), sigma_2(s_2), sigma_3(s_3))`` is smooth, odd-signed
(``s_i sigma_i(s_i) > 0`` for ``s_i != 0``), has unit slope at zero (``sigma'(0) = I``) and is
bounded, ``|sigma_i| <= M_i``. Class PMPC laws need ``M_3 < g`` so that the thrust always has an
upward component; that is checked when a law is composed with a vehicle.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp

from ._validation import positive_diagonal

__all__ = ["AbstractSaturation", "TanhSaturation"]


class AbstractSaturation(eqx.Module):
    """Interface of a componentwise saturation with bounds ``M`` (shape (3,))."""

    bound: eqx.AbstractVar[jnp.ndarray]

    @abc.abstractmethod
    def __call__(self, s):
        """Apply the saturation componentwise to ``s`` of shape (3,)."""

    def scaled(self, factor) -> "AbstractSaturation":
        """The same shape of saturation with bounds ``factor * M``."""
        return eqx.tree_at(lambda sat: sat.bound, self, self.bound * factor)


class TanhSaturation(AbstractSaturation):
    """``sigma_i(s) = M_i tanh(s / M_i)``, the saturation used in the paper's Sec. VII.

    Parameters
    ----------
    bound : float or (3,)
        The bounds ``M_i > 0``. The paper uses ``M_i = 5``.
    """

    bound: jnp.ndarray

    def __init__(self, bound=5.0):
        self.bound = jnp.asarray(positive_diagonal(bound, "saturation bound M"))

    def __call__(self, s):
        return self.bound * jnp.tanh(s / self.bound)

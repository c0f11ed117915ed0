"""The attitude extraction map interface (paper Def. 4.3).

An extraction map ``Rr(T, x)`` turns a desired thrust vector ``T`` (with ``e3 . T < 0``) into a
reference attitude whose thrust axis points along it: ``|T| Rr e3 = -T`` (a), and which equals the
desired hover attitude at hover: ``Rr(-m g e3, x*) = R*`` (b). The remaining freedom is the
heading law ``b1d(T, x)``.

An extraction map may carry an internal state ``h`` of its own (:attr:`AbstractExtraction.state_dim`
``> 0``, e.g. :class:`~vtolpc.HeadingHoldExtraction`): ``Rr(T, x, h)`` with ``h' = psi(h, R)``. The
composition keeps ``h`` as ``z.feedback["extraction"]`` of its internal state. Its rate may depend on the measured attitude
``R`` but not on ``w``: then ``h''`` contains ``w`` (a state) and not ``w'`` (the torque), so ``Rr''``
is still computable from the state and eq. (8) holds exactly (see :func:`vtolpc.reference_jet`).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from vtolpc.geometry.types import Matrix3, Vector3
from vtolpc.model.target import Target

__all__ = ["AbstractExtraction"]


class AbstractExtraction(eqx.Module):
    """Interface of an attitude extraction map (Def. 4.3).

    Static maps implement :meth:`reference_attitude` only. A map with an internal state ``h`` (shape
    ``(state_dim,)``) also sets :attr:`state_dim` and implements :meth:`initial_state` and
    :meth:`state_rate` (``h' = psi(h, R)``, which must not depend on ``w``); the composition then
    calls ``reference_attitude(T, x, target, h)``.
    """

    @property
    def state_dim(self) -> int:
        """Dimension of the map's internal state (0 for a static map ``Rr(T, x)``)."""
        return 0

    def initial_state(self, target: Target, R: Matrix3 | None = None) -> Float[Array, " h"]:
        """Initial internal state, shape ``(state_dim,)``; ``R`` is the initial (measured) attitude
        when the caller knows it (:func:`vtolpc.simulate` does), else None."""
        return jnp.zeros((self.state_dim,))

    def state_rate(self, state: Float[Array, " h"], R: Matrix3, target: Target) -> Float[Array, " h"]:
        """``h' = psi(h, R)``, shape ``(state_dim,)``: a function of the measured attitude, never of
        ``w``. Called with ``R + s R hat(w)`` (not a rotation) to differentiate along the closed loop."""
        return jnp.zeros((self.state_dim,), jnp.result_type(R))

    @abc.abstractmethod
    def reference_attitude(
        self, thrust: Vector3, x: Vector3, target: Target, state: Float[Array, " h"] | None = None
    ) -> Matrix3:
        """Reference attitude ``Rr(T, x)`` (``Rr(T, x, h)`` for a map with a state), shape (3, 3),
        for ``e3 . T < 0``. Static maps may omit ``state``; it is passed only when ``state_dim > 0``."""

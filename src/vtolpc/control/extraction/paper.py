"""Attitude extraction maps (paper Def. 4.3, eq. 12).

An extraction map ``Rr(T, x)`` turns a desired thrust vector ``T`` (with ``e3 . T < 0``) into a
reference attitude whose thrust axis points along it: ``|T| Rr e3 = -T`` (a), and which equals the
desired hover attitude at hover: ``Rr(-m g e3, x*) = R*`` (b). The remaining freedom is the
heading law ``b1d(T, x)``.

An extraction map may carry an internal state ``h`` of its own (:attr:`AbstractExtraction.state_dim`
``> 0``, e.g. :class:`~vtolpc.HeadingHoldExtraction`): ``Rr(T, x, h)`` with ``h' = psi(h, R)``. The
composition appends ``h`` to its internal state ``z``. Its rate may depend on the measured attitude
``R`` but not on ``w``: then ``h''`` contains ``w`` (a state) and not ``w'`` (the torque), so ``Rr''``
is still computable from the state and eq. (8) holds exactly (see :func:`vtolpc.reference_jet`).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp

from vtolpc.geometry.linalg import columns, cross, normalize
from vtolpc.model.target import Target

__all__ = ["AbstractExtraction", "FixedHeadingExtraction", "extract_attitude"]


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

    def initial_state(self, target: Target, R=None):
        """Initial internal state, shape ``(state_dim,)``; ``R`` is the initial (measured) attitude
        when the caller knows it (:func:`vtolpc.simulate` does), else None."""
        return jnp.zeros((self.state_dim,))

    def state_rate(self, state, R, target: Target):
        """``h' = psi(h, R)``, shape ``(state_dim,)``: a function of the measured attitude, never of
        ``w``. Called with ``R + s R hat(w)`` (not a rotation) to differentiate along the closed loop."""
        return jnp.zeros((self.state_dim,), jnp.result_type(R))

    @abc.abstractmethod
    def reference_attitude(self, thrust, x, target: Target, state=None):
        """Reference attitude ``Rr(T, x)`` (``Rr(T, x, h)`` for a map with a state), shape (3, 3),
        for ``e3 . T < 0``. Static maps may omit ``state``; it is passed only when ``state_dim > 0``."""


def extract_attitude(thrust, heading_normal):
    r"""Paper eq. (12): the attitude with ``b3 = -T/|T|`` and ``b1`` normal to ``heading_normal``.

    .. math::
        b_{3d} = -T/|T|,\quad b_{1d} = \frac{T \times n}{|T \times n|},\quad
        R_r = [\,b_{1d},\ b_{3d}\times b_{1d},\ b_{3d}\,]

    With ``n = R* e2`` (horizontal) the cross product never vanishes while ``e3 . T < 0``.
    """
    b3 = -normalize(thrust)
    b1 = normalize(cross(thrust, heading_normal))
    b2 = cross(b3, b1)
    return columns(b1, b2, b3)


class FixedHeadingExtraction(AbstractExtraction):
    """The paper's extraction map, eq. (12), with heading law ``b1d ∝ T x (R* e2)``.

    At hover (``T = -m g e3``) it gives ``Rr = R*`` for any heading ``R*`` about e3, and
    ``b1d`` is defined for every thrust with an upward component. No parameters.
    """

    def reference_attitude(self, thrust, x, target):
        return extract_attitude(thrust, target.attitude[:, 1])

"""Attitude extraction maps (paper Def. 4.3, eq. 12).

An extraction map ``Rr(T, x)`` turns a desired thrust vector ``T`` (with ``e3 . T < 0``) into a
reference attitude whose thrust axis points along it: ``|T| Rr e3 = -T`` (a), and which equals the
desired hover attitude at hover: ``Rr(-m g e3, x*) = R*`` (b). The remaining freedom is the
heading law ``b1d(T, x)``.
"""

from __future__ import annotations

import abc

import equinox as eqx

from ._linalg import columns, cross, normalize
from ._target import Target

__all__ = ["AbstractExtraction", "FixedHeadingExtraction", "extract_attitude"]


class AbstractExtraction(eqx.Module):
    """Interface of an attitude extraction map (Def. 4.3)."""

    @abc.abstractmethod
    def reference_attitude(self, thrust, x, target: Target):
        """Reference attitude ``Rr(T, x)``, shape (3, 3), for ``e3 . T < 0``."""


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

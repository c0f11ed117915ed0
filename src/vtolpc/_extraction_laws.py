r"""More attitude extraction maps (paper Def. 4.3), interchangeable with eq. (12).

Every map here has the form of eq. (12) with a heading law: ``b3d = -T/|T|`` and
``b1d ∝ T x n(T, x)`` for a horizontal, never-zero "heading normal" ``n``; (a) ``|T| Rr e3 = -T``
then holds by construction and ``b1d`` is defined for every thrust with ``e3 . T < 0``. With
``n = e3 x h`` for a horizontal heading vector ``h``, at hover (``T = -m g e3``)
``b1d = h / |h|``; so (b) ``Rr(-m g e3, x*) = R*`` holds iff ``h(x*) ∝ R* e1``.

Why there is no "always face the target" map. A heading that points at the target from every
position is a continuous map from the (contractible) horizontal plane to the circle with winding
number 1 on every circle around ``x*``: it cannot exist (and it is undefined at ``x*`` itself).
:class:`TargetFacingExtraction` therefore only *turns toward* the target by a bounded amount.

Why there is no "keep the current b1" map. That heading law needs the measured attitude ``R``,
which :meth:`AbstractExtraction.reference_attitude` does not receive, and deliberately so:
``Rr`` would then depend on ``R``, so ``Rr''`` would contain ``w'``, i.e. the torque being
computed (an algebraic loop), and the error system would no longer be eq. (8). It also violates
(b): at hover it returns the current heading, not ``R*``. A heading law of ``x`` only that does
what it is meant for (do not yaw while translating) is :class:`~vtolpc.FixedHeadingExtraction`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._extraction import AbstractExtraction, FixedHeadingExtraction, extract_attitude
from ._linalg import dot
from ._validation import positive_scalar

__all__ = ["TargetFacingExtraction", "EXTRACTION_MAPS", "build_extraction"]



class TargetFacingExtraction(AbstractExtraction):
    r"""Heading that turns toward the target, only near hover thrust, blended smoothly to ``R*``.

    .. math::
        h(T, x) = R^* e_1 + \alpha\,\beta(T)\,\frac{d}{\sqrt{|d|^2 + \ell^2}},\qquad
        d = P(x^* - x),\qquad \beta(T) = \frac{(e_3 \cdot T)^2}{|T|^2},

    ``P`` the projection on the horizontal plane, ``n = e3 x h``, then eq. (12).

    * ``d / sqrt(|d|^2 + l^2)`` is smooth (no ``|d|``), zero at the target and of length
      ``-> 1`` far away: the nose turns from ``R* e1`` toward the target by at most
      ``asin(alpha)`` (64 deg for 0.9; a target abeam: ``atan(alpha)``; straight behind: 0);
    * ``beta = cos^2`` of the desired tilt: ``1`` at hover, ``-> 0`` as the demanded thrust
      becomes horizontal, so the heading only turns while the vehicle is near hover thrust
      (gentle flight), never in aggressive manoeuvres;
    * ``|h| >= 1 - alpha > 0`` (``alpha < 1``), so ``n`` never vanishes: smooth on the whole
      domain ``e3 . T < 0``, every ``x``;
    * (b): at ``x = x*``, ``d = 0`` and ``h = R* e1``.

    Parameters
    ----------
    alpha : float
        Blend strength, ``0 < alpha < 1``. Default 0.9.
    length : float
        Blend length ``l`` (m): the blend factor ``|d| / sqrt(|d|^2 + l^2)`` is 1/2 at ``|d| = l / sqrt 3``.
        Default 1 m.
    """

    alpha: jnp.ndarray
    length: jnp.ndarray

    def __init__(self, alpha=0.9, length=1.0):
        a = positive_scalar(alpha, "TargetFacingExtraction alpha")
        if not a < 1.0:
            raise ValueError(
                f"TargetFacingExtraction alpha must be < 1 so that the heading vector never vanishes "
                f"(|h| >= 1 - alpha), got {float(a):g}."
            )
        self.alpha = jnp.asarray(a)
        self.length = jnp.asarray(positive_scalar(length, "TargetFacingExtraction length"))

    def heading(self, thrust, x, target):
        """The horizontal heading vector ``h(T, x)`` (not normalised)."""
        d = (target.position - x) * jnp.array([1.0, 1.0, 0.0])
        scale = jnp.sqrt(dot(d, d) + self.length * self.length)
        t3 = thrust[..., 2]
        beta = t3 * t3 / dot(thrust, thrust)
        return target.attitude[:, 0] + (self.alpha * beta / scale)[..., None] * d

    def reference_attitude(self, thrust, x, target):
        h = self.heading(thrust, x, target)
        n = jnp.stack([-h[..., 1], h[..., 0], jnp.zeros_like(h[..., 0])], axis=-1)  # e3 x h
        return extract_attitude(thrust, n)


EXTRACTION_MAPS = {
    "fixed-heading": lambda: FixedHeadingExtraction(),
    "target-facing": lambda: TargetFacingExtraction(),
}
"""Name -> factory of an extraction map (Def. 4.3)."""


def build_extraction(name: str) -> AbstractExtraction:
    """The extraction map registered as ``name`` (see :data:`EXTRACTION_MAPS`)."""
    from ._laws import UnknownLaw

    try:
        return EXTRACTION_MAPS[name]()
    except KeyError:
        raise UnknownLaw(f"unknown extraction map {name!r}; known: {', '.join(EXTRACTION_MAPS)}") from None

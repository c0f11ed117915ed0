r"""More attitude extraction maps (paper Def. 4.3), interchangeable with eq. (12).

Every map here has the form of eq. (12) with a heading law: ``b3d = -T/|T|`` and
``b1d ∝ T x n`` for a horizontal, never-zero "heading normal" ``n(T, x)`` (``n(h)`` of the map's
own state ``h`` for :class:`HeadingHoldExtraction`); (a) ``|T| Rr e3 = -T``
then holds by construction and ``b1d`` is defined for every thrust with ``e3 . T < 0``. With
``n = e3 x h`` for a horizontal heading vector ``h``, at hover (``T = -m g e3``)
``b1d = h / |h|``; so (b) ``Rr(-m g e3, x*) = R*`` holds iff ``h(x*) ∝ R* e1``.

Why there is no "always face the target" map. A heading that points at the target from every
position is a continuous map from the (contractible) horizontal plane to the circle with winding
number 1 on every circle around ``x*``: it cannot exist (and it is undefined at ``x*`` itself).
:class:`TargetFacingExtraction` therefore only *turns toward* the target by a bounded amount.

Why "keep the current b1" needs a state. A *static* heading law of the measured attitude,
``Rr(T, x, R)``, would make ``Rr''`` contain ``w'``, i.e. the torque being computed (an algebraic
loop), and the error system would no longer be eq. (8); at hover it would also return the current
heading, not ``R*``, breaking (b). :class:`HeadingHoldExtraction` keeps the current heading without
the algebraic loop: the heading is a filter state ``h`` of the map, driven by the measured ``b1``,
so ``R`` enters ``h'`` and ``Rr`` only through ``h``; ``h''`` then contains ``w`` but not ``w'``,
and ``Rr''`` is computable from the state (eq. 8 holds exactly). (b) holds where ``h ∝ R* e1``;
holding a heading means a continuum of yaw equilibria, so ``R*``'s yaw is not enforced. A heading
law of ``x`` only that does not yaw while translating is :class:`~vtolpc.FixedHeadingExtraction`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.control.extraction.paper import extract_attitude
from vtolpc.geometry.linalg import E3_EXACT, dot
from vtolpc.geometry.types import BatchMatrix3, BatchVector3, Matrix3, Matrix3Like, Vector3, Vector3Like
from vtolpc.model.target import Target
from vtolpc.validation import finite_vector, positive_scalar

__all__ = ["TargetFacingExtraction", "HeadingHoldExtraction"]


def _horizontal(a: BatchVector3) -> BatchVector3:
    """``a - (e3 . a) e3``: the projection on the horizontal plane (exact float32 constant, so the
    result keeps the operand's dtype)."""
    return a - a[..., 2:3] * E3_EXACT


def _heading_normal(h: BatchVector3) -> BatchVector3:
    """``e3 x h`` for a heading vector ``h``: horizontal, normal to ``h``; ``b1d = h/|h|`` at hover."""
    return jnp.stack([-h[..., 1], h[..., 0], jnp.zeros_like(h[..., 0])], axis=-1)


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

    def __init__(self, alpha: float = 0.9, length: float = 1.0):
        a = positive_scalar(alpha, "TargetFacingExtraction alpha")
        if not a < 1.0:
            raise ValueError(
                f"TargetFacingExtraction alpha must be < 1 so that the heading vector never vanishes "
                f"(|h| >= 1 - alpha), got {float(a):g}."
            )
        self.alpha = jnp.asarray(a)
        self.length = jnp.asarray(positive_scalar(length, "TargetFacingExtraction length"))

    def heading(self, thrust: Vector3, x: Vector3, target: Target) -> Vector3:
        """The horizontal heading vector ``h(T, x)`` (not normalised)."""
        d = _horizontal(target.position - x)
        scale = jnp.sqrt(dot(d, d) + self.length * self.length)
        t3 = thrust[..., 2]
        beta = t3 * t3 / dot(thrust, thrust)
        return target.attitude[:, 0] + (self.alpha * beta / scale)[..., None] * d

    # a static map omits `state`, which the composition passes only when state_dim > 0 (the base's docstring)
    def reference_attitude(self, thrust: Vector3, x: Vector3, target: Target) -> Matrix3:  # type: ignore[override]
        return extract_attitude(thrust, _heading_normal(self.heading(thrust, x, target)))


class HeadingHoldExtraction(AbstractExtraction):
    r"""Keep the heading the vehicle has: eq. (12) with ``b1d`` from a filtered heading state ``h``.

    .. math::
        \dot h = k_h\,P_h(b_{1h}),\qquad b_{1h} = R e_1 - (e_3\cdot R e_1)\,e_3,\qquad
        P_h(y) = y - \frac{y\cdot h}{|h|^2}\,h,

    and ``Rr(T, x, h)`` is eq. (12) with heading normal ``n = e3 x h``, i.e. ``b1d`` is ``h/|h|``
    projected orthogonally to ``T`` (exactly ``h/|h|`` at hover). ``h`` is horizontal (``h3`` is
    ignored); the composition carries it in its internal state ``z`` after the PMPC's.

    * **No algebraic loop, eq. (8) exact.** ``h'`` depends on the measured ``R``, not on ``w``;
      so ``h''`` depends on ``w`` (a state) and not on ``w'`` (the torque). ``Rr'`` and ``Rr''``
      are computable from the state by :func:`vtolpc.reference_jet` (which differentiates ``h'``
      along ``R(s) = R + s R hat(w)``), and the attitude error obeys eq. (8) exactly. A static map
      ``Rr(T, x, R)`` of the measured attitude could not (see the module docstring).
    * ``P_h`` is the tangent projection: ``h . h' = 0``, so ``|h|`` is constant in continuous time
      (forward Euler in the digital mode only increases it, by ``(T_s k_h |P_h|)^2``): ``h`` never
      vanishes, ``n`` never vanishes, and the map is smooth on the whole domain ``e3 . T < 0``
      for every ``x`` and every ``R``. Near ``b1`` vertical ``b_1h -> 0``: the drive vanishes
      smoothly and the heading is simply held.
    * ``h`` turns toward the horizontal projection of the measured ``b1`` with time constant
      ``1 / k_h`` (angular rate ``k_h |b_1h| sin`` of the angle between them, for ``|h| = 1`` as
      initialised). When the attitude
      loop tracks (``Rt = I``) the horizontal part of ``b1`` is parallel to ``h`` and ``h' = 0``:
      the heading is whatever the vehicle has. A yaw disturbance that the attitude loop cannot
      reject at once is not fought back to the old heading forever: ``h`` follows it in ``~1/k_h``.
    * Def. 4.3 (a) ``|T| Rr e3 = -T`` holds by construction, for every ``h``; (b)
      ``Rr(-m g e3, x*, h) = R*`` holds when ``h ∝ R* e1``. The closed loop therefore has a
      **continuum of equilibria in yaw** (every heading ``h``, with ``R = Rr``): the point of a
      heading hold, but the yaw of the target attitude ``R*`` is not enforced. Theorem 4.6 is not
      claimed for this map (its proof uses (b) for one fixed ``R*``); what the tests check is that
      the position converges and the heading is held.
    * Measurement noise on ``R`` makes ``h`` random-walk slowly (low-pass ``k_h``).

    Parameters
    ----------
    k_h : float
        Heading-follow rate (1/s), ``> 0``; time constant ``1/k_h``. Default 1.
    initial_heading : (3,), optional
        ``h(0)`` (its horizontal part, normalised; it must not be vertical). Default: the heading
        the vehicle starts with, the horizontal projection of the initial ``R e1``, when the
        caller knows the initial attitude (:func:`vtolpc.simulate` does, through
        :meth:`~vtolpc.AbstractController.initial_state` of that state); ``R* e1`` otherwise (e.g.
        ``initial_state()`` without a state, or ``b1`` within 0.06 deg of
        vertical). This improves on ``h(0) = R* e1``: with it the attitude loop, much faster than
        ``1/k_h``, would first turn the vehicle to ``R*`` and the map would act like eq. (12).
    """

    k_h: jnp.ndarray
    initial_heading: jnp.ndarray | None

    def __init__(self, k_h: float = 1.0, initial_heading: Vector3Like | None = None):
        self.k_h = jnp.asarray(positive_scalar(k_h, "HeadingHoldExtraction k_h"))
        if initial_heading is None:
            self.initial_heading = None
        else:
            h = finite_vector(initial_heading, "HeadingHoldExtraction initial_heading")
            n = float(np.hypot(h[0], h[1]))
            if not n > 1e-9 * max(1.0, float(np.abs(h).max())):
                raise ValueError(
                    "HeadingHoldExtraction initial_heading must have a horizontal part (a heading); "
                    f"got {h.tolist()}, which is vertical or zero."
                )
            self.initial_heading = jnp.asarray(np.array([h[0], h[1], 0.0]) / n)

    @property
    def state_dim(self) -> int:
        return 3

    def initial_state(self, target: Target, R: Matrix3Like | None = None) -> Vector3:
        h_star = _horizontal(target.attitude[:, 0])  # R* is a pure heading: horizontal, unit
        if self.initial_heading is not None:
            return self.initial_heading
        if R is None:
            return h_star
        b1h = _horizontal(jnp.asarray(R)[..., :, 0])
        n2 = dot(b1h, b1h)
        ok = n2 > 1e-6
        return jnp.where(ok, b1h * jax.lax.rsqrt(jnp.where(ok, n2, 1.0)), h_star)

    def state_rate(self, state: Vector3, R: BatchMatrix3, target: Target) -> BatchVector3:
        h = _horizontal(state)
        b1h = _horizontal(R[..., :, 0])
        return self.k_h * (b1h - (dot(b1h, h) / dot(h, h))[..., None] * h)

    def reference_attitude(self, thrust: Vector3, x: Vector3, target: Target, state: Vector3 | None = None) -> Matrix3:
        h = self.initial_state(target) if state is None else state
        return extract_attitude(thrust, _heading_normal(h))

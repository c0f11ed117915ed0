r"""A central synergistic family of potentials on SO(3) with hysteresis switching.

Mayhew & Teel ("Synergistic potential functions for hybrid control of rigid-body attitude",
ACC 2011) and Berkane, Abdessameud & Tayebi ("Construction of synergistic potential functions on
SO(3) with application to velocity-free hybrid attitude stabilization", IEEE TAC 62(1), 2017)
build a family ``{U_q}`` of potentials, all with their one minimum at ``I`` ("central"), by
*angular warping* of a modified trace function:

.. math::
    U_0(R) = \operatorname{tr}(A(I - R)), \qquad
    U_q(R) = \operatorname{tr}\big(A(I - R D_q(R))\big), \qquad
    D_q(R) = \exp\big(k\,s(U_0(R))\,\hat u_q\big),

with ``A = diag(a)`` (distinct positive weights), a warping gain ``k > 0``, unit directions
``u_q`` and a warping level ``s``. Berkane et al. take ``s(U) = U``; here ``s`` is flat up to a
level ``U_f`` and then rises to slope 1 along a ramp of width ``w`` whose slope is the smoothstep
``s' = 3x^2 - 2x^3``, ``x = (U - U_f)/w`` (``C^2``, so the torque is ``C^1`` and the integrator
keeps its order; ``0 <= s' <= 1``, ``s(U) <= U``; ``U_f = w = 0`` is their family):

.. math::
    s(U) = 0 \ (U \le U_f), \qquad w\,(x^3 - x^4/2) \ (U_f < U < U_f + w), \qquad
    U - U_f - \frac w2 \ (U \ge U_f + w).

So ``U_q = U_0`` wherever ``U_0 <= U_f`` (within about 50 degrees of ``I`` for the default
``U_f = 0.8``): every ``U_q`` vanishes only at ``I``, and near ``I`` the law *is* the paper's
eq. (13) with the same ``a``. Why: with Berkane's ``s(U) = U`` the warping is of third order at
``I``, and averaged over a symmetric attitude noise its gradient does not vanish there. Under
``paper-case1-disturbed``'s noise (0.5 rad per angle) ``k_R E[grad U_q]`` at the target is about
27 N m per axis for every ``q``, against 0.3 N m for ``U_0``: a steady tilt that eq. (9) answers
with a 2.8 m position offset. With ``U_f = 0.8`` that noise alone (``U_0 <= 0.77``) never reaches
the warping.

Critical points. With ``Gamma_q(R) = R D_q(R)``, a body variation ``w`` moves ``Gamma_q`` by
``D_q^T (I + k s' u_q g_0^T) w`` (``g_0`` the gradient of ``U_0``), invertible when
``1 + k s' u_q . g_0 != 0``; ``|g_0| <= tr A`` and ``s' <= 1`` give the sufficient condition
``k tr A < 1``. Then
``Gamma_q`` is a local diffeomorphism and the critical points of ``U_q = U_0 o Gamma_q`` are the
preimages of those of ``U_0``: ``I`` and ``R_{q,i} = R_i exp(-theta_{q,i} hat u_q)``, where ``R_i``
is the rotation by pi about ``e_i`` and ``theta_{q,i} = k s(U_0(R_{q,i}))`` is the unique fixed
point of a contraction; there ``U_q = U_0(R_i) = 2 (tr A - a_i)``.

Synergy gap (Mayhew & Teel's definition). With ``mu(R, q) = U_q(R) - min_p U_p(R)``, the family
is synergistic with gap

.. math:: \delta^* = \min_{q,\,i} \mu(R_{q,i}, q) > 0,

i.e. at every critical point of ``U_q`` other than ``I`` another member of the family is lower
by at least ``delta*``. The hysteresis switching with margin ``0 < delta < delta*``:

* flow while ``mu(R, q) < delta`` (``q' = 0``, ``tau_d = -k_R grad U_q(R) - K_w w``);
* jump when ``mu(R, q) >= delta``, to ``q+ = argmin_p U_p(R)`` (the lowest index among ties);
* start at ``q(0) = argmin_p U_p(R(0))`` (any ``q(0)`` is allowed by the theory; this one is in
  the flow set and avoids a slow first flow, see :meth:`SynergisticAttitude.initial_logic_at`).

Along the flow ``V = k_R U_q(R) + w . J w / 2`` has ``V' = -w . K_w w``; a jump lowers ``U`` by
``mu >= delta`` and leaves ``w``; the flow set holds no critical point but ``I``: ``(I, 0)`` is
globally asymptotically stable with finitely many jumps (``V`` is bounded from the start), and
robust to measurement noise smaller than the margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.attitude.paper import distinct_weights
from vtolpc.geometry.linalg import cross, dot, matvec, tmatvec
from vtolpc.geometry.rotations import skew_part_vee
from vtolpc.geometry.types import (
    BatchMatrix3,
    BatchScalar,
    Matrix3,
    Matrix3Like,
    Scalar,
    ScalarLike,
    Vector3,
    Vector3Like,
)
from vtolpc.model.vehicle import Vehicle
from vtolpc.validation import as_float_array, nonnegative_scalar, positive_scalar, spd_matrix

__all__ = ["SynergisticAttitude", "synergy_gap", "warped_critical_points"]

# the vertices of a regular tetrahedron: the four warping axes of the default family
_DEFAULT_DIRECTIONS = ((1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))


def _trace_potential(a: Vector3, R: BatchMatrix3) -> BatchScalar:
    """``U_0(R) = tr(A (I - R))``."""
    return a[0] * (1.0 - R[..., 0, 0]) + a[1] * (1.0 - R[..., 1, 1]) + a[2] * (1.0 - R[..., 2, 2])


def _level(U: BatchScalar, flat: ScalarLike, ramp: ScalarLike) -> BatchScalar:
    """The warping level ``s(U)`` (module docstring); ``ramp = 0`` (only with ``flat = 0``) is
    ``s(U) = U`` on ``U >= 0``."""
    over = jnp.maximum(U - flat, 0.0)
    x = jnp.minimum(over / jnp.maximum(ramp, 1e-12), 1.0)
    return jnp.where(over < ramp, ramp * x**3 * (1.0 - 0.5 * x), over - 0.5 * ramp)


def _level_slope(U: BatchScalar, flat: ScalarLike, ramp: ScalarLike) -> BatchScalar:
    """``s'(U) = 3x^2 - 2x^3`` on the ramp, in ``[0, 1]``."""
    over = jnp.maximum(U - flat, 0.0)
    x = jnp.minimum(over / jnp.maximum(ramp, 1e-12), 1.0)
    return jnp.where(over < ramp, x * x * (3.0 - 2.0 * x), 1.0)


def _np_level(U: float, flat: float, ramp: float) -> float:
    over = max(U - flat, 0.0)
    if over >= ramp:
        return over - 0.5 * ramp
    x = over / ramp
    return ramp * x**3 * (1.0 - 0.5 * x)


def _np_rotation(theta: float, u: Float[np.ndarray, " 3"]) -> Float[np.ndarray, "3 3"]:
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * K @ K


def _np_potential(
    a: Float[np.ndarray, " 3"],
    k: float,
    u: Float[np.ndarray, " 3"],
    R: Float[np.ndarray, "3 3"],
    flat: float,
    ramp: float,
) -> float:
    u0 = float(np.sum(a * (1.0 - np.diag(R))))
    return float(np.sum(a * (1.0 - np.diag(R @ _np_rotation(k * _np_level(u0, flat, ramp), u)))))


def warped_critical_points(
    a: Vector3Like, k: float, u: Vector3Like, flat: float = 0.0, ramp: float = 0.0, iterations: int = 200
) -> np.ndarray:
    """The critical points ``R_{q,i} = R_i exp(-theta hat u)``, ``i = 1, 2, 3``, of the warped
    potential ``U_q`` other than ``I`` (module docstring), shape (3, 3, 3); ``theta`` by the
    fixed-point iteration ``theta <- k s(U_0(R_i exp(-theta hat u)))`` (a contraction for
    ``k tr A < 1``); ``flat, ramp`` are ``U_f, w`` of the level ``s``."""
    a, u = np.asarray(a, float), np.asarray(u, float)
    out = []
    for i in range(3):
        Ri = _np_rotation(np.pi, np.eye(3)[i])
        theta = 0.0
        for _ in range(iterations):
            theta = k * _np_level(float(np.sum(a * (1.0 - np.diag(Ri @ _np_rotation(-theta, u))))), flat, ramp)
        out.append(Ri @ _np_rotation(-theta, u))
    return np.stack(out)


def synergy_gap(
    a: Vector3Like,
    k: float,
    directions: Sequence[Vector3Like] | Float[ArrayLike, "N 3"],
    flat: float = 0.0,
    ramp: float = 0.0,
) -> float:
    """The synergy gap ``delta* = min_{q,i} (U_q - min_p U_p)(R_{q,i})`` of the family (module
    docstring; ``flat, ramp`` are ``U_f, w``); ``<= 0`` when the family is not synergistic."""
    a = np.asarray(a, float)
    dirs = [np.asarray(u, float) / np.linalg.norm(u) for u in directions]
    gap = np.inf
    for q, u in enumerate(dirs):
        for R in warped_critical_points(a, k, u, flat, ramp):
            values = [_np_potential(a, k, v, R, flat, ramp) for v in dirs]
            gap = min(gap, values[q] - min(values))
    return float(gap)


class _Warping(NamedTuple):
    """What every ``U_q`` and its gradient at ``R`` share: ``M = A R``, ``tr M``, ``g_0(R) = 2
    vee(skew M)`` and the warp angle's ``sin`` and ``1 - cos``."""

    U0: jnp.ndarray
    M: jnp.ndarray
    trace: jnp.ndarray
    g0: jnp.ndarray
    sin: jnp.ndarray
    vers: jnp.ndarray


def _warping(a: Vector3, k: ScalarLike, flat: ScalarLike, ramp: ScalarLike, R: Matrix3) -> _Warping:
    """:class:`_Warping` at ``R`` for the weights ``a``, the warping gain ``k`` and the level's
    ``flat, ramp`` (the warp angle ``theta = k s(U_0(R))``)."""
    U0 = _trace_potential(a, R)
    theta = k * _level(U0, flat, ramp)
    M = a[:, None] * R
    trace = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    return _Warping(U0, M, trace, 2.0 * skew_part_vee(M), jnp.sin(theta), 1.0 - jnp.cos(theta))


def _quadratic_weights(u: Float[Array, "*batch 3"]) -> Float[Array, "*batch 6"]:
    """The weights of ``u . M u`` on the entries of ``M`` that it reads: ``u_i^2`` on ``M_ii``
    and ``u_i u_j`` on ``M_ij + M_ji`` (``i < j``), shape (..., 6) for directions (..., 3)."""
    return jnp.stack([u[..., i] * u[..., j] for i, j in _QUADRATIC_ENTRIES], axis=-1)


_QUADRATIC_ENTRIES = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _quadratic(w: _Warping, weights: Float[Array, " 6"]) -> Scalar:
    """``u . M u`` from the :func:`_quadratic_weights` of ``u``: six products, where ``M u`` and
    the dot product take twelve (the symmetric sums are shared by every direction)."""
    M = w.M
    entries = (M[0, 0], M[1, 1], M[2, 2], M[0, 1] + M[1, 0], M[0, 2] + M[2, 0], M[1, 2] + M[2, 1])
    return sum(c * e for c, e in zip(weights, entries))


def _warped_potential(w: _Warping, u: Vector3, weights: Float[Array, " 6"]) -> Scalar:
    """``U_q = tr(A (I - R D_q))`` in closed form, ``D_q = I + sin(theta) K + (1 - cos(theta)) K^2``
    with ``K = hat u`` and ``K^2 = u u^T - I`` (``|u| = 1``): ``tr(M K) = -u . g_0`` and ``tr(M K^2)
    = u . M u - tr M`` give ``U_q = U_0 + sin(theta) u . g_0 - (1 - cos(theta)) (u . M u - tr M)``
    (no 3x3 product: the loop evaluates all ``U_q`` at every sample); ``weights`` are ``u``'s
    :func:`_quadratic_weights`."""
    return w.U0 + w.sin * dot(u, w.g0) - w.vers * (_quadratic(w, weights) - w.trace)


def _warped_trace_gradient(w: _Warping, u: Vector3) -> Vector3:
    """``g_0(R D_q) = 2 vee(skew(M D_q))`` in closed form: with ``M D_q = (1 - c) M + s M K + c (M u)
    u^T`` (``s, c`` the sine and versine), ``2 vee(skew(M K)) = (tr M I - M^T) u`` and ``2 vee(skew(a
    u^T)) = u x a``."""
    Mu = matvec(w.M, u)
    MTu = tmatvec(w.M, u)
    return (1.0 - w.vers) * w.g0 + w.sin * (w.trace * u - MTu) + w.vers * cross(u, Mu)


def _rotate(w: _Warping, u: Vector3, g: Vector3, ug: Scalar) -> Vector3:
    """``D_q g = (1 - c) g + s u x g + c (u . g) u`` (Rodrigues' formula applied to a vector, with
    ``u x (u x g) = (u . g) u - g``), ``ug = u . g``."""
    return (1.0 - w.vers) * g + w.sin * cross(u, g) + (w.vers * ug) * u


def _select(q: Scalar, items: Sequence[Array]) -> Array:
    """``items[q]`` for the (float) index ``q``, by nested selection (no gather, no products)."""
    out = items[0]
    for j in range(1, len(items)):
        out = jnp.where(q == j, items[j], out)
    return out


class SynergisticAttitude(AbstractHybridAC):
    r"""Hysteresis switching among the central synergistic potentials ``U_q`` (module docstring).

    .. math::
        \tau_d(R, \omega, q) = -k_R \nabla U_q(R) - K_\omega \omega, \qquad
        \nabla U_q(R) = D_q\, g_0(R D_q) + k\,s'(U_0(R))\,(u_q \cdot g_0(R D_q))\, g_0(R)

    (``g_0(R) = 2 vee(skew(A R))``, the gradient of ``U_0``; chain rule through ``Gamma_q``), and
    ``q`` jumps to ``argmin_p U_p(R)`` when ``U_q(R) - min_p U_p(R) >= delta``.

    Conditions (checked here): ``k_R > 0``, ``K_w`` symmetric positive definite, ``a`` distinct
    and positive, ``k > 0`` with ``k tr A < 1`` (the warping is a local diffeomorphism, so the
    critical points are those computed by :func:`warped_critical_points`), at least two
    directions, ``flat, ramp >= 0`` (``ramp > 0`` if ``flat > 0``), a synergy gap ``delta* > 0``
    (:func:`synergy_gap`) and ``0 < delta < delta*``.

    Parameters
    ----------
    k_R : float
        Potential gain (``> 0``). Default 200 (the paper's ``K_R``).
    K_w : float, (3,) or (3, 3)
        Angular-velocity gain, symmetric positive definite. Default ``8 I``.
    a : (3,)
        Weights of ``A = diag(a)``. Default ``(0.9, 1, 1.1)`` (the paper's, so the linearisation
        at ``I`` is that of eq. (13)).
    k : float
        Warping gain. Default 0.3 (``k tr A = 0.9``).
    directions : sequence of 3-vectors
        The warping axes ``u_q`` (normalised here). Default the four vertices of a regular
        tetrahedron, ``(1, 1, 1)/sqrt(3)`` and its images under the rotations by pi about the
        axes: synergy gap 0.97 with the default ``a``, ``k``, ``flat`` and ``ramp`` (1.70 with
        Berkane's ``flat = ramp = 0``; axes along ``e_i`` give none).
    flat, ramp : float
        ``U_f >= 0`` and ``w >= 0`` of the warping level ``s`` (module docstring; ``w > 0`` when
        ``U_f > 0``, so that the torque is continuous). Default 0.8 and 0.4: ``U_q = U_0`` within
        about 50 degrees of ``I``, beyond any attitude noise of ``paper-case1-disturbed`` at the
        target; ``0, 0`` is Berkane et al.'s family (synergy gap 1.70, biased under that noise).
    delta : float
        Hysteresis margin, ``0 < delta < delta*``. Default 0.5: measurement noise must stay below
        both ``delta`` (or it makes the logic switch back and forth) and ``delta* - delta`` (or a
        critical point can look like a point of the flow set), and 0.5 is near ``delta* / 2``,
        the largest noise both allow. A run starts on the lowest potential
        (:meth:`initial_logic_at`), so the margin matters only after the start.
    """

    k_R: jnp.ndarray
    K_w: jnp.ndarray
    a: jnp.ndarray
    k: jnp.ndarray
    flat: jnp.ndarray
    ramp: jnp.ndarray
    directions: jnp.ndarray
    delta: jnp.ndarray

    def __init__(
        self,
        k_R: float = 200.0,
        K_w: float | Vector3Like | Matrix3Like = 8.0,
        a: Vector3Like = (0.9, 1.0, 1.1),
        k: float = 0.3,
        directions: Sequence[Vector3Like] | Float[ArrayLike, "N 3"] = _DEFAULT_DIRECTIONS,
        delta: float = 0.5,
        flat: float = 0.8,
        ramp: float = 0.4,
    ):
        name = "SynergisticAttitude"
        self.k_R = jnp.asarray(positive_scalar(k_R, f"{name} k_R"))
        self.K_w = jnp.asarray(spd_matrix(K_w, f"{name} K_w"))
        a = distinct_weights(a, f"{name} a")
        k = float(positive_scalar(k, f"{name} k"))
        if k * a.sum() >= 1.0:
            raise ValueError(
                f"{name} k tr(A) = {k * a.sum():.4g} must be < 1 (k = {k:g}, tr A = {a.sum():g}): "
                f"the warping is then a local diffeomorphism; take k < {1.0 / a.sum():.4g}."
            )
        dirs = as_float_array(directions, f"{name} directions")
        if dirs.ndim != 2 or dirs.shape[1] != 3 or dirs.shape[0] < 2:
            raise ValueError(f"{name} directions must be at least two 3-vectors, got shape {dirs.shape}.")
        norms = np.linalg.norm(dirs, axis=1)
        if not np.all(np.isfinite(dirs)) or np.any(norms <= 0):
            raise ValueError(f"{name} directions must be finite and nonzero, got {dirs.tolist()}.")
        dirs = dirs / norms[:, None]
        flat = float(nonnegative_scalar(flat, f"{name} flat"))
        ramp = float(nonnegative_scalar(ramp, f"{name} ramp"))
        if flat > 0 and ramp == 0:
            raise ValueError(
                f"{name} ramp = 0 with flat = {flat:g} > 0 makes the torque jump at U_0 = flat; take ramp > 0 "
                "(e.g. flat / 2) or flat = 0."
            )
        gap = synergy_gap(a, k, dirs, flat, ramp)
        if gap <= 0:
            raise ValueError(
                f"{name}: the family (a = {a.tolist()}, k = {k:g}, flat = {flat:g}, ramp = {ramp:g}, "
                f"directions = {np.round(dirs, 4).tolist()}) has synergy gap {gap:.4g} <= 0 (some critical point "
                "is not undercut by another potential); choose directions off the principal axes of A, or a lower flat."
            )
        delta = float(positive_scalar(delta, f"{name} delta"))
        if delta >= gap:
            raise ValueError(
                f"{name} delta = {delta:g} must be below the synergy gap {gap:.4g} of the family "
                f"(a = {a.tolist()}, k = {k:g}, flat = {flat:g}, ramp = {ramp:g}); take 0 < delta < {gap:.4g}."
            )
        self.a = jnp.asarray(a)
        self.k = jnp.asarray(k)
        self.flat = jnp.asarray(flat)
        self.ramp = jnp.asarray(ramp)
        self.directions = jnp.asarray(dirs)
        self.delta = jnp.asarray(delta)

    @property
    def logic_dim(self) -> int:
        return 1

    @property
    def family_size(self) -> int:
        """Number of potentials ``U_q``."""
        return self.directions.shape[0]

    def gap(self) -> float:
        """The synergy gap ``delta*`` of this family."""
        return synergy_gap(
            np.asarray(self.a), float(self.k), np.asarray(self.directions), float(self.flat), float(self.ramp)
        )

    def initial_logic(self) -> Float[Array, " 1"]:
        return jnp.zeros((1,))

    def _direction(self, q: Scalar) -> Vector3:
        """``u_q`` for the (float) index ``q``, by selection (no gather)."""
        return _select(q, [self.directions[j] for j in range(self.family_size)])

    @property
    def _weights(self) -> Float[Array, "N 6"]:
        """The :func:`_quadratic_weights` of every direction, shape (N, 6)."""
        return _quadratic_weights(self.directions)

    def _warping(self, R: Matrix3) -> _Warping:
        return _warping(self.a, self.k, self.flat, self.ramp, R)

    def warp_angle(self, R: BatchMatrix3) -> BatchScalar:
        """``k s(U_0(R))``, the angle of ``D_q(R)`` (the same for every ``q``)."""
        return self.k * _level(_trace_potential(self.a, R), self.flat, self.ramp)

    def potential(self, R: Matrix3, q: Scalar) -> Scalar:
        """``U_q(R)`` for the index ``q`` (a float, the logic variable)."""
        return _warped_potential(self._warping(R), self._direction(q), _select(q, list(self._weights)))

    def potentials(self, R: Matrix3) -> list[Scalar]:
        """``(U_0(R), ..., U_{N-1}(R))`` of the family, a list of scalars."""
        w = self._warping(R)
        weights = self._weights
        return [_warped_potential(w, self.directions[j], weights[j]) for j in range(self.family_size)]

    def gradient(self, R: Matrix3, q: Scalar) -> Vector3:
        """Body gradient of ``U_q`` at ``R`` (``d/ds U_q(R exp(s hat w)) = gradient . w``)."""
        u = self._direction(q)
        w = self._warping(R)
        g = _warped_trace_gradient(w, u)
        ug = dot(u, g)
        return _rotate(w, u, g, ug) + (self.k * _level_slope(w.U0, self.flat, self.ramp) * ug) * w.g0

    def flow_torque(self, R: Matrix3, w: Vector3, logic: Float[Array, " 1"], vehicle: Vehicle) -> Vector3:
        return -self.k_R * self.gradient(R, logic[0]) - matvec(self.K_w, w)

    def _lowest(self, values: Sequence[Scalar]) -> tuple[Scalar, Scalar]:
        """``(min_p U_p, argmin_p U_p)`` of the potentials ``values`` (the lowest index among ties)."""
        best, index = values[0], jnp.zeros_like(values[0])
        for j in range(1, self.family_size):
            lower = values[j] < best
            best = jnp.where(lower, values[j], best)
            index = jnp.where(lower, float(j), index)
        return best, index

    def initial_logic_at(self, R: Matrix3) -> Float[Array, " 1"]:
        """``q(0) = argmin_p U_p(R(0))``: the run starts on the lowest potential.

        Any ``q(0)`` gives global asymptotic stability, but not the same transient: from a start
        where ``U_q`` is higher than ``min_p U_p`` by less than ``delta`` (no jump) the flow of
        ``U_q`` can be the slow one (near-half-turn starts of ``paper-case1`` settled 3 s later on
        ``U_0`` than on the lowest potential). Starting on the lowest one costs no jump.
        """
        return self._lowest(self.potentials(R))[1][None]

    def switch(self, R: Matrix3, logic: Float[Array, " 1"]) -> tuple[Float[Array, " 1"], Scalar]:
        q = logic[0]
        values = self.potentials(R)
        best, index = self._lowest(values)
        current = _select(q, values)
        jumped = current - best >= self.delta
        return jnp.where(jumped, index, q)[None], jnp.where(jumped, 1.0, 0.0).astype(q.dtype)

    def lyapunov(self, R: Matrix3, w: Vector3, q: Scalar, inertia: Matrix3) -> Scalar:
        """``V = k_R U_q(R) + w . J w / 2`` (``V' = -w . K_w w`` between jumps on the rigid body)."""
        return self.k_R * self.potential(R, q) + 0.5 * dot(w, matvec(inertia, w))

"""The paper's attitude stabiliser, eq. (13) (class AC, Def. 4.2: :mod:`vtolpc.control.attitude.base`)."""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.geometry.linalg import dot, matvec
from vtolpc.geometry.rotations import skew_part_vee
from vtolpc.geometry.types import BatchMatrix3, BatchScalar, BatchVector3, Matrix3, Matrix3Like, Vector3, Vector3Like
from vtolpc.model.vehicle import Vehicle
from vtolpc.validation import check_choice, positive_diagonal, spd_matrix

__all__ = ["ChaturvediAttitude", "distinct_weights"]


def distinct_weights(a: Vector3Like, name: str) -> np.ndarray:
    """The weights ``a_1, a_2, a_3`` of a modified trace function ``tr(A (I - R))``, ``A = diag(a)``:
    positive and distinct (then ``I`` is its only minimum and its other critical points, the
    rotations by pi about ``e_1, e_2, e_3``, are isolated)."""
    a = positive_diagonal(a, name)
    if np.min(np.abs(np.subtract.outer(a, a)) + np.eye(3) * 1e300) <= 1e-12 * np.max(a):
        raise ValueError(
            f"{name} must have three distinct entries (a_i != a_j), got {a.tolist()}; "
            "equal weights make U(R) degenerate and the stabiliser only stable, not asymptotically."
        )
    return a


class ChaturvediAttitude(AbstractAC):
    r"""Attitude stabiliser of Chaturvedi, Sanyal & McClamroch (2011), paper eq. (13).

    Gradient form (default; the erratum of docs/derivations.md):

    .. math::
        \tau_d(R, w) = -K_R \sum_i a_i\,(R^T e_i) \times e_i - K_\omega\,\omega

    which is the exact gradient of ``U(R) = sum_i a_i (1 - e_i . R e_i)`` along
    ``R' = R hat(w)``, so ``V = K_R U + w . J w / 2`` has ``V' = -w . K_w w`` for scalar
    ``K_R``. The printed form of the paper, ``-K_R sum_i a_i e_i x (R e_i) - K_w w``, agrees to
    first order at ``R = I`` and is kept as ``form="printed"``.

    Parameters
    ----------
    K_R, K_w : float, (3,) or (3, 3)
        Symmetric positive definite gains. Paper: ``K_R = 200 I``, ``K_w = 8 I``.
    a : (3,)
        Distinct positive weights ``a_1, a_2, a_3`` (distinct so that ``I`` is the only
        minimum of ``U`` and the other critical points are saddles). Paper: ``(0.9, 1, 1.1)``.
    form : {"gradient", "printed"}
    """

    K_R: jnp.ndarray
    K_w: jnp.ndarray
    a: jnp.ndarray
    form: str = eqx.field(static=True)

    def __init__(
        self,
        K_R: float | Vector3Like | Matrix3Like = 200.0,
        K_w: float | Vector3Like | Matrix3Like = 8.0,
        a: Vector3Like = (0.9, 1.0, 1.1),
        form: Literal["gradient", "printed"] = "gradient",
    ):
        self.K_R = jnp.asarray(spd_matrix(K_R, "ChaturvediAttitude K_R"))
        self.K_w = jnp.asarray(spd_matrix(K_w, "ChaturvediAttitude K_w"))
        a = distinct_weights(a, "ChaturvediAttitude a")
        check_choice("ChaturvediAttitude form", form, ("gradient", "printed"))
        self.a = jnp.asarray(a)
        self.form = form

    def potential(self, R: BatchMatrix3) -> BatchScalar:
        """``U(R) = sum_i a_i (1 - e_i . R e_i)``, zero only at ``R = I``."""
        return jnp.sum(self.a * (1.0 - jnp.diagonal(R, axis1=-2, axis2=-1)), axis=-1)

    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> Vector3:
        # sum_i a_i (R^T e_i) x e_i = vee(A R - R^T A) and sum_i a_i e_i x (R e_i) = vee(R A - A R^T),
        # with A = diag(a), since hat(u x v) = v u^T - u v^T.
        M = self.a[:, None] * R if self.form == "gradient" else R * self.a[None, :]
        s = 2.0 * skew_part_vee(M)
        return -matvec(self.K_R, s) - matvec(self.K_w, w)


def lyapunov(ac: ChaturvediAttitude, R: BatchMatrix3, w: BatchVector3, inertia: Matrix3) -> BatchScalar:
    """``V = U(R) K_R + w . J w / 2`` for a scalar ``K_R`` (the first diagonal entry is used)."""
    return ac.K_R[0, 0] * ac.potential(R) + 0.5 * dot(w, matvec(inertia, w))

"""More attitude stabilisers of class AC (paper Def. 4.2), interchangeable with eq. (13).

Every law here is a smooth ``tau_d(R, w)`` (a function of the rotation matrix, not of a
quaternion sign choice), so it is a valid AC module and plugs into
:class:`~vtolpc.PositionController` with no other change. Registry: :data:`vtolpc.control.registry.ATTITUDE_LAWS`.

Topology (Bhat & Bernstein, Syst. Control Lett. 39, 2000): no continuous feedback on SO(3)
stabilises ``I`` globally, so each smooth law has extra equilibria; for the laws below they are
the 180-degree rotations (Lee / quaternion) or the rotations by pi about the principal axes of
``diag(a)`` (Chaturvedi). They are unstable and their stable manifolds have measure zero
("almost global"), but a start *exactly* on them (e.g. a heading reversal by exactly 180 deg
with no other error) stays there.
"""

from __future__ import annotations

import jax.numpy as jnp

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.geometry.linalg import dot, matvec
from vtolpc.geometry.rotations import skew_part_vee
from vtolpc.geometry.types import BatchMatrix3, BatchScalar, BatchVector3, Matrix3, Matrix3Like, Vector3, Vector3Like
from vtolpc.model.vehicle import Vehicle
from vtolpc.validation import positive_scalar, spd_matrix

__all__ = ["LeeAttitude", "QuaternionAttitude"]


class LeeAttitude(AbstractAC):
    r"""Geometric attitude stabiliser of Lee, Leok & McClamroch, "Geometric tracking control of a
    quadrotor UAV on SE(3)" (IEEE CDC 2010): the attitude part of their moment, for regulation:

    .. math:: e_R = \tfrac12 \operatorname{vee}(R - R^T), \qquad \tau_d = -k_R e_R - K_\omega \omega.

    ``e_R`` is the gradient of ``Psi(R) = tr(I - R)/2 = 1 - cos(theta)`` along ``R' = R hat(w)``
    (``Psi' = w . e_R``), so ``V = k_R Psi + w . J w / 2`` has ``V' = -w . K_w w``.

    Behaviour near 180 deg: ``|e_R| = sin(theta)``, so the restoring torque *vanishes* as the
    error angle approaches pi, and every rotation by exactly pi (a 2-sphere ``RP^2`` of
    rotations, ``Psi = 2``, the maximum) is an equilibrium with ``w = 0``. Those equilibria are
    unstable (``Psi`` is maximal there) and attract only a measure-zero set: almost global
    stability. Starting at ``pi - delta`` the vehicle first leaves slowly: the angle error
    ``delta`` obeys ``J delta'' + k_w delta' = k_R delta`` to first order, so it grows like
    ``exp(lambda t)`` (``lambda`` the positive root of ``J s^2 + k_w s - k_R``) instead of being
    driven at full torque; a start at exactly pi with ``w = 0`` never moves. Lee et al. state
    exponential stability only for ``Psi(R(0)) < 2``.

    Parameters
    ----------
    k_R : float
        Attitude gain (scalar ``> 0``, N m per unit ``e_R``). Default 200 (as the paper's ``K_R``).
    K_w : float, (3,) or (3, 3)
        Angular-velocity gain, symmetric positive definite. Default ``8 I``.
    """

    k_R: jnp.ndarray
    K_w: jnp.ndarray

    def __init__(self, k_R: float = 200.0, K_w: float | Vector3Like | Matrix3Like = 8.0):
        self.k_R = jnp.asarray(positive_scalar(k_R, "LeeAttitude k_R"))
        self.K_w = jnp.asarray(spd_matrix(K_w, "LeeAttitude K_w"))

    @staticmethod
    def attitude_error(R: BatchMatrix3) -> BatchVector3:
        """``e_R = vee(R - R^T)/2`` (``= sin(theta) * axis``)."""
        return skew_part_vee(R)

    def potential(self, R: BatchMatrix3) -> BatchScalar:
        """``Psi(R) = tr(I - R)/2 = 1 - cos(theta)``, in ``[0, 2]``."""
        return 0.5 * (3.0 - (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]))

    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> Vector3:
        return -self.k_R * skew_part_vee(R) - matvec(self.K_w, w)

    def lyapunov(self, R: BatchMatrix3, w: BatchVector3, inertia: Matrix3) -> BatchScalar:
        """``V = k_R Psi(R) + w . J w / 2`` (``V' = -w . K_w w`` on the bare rigid body)."""
        return self.k_R * self.potential(R) + 0.5 * dot(w, matvec(inertia, w))


class QuaternionAttitude(AbstractAC):
    r"""A smooth quaternion stabiliser: ``tau_d = -k_q q_w q_v - K_w w``, with ``q = (q_w, q_v)``
    a unit quaternion (scalar-first) of ``R``.

    Why this form. The classical law of Wen & Kreutz-Delgado (IEEE TAC 36(10), 1991),
    ``tau = -k q_v - K_w w``, is not a function of ``R``: ``q`` and ``-q`` give the same attitude
    but opposite torques. Choosing the hemisphere ``q_w >= 0`` makes it a function of ``R`` but
    *discontinuous* at 180 deg (not class AC); keeping a continuous quaternion along the motion
    instead is a dynamic (memory) law that *unwinds* (may turn up to 360 deg to reach ``-q``).
    The product ``q_w q_v`` is even in ``q``, hence a smooth function of ``R``, and with
    ``q_w = cos(theta/2)``, ``q_v = sin(theta/2) n``:

    .. math:: q_w q_v = \tfrac12 \sin\theta\, n = \tfrac12 \operatorname{vee}\big(\tfrac{R - R^T}{2}\big).

    So it is computed without extracting a quaternion (no branch), and it is the gradient of
    ``k_q (1 - q_w^2) = k_q (1 - cos theta)/2``; i.e. **it is exactly** :class:`LeeAttitude`
    **with** ``k_R = k_q / 2`` (a test checks this). It does not unwind; its price is the extra
    equilibria ``q_w = 0`` (every 180-deg rotation), where the torque vanishes. That is the
    general situation: any smooth quaternion law of ``R`` is even in ``q`` and inherits them.

    Parameters
    ----------
    k_q : float
        Gain (scalar ``> 0``). Default 400 (same stiffness as ``LeeAttitude(k_R=200)``).
    K_w : float, (3,) or (3, 3)
        Angular-velocity gain, symmetric positive definite. Default ``8 I``.
    """

    k_q: jnp.ndarray
    K_w: jnp.ndarray

    def __init__(self, k_q: float = 400.0, K_w: float | Vector3Like | Matrix3Like = 8.0):
        self.k_q = jnp.asarray(positive_scalar(k_q, "QuaternionAttitude k_q"))
        self.K_w = jnp.asarray(spd_matrix(K_w, "QuaternionAttitude K_w"))

    @staticmethod
    def qw_qv(R: BatchMatrix3) -> BatchVector3:
        """``q_w q_v = vee(R - R^T)/4``, sign-free (same for ``q`` and ``-q``)."""
        return 0.5 * skew_part_vee(R)

    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> Vector3:
        return -self.k_q * self.qw_qv(R) - matvec(self.K_w, w)

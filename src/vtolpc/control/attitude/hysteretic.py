r"""The hysteretic quaternion law of Mayhew, Sanfelice & Teel ("Quaternion-based hybrid control
for robust global attitude tracking", IEEE TAC 56(11), 2011), on a rotation-matrix measurement.

With a unit quaternion ``Q = (eta, eps)`` of the attitude, lifted continuously along the motion,
and a logic variable ``h in {-1, 1}``:

.. math::
    \tau_d = -c\,h\,\epsilon - K_\omega \omega \quad\text{(flow while } h\eta \ge -\delta),
    \qquad h^+ = -h \quad\text{(jump when } h\eta < -\delta).

``V = 2c (1 - h eta) + w . J w / 2`` has ``V' = -w . K_w w`` along the flow (``eta' = -eps . w / 2``)
and a jump lowers it by ``-4 c h eta > 4 c delta``: both quaternions ``+-Q`` of the target are
stabilised, globally, with finitely many jumps; the margin ``0 < delta < 1`` makes it robust to
noise (a smooth or memoryless sign choice is not: near ``eta = 0`` noise can hold it, or make it
chatter). Conditions (checked here): ``c > 0``, ``K_w`` symmetric positive definite,
``0 < delta < 1``.

The lift. The loop measures ``R``, not ``Q``, so the law keeps the product ``m = h Q`` as its logic
state (four numbers: the lift and ``h`` together). The quaternion of ``R`` nearest to ``m`` is
``p = P m / |P m|``, with ``P = Q Q^T`` written linearly in ``R`` (no branch, no sign choice):

.. math::
    P = \tfrac14 \begin{pmatrix} 1 + \operatorname{tr} R & \operatorname{vee}(R - R^T)^T \\
        \operatorname{vee}(R - R^T) & R + R^T + (1 - \operatorname{tr} R) I \end{pmatrix};

``p = h Q``, so the torque is ``-c p_eps - K_w w`` and the jump test is ``p_eta < -delta``. At each
evaluation of the jump map the memory follows the motion (``m+ = p``, or ``-p`` at a jump, which is
the one counted). Only at a start with ``m`` orthogonal to ``Q`` (``m = (1, 0, 0, 0)`` at an attitude
error of exactly pi) is ``P m`` zero; the column of ``P`` with the largest diagonal entry (the first
of equal ones) gives ``Q`` there (either sign is a valid lift).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.geometry.linalg import dot, matvec
from vtolpc.geometry.rotations import quaternion_projector
from vtolpc.geometry.types import Matrix3, Matrix3Like, Scalar, Vector3, Vector3Like
from vtolpc.model.vehicle import Vehicle
from vtolpc.validation import positive_scalar, spd_matrix

__all__ = ["HystereticQuaternionAttitude"]

_FALLBACK = 0.25  # |P m| = |Q . m| below which the memory is not used (a start at pi)


class HystereticQuaternionAttitude(AbstractHybridAC):
    r"""``tau_d = -c h eps - K_w w`` with the hysteresis ``h+ = -h`` when ``h eta < -delta``
    (module docstring; the logic state is ``m = h Q``).

    Parameters
    ----------
    c : float
        Quaternion gain (``> 0``). Default 400 (``c eps ~ 200 theta`` near ``I``: the stiffness of
        :class:`~vtolpc.LeeAttitude` with ``k_R = 200``).
    K_w : float, (3,) or (3, 3)
        Angular-velocity gain, symmetric positive definite. Default ``8 I``.
    delta : float
        Hysteresis margin, ``0 < delta < 1``. Default 0.4: the law keeps its direction of turn
        while ``h eta >= -delta``, i.e. up to an error of ``2 pi - 2 arccos(delta)`` (the long way
        round past pi), so a larger margin tolerates more noise at the price of longer turns.
    """

    c: jnp.ndarray
    K_w: jnp.ndarray
    delta: jnp.ndarray

    def __init__(self, c: float = 400.0, K_w: float | Vector3Like | Matrix3Like = 8.0, delta: float = 0.4):
        name = "HystereticQuaternionAttitude"
        self.c = jnp.asarray(positive_scalar(c, f"{name} c"))
        self.K_w = jnp.asarray(spd_matrix(K_w, f"{name} K_w"))
        delta = float(positive_scalar(delta, f"{name} delta"))
        if delta >= 1.0:
            raise ValueError(
                f"{name} delta = {delta:g} must be < 1 (0 < delta < 1: h eta lies in [-1, 1], "
                "so a margin of 1 or more never jumps); take e.g. delta = 0.4."
            )
        self.delta = jnp.asarray(delta)

    @property
    def logic_dim(self) -> int:
        return 4

    def initial_logic(self) -> Float[Array, " 4"]:
        return jnp.array([1.0, 0.0, 0.0, 0.0])  # h = 1 and the quaternion with eta >= 0

    def lift(self, R: Matrix3, m: Float[Array, " 4"]) -> Float[Array, " 4"]:
        """``p = h Q``: the quaternion of ``R`` nearest to the memory ``m``."""
        P = quaternion_projector(R)
        pm = matvec4(P, m)
        col, top = P[:, 0], P[0, 0]  # P e_j for the largest diagonal entry P_jj: Q up to sign
        for j in range(1, 4):
            larger = P[j, j] > top
            col, top = jnp.where(larger, P[:, j], col), jnp.where(larger, P[j, j], top)
        use = dot4(pm, pm) >= _FALLBACK * _FALLBACK
        v = jnp.where(use, pm, col)
        return v / jnp.sqrt(dot4(v, v))

    def flow_torque(self, R: Matrix3, w: Vector3, logic: Float[Array, " 4"], vehicle: Vehicle) -> Vector3:
        p = self.lift(R, logic)
        return -self.c * p[1:] - matvec(self.K_w, w)

    def switch(self, R: Matrix3, logic: Float[Array, " 4"]) -> tuple[Float[Array, " 4"], Scalar]:
        p = self.lift(R, logic)
        jumped = p[0] < -self.delta
        return jnp.where(jumped, -p, p), jnp.where(jumped, 1.0, 0.0).astype(p.dtype)

    def lyapunov(self, R: Matrix3, w: Vector3, logic: Float[Array, " 4"], inertia: Matrix3) -> Scalar:
        """``V = 2 c (1 - h eta) + w . J w / 2`` with ``h eta`` the scalar part of the lift."""
        return 2.0 * self.c * (1.0 - self.lift(R, logic)[0]) + 0.5 * dot(w, matvec(inertia, w))


def matvec4(P: Float[Array, "4 4"], m: Float[Array, " 4"]) -> Float[Array, " 4"]:
    """``P m`` for a 4 x 4 ``P``, as sums of products."""
    return jnp.stack([sum(P[i, j] * m[j] for j in range(4)) for i in range(4)])


def dot4(a: Float[Array, " 4"], b: Float[Array, " 4"]) -> Scalar:
    """``a . b`` of two 4-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]

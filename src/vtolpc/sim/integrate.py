r"""A fourth-order Lie-group Runge-Kutta step on ``R^n x SO(3)`` (Runge-Kutta-Munthe-Kaas).

The attitude is advanced as ``R_{k+1} = R_k cay(theta)`` with the Cayley map

.. math:: \operatorname{cay}(\theta) = (I - \hat\theta/2)^{-1}(I + \hat\theta/2)
    = I + \frac{4}{4 + |\theta|^2}\big(\hat\theta + \hat\theta^2/2\big),

where ``theta`` solves ``theta' = dcay^{-1}_{-theta}(w) = w + theta x w / 2 + (theta . w) theta / 4``
(exact, no series truncation; the sign of the middle term is that of the body-frame kinematics
``R' = R hat(w)``, i.e. right trivialisation) by classical RK4 from ``theta = 0``. Any local coordinate map of the
group gives an RKMK method of the order of the underlying Runge-Kutta scheme (Iserles,
Munthe-Kaas, Norsett & Zanna, Acta Numerica 2000, sec. 5); the Cayley map is chosen over the
exponential because it needs one division and no trigonometric functions, which matters for the
simulator's speed. Every stage attitude is a product of rotations (``cay`` of a vector is exactly
orthogonal up to rounding), so ``R`` stays on SO(3).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Int, PyTree

from vtolpc.geometry.linalg import cross, dot, matmul
from vtolpc.geometry.types import BatchMatrix3, BatchVector3, Matrix3, ScalarLike, Vector3

__all__ = ["rkmk4_step", "cayley"]

# hat(e_i), exact in float32; written out (not computed with jnp) so that importing runs no JAX op
_GENERATORS = np.array(
    [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
    dtype=np.float32,
)


def cayley(theta: BatchVector3) -> BatchMatrix3:
    r"""The Cayley map ``so(3) -> SO(3)``, ``I + 4/(4 + |theta|^2) (hat(theta) + hat(theta)^2 / 2)``.

    Uses ``hat(theta)^2 = theta theta^T - |theta|^2 I``; written with broadcasts only, so XLA fuses it.
    """
    t2 = dot(theta, theta)
    c = 4.0 / (4.0 + t2)
    K = sum(theta[..., i, None, None] * _GENERATORS[i] for i in range(3))
    outer = theta[..., :, None] * theta[..., None, :]
    eye = jnp.eye(3, dtype=jnp.float32)  # exact; promotes to the operand dtype
    return eye + c[..., None, None] * (K + 0.5 * (outer - t2[..., None, None] * eye))


def _dcayinv(theta: BatchVector3, w: BatchVector3) -> BatchVector3:
    return w + 0.5 * cross(theta, w) + 0.25 * dot(theta, w)[..., None] * theta


def _axpy(y: PyTree, h: ScalarLike, k: PyTree) -> PyTree:
    return jax.tree_util.tree_map(lambda a, b: a + h * b, y, k)


_C = (0.0, 0.5, 0.5, 1.0)  # RK4 nodes
_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)  # RK4 weights


Field = Callable[[Matrix3, PyTree], tuple[Vector3, PyTree, PyTree]]
"""A vector field ``(R, y) -> (w, y_dot, aux)`` of :func:`rkmk4_step`."""


def rkmk4_step(
    field: Field, R: Matrix3, y: PyTree, h: ScalarLike, *, stage_loop: bool = True
) -> tuple[Matrix3, PyTree, PyTree]:
    """One RKMK4 step of ``R' = R hat(w(R, y))``, ``y' = f(R, y)``.

    Parameters
    ----------
    field : callable ``(R, y) -> (w, y_dot, aux)``
        Body angular velocity, the derivative of the vector part ``y`` (any pytree) and an
        auxiliary output; ``aux`` of the first stage is returned (the value at the step start).
    R : (3, 3) attitude at the start of the step.
    y : pytree, the Euclidean part of the state.
    h : step size.
    stage_loop : bool
        Run the four stages as a loop (``field`` is traced and compiled once, which cuts
        compile time about fourfold for an expensive ``field``) rather than unrolled.

    Returns
    -------
    R_next, y_next, aux0
    """
    if not stage_loop:
        return _rkmk4_unrolled(field, R, y, h)
    zeros = lambda t: jax.tree_util.tree_map(jnp.zeros_like, t)  # noqa: E731
    w_shape, k_shape, aux_shape = jax.eval_shape(field, R, y)
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    C, B = jnp.asarray(_C, R.dtype), jnp.asarray(_B, R.dtype)

    def stage(
        i: Int[Array, ""], carry: tuple[Vector3, PyTree, Vector3, PyTree, PyTree]
    ) -> tuple[Vector3, PyTree, Vector3, PyTree, PyTree]:
        d_prev, k_prev, acc_d, acc_k, aux_first = carry
        th = (C[i] * h) * d_prev
        w, k, aux = field(matmul(R, cayley(th)), _axpy(y, C[i] * h, k_prev))
        d = _dcayinv(th, w)  # equals w at the first stage (theta = 0)
        acc_d = acc_d + B[i] * d
        acc_k = _axpy(acc_k, B[i], k)
        aux_first = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, b, a), aux_first, aux)
        return d, k, acc_d, acc_k, aux_first

    init = (jnp.zeros(3, R.dtype), zeros(y), jnp.zeros(3, R.dtype), zeros(y), aux0)
    _, _, acc_d, acc_k, aux_first = jax.lax.fori_loop(0, 4, stage, init)
    return matmul(R, cayley(h * acc_d)), _axpy(y, h, acc_k), aux_first


def _rkmk4_unrolled(field: Field, R: Matrix3, y: PyTree, h: ScalarLike) -> tuple[Matrix3, PyTree, PyTree]:
    w1, k1, aux = field(R, y)
    d1 = w1  # dcay^{-1} at theta = 0
    th2 = 0.5 * h * d1
    w2, k2, _ = field(matmul(R, cayley(th2)), _axpy(y, 0.5 * h, k1))
    d2 = _dcayinv(th2, w2)
    th3 = 0.5 * h * d2
    w3, k3, _ = field(matmul(R, cayley(th3)), _axpy(y, 0.5 * h, k2))
    d3 = _dcayinv(th3, w3)
    th4 = h * d3
    w4, k4, _ = field(matmul(R, cayley(th4)), _axpy(y, h, k3))
    d4 = _dcayinv(th4, w4)
    theta = (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    y_next = jax.tree_util.tree_map(
        lambda a, b1, b2, b3, b4: a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4), y, k1, k2, k3, k4
    )
    return matmul(R, cayley(theta)), y_next, aux

"""Elementwise 3-vector and 3x3 kernels.

Inside the simulator's loop these tiny products are written as sums of componentwise products,
with no ``dot_general`` and no ``reduce``: XLA then fuses them with their neighbours into a few
large kernels, which on CPU is what makes a step cost microseconds rather than tens of them
(every unfused op costs a kernel launch). They accept leading batch axes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.geometry.types import BatchMatrix3, BatchScalar, BatchVector3

__all__ = [
    "E3_EXACT",
    "cross",
    "matvec",
    "tmatvec",
    "matmul",
    "tmatmul",
    "dot",
    "norm",
    "inv_norm",
    "normalize",
    "columns",
]

# e3 for traced code: float32 holds it exactly and a float32 constant promotes to the operand's
# dtype, so the same code keeps float64 states float64 and float32 states float32 (NumPy code
# uses the float64 ``vtolpc.E3``: a float32 constant would round its float64 results).
E3_EXACT = np.array([0.0, 0.0, 1.0], np.float32)


def cross(a: BatchVector3, b: BatchVector3) -> BatchVector3:
    """``a x b`` over the last axis."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], axis=-1)


def dot(a: BatchVector3, b: BatchVector3) -> BatchScalar:
    """``a . b`` over the last axis."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a: BatchVector3) -> BatchScalar:
    """Euclidean norm over the last axis."""
    return jnp.sqrt(dot(a, a))


def matvec(A: BatchMatrix3, b: BatchVector3) -> BatchVector3:
    """``A @ b`` for ``A`` (..., 3, 3) and ``b`` (..., 3)."""
    return A[..., :, 0] * b[..., None, 0] + A[..., :, 1] * b[..., None, 1] + A[..., :, 2] * b[..., None, 2]


def tmatvec(A: BatchMatrix3, b: BatchVector3) -> BatchVector3:
    """``A^T @ b``."""
    return A[..., 0, :] * b[..., None, 0] + A[..., 1, :] * b[..., None, 1] + A[..., 2, :] * b[..., None, 2]


def matmul(A: BatchMatrix3, B: BatchMatrix3) -> BatchMatrix3:
    """``A @ B`` for 3x3 matrices: a sum of three outer products (column k of A, row k of B)."""
    return sum(A[..., :, k, None] * B[..., None, k, :] for k in range(3))


def tmatmul(A: BatchMatrix3, B: BatchMatrix3) -> BatchMatrix3:
    """``A^T @ B`` for 3x3 matrices: a sum of outer products of the rows of A and B."""
    return sum(A[..., k, :, None] * B[..., None, k, :] for k in range(3))


@jax.custom_jvp
def inv_norm(a: BatchVector3) -> BatchScalar:
    """``1 / |a|`` over the last axis.

    Its derivative rule, ``d(1/|a|) = -(a . da) / |a|^3``, is written with the primal result
    ``r = 1/|a|`` as ``-r^3 (a . da)``: multiplications only, so nested JVPs (the controller's
    second derivatives) add no divisions or square roots, each of which XLA keeps as a separate
    kernel.
    """
    return jax.lax.rsqrt(dot(a, a))


@inv_norm.defjvp
def _inv_norm_jvp(primals: tuple[BatchVector3], tangents: tuple[BatchVector3]) -> tuple[BatchScalar, BatchScalar]:
    (a,), (da,) = primals, tangents
    r = inv_norm(a)
    return r, -(r * r * r) * dot(a, da)


def normalize(a: BatchVector3) -> BatchVector3:
    """``a / |a|`` over the last axis (see :func:`inv_norm` for the derivative rule)."""
    return a * inv_norm(a)[..., None]


def columns(c1: BatchVector3, c2: BatchVector3, c3: BatchVector3) -> BatchMatrix3:
    """The 3x3 matrix with columns ``c1, c2, c3``, assembled by broadcasting (it fuses better in
    XLA than a stack)."""
    eye = jnp.eye(3, dtype=jnp.float32)  # exact; promotes to the operand dtype
    return c1[..., :, None] * eye[0] + c2[..., :, None] * eye[1] + c3[..., :, None] * eye[2]

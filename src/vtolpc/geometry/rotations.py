"""Rotations: SO(3) maps, conversions and small linear-algebra kernels.

Lie-group maps (``exp``, ``log``, quaternions, roll-pitch-yaw, uniform sampling) are
delegated to :mod:`jaxlie`, whose quaternion convention is scalar-first ``(w, x, y, z)``
like ours. The small matrix helpers (:func:`hat`, :func:`vee`, :func:`mat3`, ...) are written
elementwise so that XLA fuses them inside the simulator's loop; on 3x3 operands a
``dot_general`` costs more in dispatch than in arithmetic.

Conventions: ``hat(w) @ y == cross(w, y)``; ``R`` maps body to inertial coordinates (its
columns are the body axes ``b1, b2, b3``); roll-pitch-yaw is the aerospace ZYX sequence,
``R = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from vtolpc.geometry.types import BatchMatrix3, BatchScalar, BatchVector3, Matrix3, ScalarLike, Vector3

__all__ = [
    "hat",
    "vee",
    "skew_part_vee",
    "exp_so3",
    "log_so3",
    "geodesic_angle",
    "random_rotation",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "quaternion_projector",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "heading_rotation",
    "is_rotation",
    "check_rotation",
    "orthogonality_error",
]


def hat(w: Float[ArrayLike, "*batch 3"]) -> BatchMatrix3:
    """Skew-symmetric matrix of ``w``, so that ``hat(w) @ y = w x y``.

    Parameters
    ----------
    w : array_like, shape (..., 3)

    Returns
    -------
    Array, shape (..., 3, 3)
    """
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    w1, w2, w3 = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack(
        [
            jnp.stack([z, -w3, w2], axis=-1),
            jnp.stack([w3, z, -w1], axis=-1),
            jnp.stack([-w2, w1, z], axis=-1),
        ],
        axis=-2,
    )


def vee(W: Float[ArrayLike, "*batch 3 3"]) -> BatchVector3:
    """Inverse of :func:`hat`: the vector of a skew-symmetric matrix.

    Reads the lower triangle only; use :func:`skew_part_vee` for a matrix that is skew only
    up to rounding.
    """
    W = jnp.asarray(W)
    return jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)


def skew_part_vee(A: Float[ArrayLike, "*batch 3 3"]) -> BatchVector3:
    """``vee((A - A^T) / 2)``: the vector of the skew part of ``A``."""
    A = jnp.asarray(A)
    return 0.5 * jnp.stack(
        [A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]],
        axis=-1,
    )


def exp_so3(phi: Float[ArrayLike, "*batch 3"]) -> BatchMatrix3:
    """Exponential map ``so(3) -> SO(3)``: the rotation by angle ``|phi|`` about ``phi``.

    Parameters
    ----------
    phi : array_like, shape (..., 3)
        Rotation vector (axis times angle, radians).

    Returns
    -------
    Array, shape (..., 3, 3)
    """
    phi = jnp.asarray(phi)
    return _vmap_batch(lambda p: jaxlie.SO3.exp(p).as_matrix(), phi, 1)


def log_so3(R: Float[ArrayLike, "*batch 3 3"]) -> BatchVector3:
    """Logarithm ``SO(3) -> R^3``: the rotation vector with angle in ``[0, pi]``."""
    R = jnp.asarray(R)
    return _vmap_batch(lambda M: jaxlie.SO3.from_matrix(M).log(), R, 2)


def geodesic_angle(R1: Float[ArrayLike, "*batch 3 3"], R2: Float[ArrayLike, "*batch 3 3"] | None = None) -> BatchScalar:
    """Geodesic distance on SO(3): the angle (radians, in ``[0, pi]``) of ``R1^T R2``.

    With one argument, the angle of ``R1`` itself. Computed as
    ``atan2(|vee(skew(R))|, (tr R - 1)/2)``, accurate near both 0 and pi (unlike ``arccos``).
    """
    R = jnp.asarray(R1) if R2 is None else jnp.swapaxes(jnp.asarray(R1), -1, -2) @ jnp.asarray(R2)
    s = jnp.linalg.norm(skew_part_vee(R), axis=-1)
    c = 0.5 * (jnp.trace(R, axis1=-2, axis2=-1) - 1.0)
    return jnp.arctan2(s, c)


def random_rotation(key: PRNGKeyArray, shape: tuple[int, ...] = ()) -> BatchMatrix3:
    """Rotations drawn uniformly (Haar measure) on SO(3).

    Parameters
    ----------
    key : jax.random key
    shape : tuple of int
        Batch shape; the result has shape ``shape + (3, 3)``.
    """
    n = int(np.prod(shape)) if shape else 1
    keys = jax.random.split(key, n)
    mats = jax.vmap(lambda k: jaxlie.SO3.sample_uniform(k).as_matrix())(keys)
    return mats.reshape(tuple(shape) + (3, 3))


def _array_namespace(a: ArrayLike) -> ModuleType:
    """``jax.numpy`` for a JAX array (or a tracer), else ``numpy``: the quaternion maps below give
    NumPy results for NumPy inputs (bit for bit the same formula) and trace under JAX."""
    return jnp if isinstance(a, jax.Array) else np


def rotation_from_quaternion(
    q: Float[ArrayLike, "*batch 4"],
) -> Float[Array, "*batch 3 3"] | Float[np.ndarray, "*batch 3 3"]:
    """Rotation matrix of a unit quaternion, **scalar-first** ``(w, x, y, z)``, shape ``(..., 4)``.

    The quaternion is normalised first; ``q`` and ``-q`` give the same rotation. The entries are
    the usual quadratic forms (``1 - 2 (y^2 + z^2)``, ``2 (x y - w z)``, ...), so the rotations by
    pi about an axis come out exact. NumPy in, NumPy out; a JAX array (or a traced value) gives a
    JAX array.
    """
    xp = _array_namespace(q)
    q = xp.asarray(q, dtype=float) if xp is np else q
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = (q[..., i] for i in range(4))
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quaternion_from_rotation(
    R: Float[ArrayLike, "*batch 3 3"],
) -> Float[Array, "*batch 4"] | Float[np.ndarray, "*batch 4"]:
    """Unit quaternion, **scalar-first** ``(w, x, y, z)`` with ``w >= 0``, of a rotation, shape ``(..., 3, 3)``.

    Shepperd's method (J. Guidance Control 1(3), 1978): of the four formulas the one whose pivot
    (``1 + tr R`` or ``1 + 2 R_ii - tr R``) is largest, so no division by a small number. NumPy
    in, NumPy out; a JAX array (or a traced value) gives a JAX array (the branch is a selection).
    """
    xp = _array_namespace(R)
    R = xp.asarray(R, dtype=float) if xp is np else R
    r = lambda i, j: R[..., i, j]  # noqa: E731
    tr = r(0, 0) + r(1, 1) + r(2, 2)
    tiny = 1e-300

    def one(pivot: ArrayLike, parts: tuple[Callable[[ArrayLike], ArrayLike], ...]) -> ArrayLike:
        s = 2.0 * xp.sqrt(xp.maximum(pivot, tiny))
        return xp.stack([part(s) for part in parts], axis=-1)

    candidates = (
        one(
            1.0 + tr,
            (
                lambda s: 0.25 * s,
                lambda s: (r(2, 1) - r(1, 2)) / s,
                lambda s: (r(0, 2) - r(2, 0)) / s,
                lambda s: (r(1, 0) - r(0, 1)) / s,
            ),
        ),
        one(
            1.0 + r(0, 0) - r(1, 1) - r(2, 2),
            (
                lambda s: (r(2, 1) - r(1, 2)) / s,
                lambda s: 0.25 * s,
                lambda s: (r(0, 1) + r(1, 0)) / s,
                lambda s: (r(0, 2) + r(2, 0)) / s,
            ),
        ),
        one(
            1.0 - r(0, 0) + r(1, 1) - r(2, 2),
            (
                lambda s: (r(0, 2) - r(2, 0)) / s,
                lambda s: (r(0, 1) + r(1, 0)) / s,
                lambda s: 0.25 * s,
                lambda s: (r(1, 2) + r(2, 1)) / s,
            ),
        ),
        one(
            1.0 - r(0, 0) - r(1, 1) + r(2, 2),
            (
                lambda s: (r(1, 0) - r(0, 1)) / s,
                lambda s: (r(0, 2) + r(2, 0)) / s,
                lambda s: (r(1, 2) + r(2, 1)) / s,
                lambda s: 0.25 * s,
            ),
        ),
    )
    k = xp.argmax(xp.stack([tr, r(0, 0), r(1, 1), r(2, 2)], axis=-1), axis=-1)[..., None]
    q = candidates[3]
    for i in (2, 1, 0):
        q = xp.where(k == i, candidates[i], q)
    return xp.where(q[..., :1] < 0, -q, q)


def quaternion_projector(R: Matrix3) -> Float[Array, "4 4"]:
    """``P = Q Q^T`` (4 x 4) for either unit quaternion ``Q`` (scalar first) of one rotation ``R``:
    the sign-free form of :func:`quaternion_from_rotation`, smooth in ``R`` (no branch), from
    ``vee(R - R^T) = 4 eta eps`` and ``R + R^T + (1 - tr R) I = 4 eps eps^T``."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    v = 2.0 * skew_part_vee(R)  # vee(R - R^T) = 4 eta eps
    S = R + R.T + (1.0 - t) * jnp.eye(3, dtype=jnp.float32)  # 4 eps eps^T (an exact float32 I promotes)
    top = jnp.concatenate([(1.0 + t)[None], v])
    return 0.25 * jnp.concatenate([top[None, :], jnp.concatenate([v[:, None], S], axis=1)], axis=0)


def rotation_from_rpy(
    roll: Float[ArrayLike, "*batch"], pitch: Float[ArrayLike, "*batch"], yaw: Float[ArrayLike, "*batch"]
) -> BatchMatrix3:
    """Rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (aerospace ZYX sequence, radians)."""
    roll, pitch, yaw = jnp.broadcast_arrays(
        jnp.asarray(roll, float), jnp.asarray(pitch, float), jnp.asarray(yaw, float)
    )
    f = lambda r, p, y: jaxlie.SO3.from_rpy_radians(r, p, y).as_matrix()  # noqa: E731
    for _ in range(roll.ndim):
        f = jax.vmap(f)
    return f(roll, pitch, yaw)


def heading_rotation(psi: ScalarLike) -> Matrix3:
    """``Rz(psi)``, the hover attitude of heading ``psi`` (rad): columns ``(c, s, 0), (-s, c, 0), e3``.

    Traceable (``psi`` may be a traced scalar); the entries are ``cos``, ``sin`` and exact 0 and 1.
    """
    c, s = jnp.cos(psi), jnp.sin(psi)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, o]), jnp.stack([s, c, o]), jnp.stack([o, o, i])])


def rpy_from_rotation(R: Float[ArrayLike, "*batch 3 3"]) -> BatchVector3:
    """Roll, pitch, yaw (radians, ZYX sequence) of a rotation, stacked on the last axis."""
    R = jnp.asarray(R)

    def one(M: Matrix3) -> Vector3:
        g = jaxlie.SO3.from_matrix(M)
        rpy = g.as_rpy_radians()
        return jnp.stack([rpy.roll, rpy.pitch, rpy.yaw])

    return _vmap_batch(one, R, 2)


def orthogonality_error(R: Float[ArrayLike, "*batch 3 3"]) -> float:
    """Largest entry of ``|R^T R - I|`` (NumPy, for diagnostics and validation)."""
    R = np.asarray(R, dtype=float)
    RtR = np.swapaxes(R, -1, -2) @ R
    return float(np.max(np.abs(RtR - np.eye(3)))) if R.size else 0.0


def is_rotation(R: ArrayLike, tol: float = 1e-9) -> bool:
    """Whether ``R`` is (to ``tol``) a rotation matrix: orthogonal with determinant +1."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return orthogonality_error(R) <= tol and bool(np.all(np.linalg.det(R) > 0))


def check_rotation(R: ArrayLike, name: str = "R", tol: float = 1e-9) -> Float[np.ndarray, "*batch 3 3"]:
    """Return ``R`` as a float array, or raise ``ValueError`` saying how it fails to be one."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation matrix, got shape {R.shape}.")
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} contains NaN or infinity.")
    err = orthogonality_error(R)
    if err > tol:
        raise ValueError(
            f"{name} is not a rotation matrix: max |R^T R - I| = {err:.3g} > {tol:g}. "
            "Build it with vtolpc.rotation_from_rpy or rotation_from_quaternion."
        )
    if np.any(np.linalg.det(R) <= 0):
        raise ValueError(f"{name} has determinant -1: it is a reflection, not a rotation.")
    return R


def _vmap_batch(f: Callable[[Array], Array], a: Array, core_ndim: int) -> Array:
    """Apply ``f`` (defined on one core element) over the leading batch axes of ``a``."""
    batch = a.shape[: a.ndim - core_ndim]
    for _ in batch:
        f = jax.vmap(f)
    return f(a)

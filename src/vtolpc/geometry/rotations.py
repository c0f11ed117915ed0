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

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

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
    "rotation_from_rpy",
    "rpy_from_rotation",
    "is_rotation",
    "check_rotation",
    "orthogonality_error",
]


def hat(w):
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


def vee(W):
    """Inverse of :func:`hat`: the vector of a skew-symmetric matrix.

    Reads the lower triangle only; use :func:`skew_part_vee` for a matrix that is skew only
    up to rounding.
    """
    W = jnp.asarray(W)
    return jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)


def skew_part_vee(A):
    """``vee((A - A^T) / 2)``: the vector of the skew part of ``A``."""
    A = jnp.asarray(A)
    return 0.5 * jnp.stack(
        [A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]],
        axis=-1,
    )


def exp_so3(phi):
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


def log_so3(R):
    """Logarithm ``SO(3) -> R^3``: the rotation vector with angle in ``[0, pi]``."""
    R = jnp.asarray(R)
    return _vmap_batch(lambda M: jaxlie.SO3.from_matrix(M).log(), R, 2)


def geodesic_angle(R1, R2=None):
    """Geodesic distance on SO(3): the angle (radians, in ``[0, pi]``) of ``R1^T R2``.

    With one argument, the angle of ``R1`` itself. Computed as
    ``atan2(|vee(skew(R))|, (tr R - 1)/2)``, accurate near both 0 and pi (unlike ``arccos``).
    """
    R = jnp.asarray(R1) if R2 is None else jnp.swapaxes(jnp.asarray(R1), -1, -2) @ jnp.asarray(R2)
    s = jnp.linalg.norm(skew_part_vee(R), axis=-1)
    c = 0.5 * (jnp.trace(R, axis1=-2, axis2=-1) - 1.0)
    return jnp.arctan2(s, c)


def random_rotation(key, shape=()):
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


def rotation_from_quaternion(q):
    """Rotation matrix of a unit quaternion, **scalar-first** ``(w, x, y, z)``.

    The quaternion is normalised first; ``q`` and ``-q`` give the same rotation.
    """
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return _vmap_batch(lambda qq: jaxlie.SO3(wxyz=qq).as_matrix(), q, 1)


def quaternion_from_rotation(R):
    """Unit quaternion, **scalar-first** ``(w, x, y, z)`` with ``w >= 0``, of a rotation."""
    R = jnp.asarray(R)
    q = _vmap_batch(lambda M: jaxlie.SO3.from_matrix(M).wxyz, R, 2)
    return jnp.where(q[..., :1] < 0, -q, q)


def rotation_from_rpy(roll, pitch, yaw):
    """Rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (aerospace ZYX sequence, radians)."""
    roll, pitch, yaw = jnp.broadcast_arrays(
        jnp.asarray(roll, float), jnp.asarray(pitch, float), jnp.asarray(yaw, float)
    )
    f = lambda r, p, y: jaxlie.SO3.from_rpy_radians(r, p, y).as_matrix()  # noqa: E731
    for _ in range(roll.ndim):
        f = jax.vmap(f)
    return f(roll, pitch, yaw)


def rpy_from_rotation(R):
    """Roll, pitch, yaw (radians, ZYX sequence) of a rotation, stacked on the last axis."""
    R = jnp.asarray(R)

    def one(M):
        g = jaxlie.SO3.from_matrix(M)
        rpy = g.as_rpy_radians()
        return jnp.stack([rpy.roll, rpy.pitch, rpy.yaw])

    return _vmap_batch(one, R, 2)


def orthogonality_error(R):
    """Largest entry of ``|R^T R - I|`` (NumPy, for diagnostics and validation)."""
    R = np.asarray(R, dtype=float)
    RtR = np.swapaxes(R, -1, -2) @ R
    return float(np.max(np.abs(RtR - np.eye(3)))) if R.size else 0.0


def is_rotation(R, tol=1e-9):
    """Whether ``R`` is (to ``tol``) a rotation matrix: orthogonal with determinant +1."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return orthogonality_error(R) <= tol and bool(np.all(np.linalg.det(R) > 0))


def check_rotation(R, name="R", tol=1e-9):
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


def _vmap_batch(f, a, core_ndim):
    """Apply ``f`` (defined on one core element) over the leading batch axes of ``a``."""
    batch = a.shape[: a.ndim - core_ndim]
    for _ in batch:
        f = jax.vmap(f)
    return f(a)

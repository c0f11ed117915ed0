"""The set point ``(x*, R*)`` that the closed loop stabilises."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.geometry.rotations import check_rotation
from vtolpc.geometry.types import Matrix3Like, Vector3Like
from vtolpc.validation import finite_vector, require_x64

__all__ = ["Target"]


class Target(eqx.Module):
    """Desired hover position ``x*`` and hover attitude ``R*``.

    Parameters
    ----------
    position : (3,)
        ``x*`` in metres, inertial frame (e3 down).
    attitude : (3, 3)
        ``R*``, a rotation about e3 only (a heading): at hover the thrust axis ``b3`` must be
        ``e3``, so a tilted ``R*`` cannot be an equilibrium (Def. 4.3 (b)).
    """

    position: jnp.ndarray
    attitude: jnp.ndarray

    def __init__(self, position: Vector3Like = (0.0, 0.0, 0.0), attitude: Matrix3Like | None = None):
        require_x64("a Target")
        x = finite_vector(position, "target position x*")
        R = np.eye(3) if attitude is None else check_rotation(attitude, "target attitude R*")
        if np.max(np.abs(R[:, 2] - np.array([0.0, 0.0, 1.0]))) > 1e-9:
            raise ValueError(
                "target attitude R* must be a pure heading (R* e3 = e3): a hovering vehicle's "
                f"thrust axis is vertical, but R* e3 = {np.round(R[:, 2], 6).tolist()}."
            )
        self.position = jnp.asarray(x)
        self.attitude = jnp.asarray(R)

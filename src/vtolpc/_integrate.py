"""A fourth-order Lie-group Runge-Kutta step on ``R^n x SO(3)`` (Runge-Kutta-Munthe-Kaas).

The attitude is advanced as ``R_{k+1} = R_k exp(hat(theta))`` where ``theta`` solves
``theta' = dexp^{-1}_theta(w)`` by classical RK4 from ``theta = 0``. The truncated inverse
``dexp^{-1}_theta(w) = w - theta x w / 2 + theta x (theta x w) / 12`` is exact to ``O(|theta|^4)``,
which keeps the method of order 4 (Iserles, Munthe-Kaas, Norsett & Zanna, Acta Numerica 2000).
Every stage attitude is a product of rotations, so ``R`` stays on SO(3) to rounding error.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._linalg import cross, dot, matmul
from ._rotations import hat

__all__ = ["rkmk4_step", "exp_rodrigues"]


_GENERATORS = np.stack([np.asarray(hat(e)) for e in np.eye(3)])  # hat(e_i)


def exp_rodrigues(theta):
    r"""``exp(hat(theta))`` by Rodrigues' formula, with a Taylor branch near zero.

    .. math:: I + \frac{\sin t}{t}\hat\theta + \frac{1 - \cos t}{t^2}(\theta\theta^T - t^2 I),
        \quad t = |\theta|

    (``hat(theta)^2 = theta theta^T - t^2 I``). Written with broadcasts only, so XLA fuses it.
    """
    t2 = dot(theta, theta)
    small = t2 < 1e-8
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    A = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / t2s)
    K = sum(theta[..., i, None, None] * _GENERATORS[i] for i in range(3))
    outer = theta[..., :, None] * theta[..., None, :]
    eye = jnp.eye(3)
    return eye + A[..., None, None] * K + B[..., None, None] * (outer - t2[..., None, None] * eye)


def _dexpinv(theta, w):
    c = cross(theta, w)
    return w - 0.5 * c + cross(theta, c) / 12.0


def _axpy(y, h, k):
    return jax.tree_util.tree_map(lambda a, b: a + h * b, y, k)


def rkmk4_step(field, R, y, h):
    """One RKMK4 step of ``R' = R hat(w(R, y))``, ``y' = f(R, y)``.

    Parameters
    ----------
    field : callable ``(R, y) -> (w, y_dot, aux)``
        Body angular velocity, the derivative of the vector part ``y`` (any pytree) and an
        auxiliary output; ``aux`` of the first stage is returned (the value at the step start).
    R : (3, 3) attitude at the start of the step.
    y : pytree, the Euclidean part of the state.
    h : step size.

    Returns
    -------
    R_next, y_next, aux0
    """
    w1, k1, aux = field(R, y)
    d1 = w1  # dexpinv at theta = 0
    th2 = 0.5 * h * d1
    w2, k2, _ = field(matmul(R, exp_rodrigues(th2)), _axpy(y, 0.5 * h, k1))
    d2 = _dexpinv(th2, w2)
    th3 = 0.5 * h * d2
    w3, k3, _ = field(matmul(R, exp_rodrigues(th3)), _axpy(y, 0.5 * h, k2))
    d3 = _dexpinv(th3, w3)
    th4 = h * d3
    w4, k4, _ = field(matmul(R, exp_rodrigues(th4)), _axpy(y, h, k3))
    d4 = _dexpinv(th4, w4)
    theta = (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    y_next = jax.tree_util.tree_map(
        lambda a, b1, b2, b3, b4: a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4), y, k1, k2, k3, k4
    )
    return matmul(R, exp_rodrigues(theta)), y_next, aux

"""The vehicle: rigid-body parameters, state, and the equations of motion (paper eq. 1-2)."""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from vtolpc.geometry.linalg import E3_EXACT, cross, matvec
from vtolpc.geometry.rotations import check_rotation
from vtolpc.geometry.types import Scalar, ScalarLike, Vector3
from vtolpc.validation import as_float_array, require_x64

__all__ = ["Vehicle", "State", "rigid_body_rates", "E3", "check_state"]

E3 = np.array([0.0, 0.0, 1.0])


class State(NamedTuple):
    """Vehicle state ``chi = (x, v, R, w)``.

    Attributes
    ----------
    x : (3,) position in the inertial frame, metres (e3 points **down**).
    v : (3,) velocity in the inertial frame, m/s.
    R : (3, 3) attitude; its columns are the body axes in the inertial frame.
    w : (3,) angular velocity in the body frame, rad/s.
    """

    x: jnp.ndarray
    v: jnp.ndarray
    R: jnp.ndarray
    w: jnp.ndarray


def check_state(state: State, name: str = "state") -> State:
    """Validate a single state at the boundary: shapes, finiteness, ``R`` in SO(3)."""
    x, v, R, w = (as_float_array(a, f"{name}.{k}") for a, k in zip(state, "xvRw"))
    for label, a in (("x", x), ("v", v), ("w", w)):
        if a.shape != (3,):
            raise ValueError(f"{name}.{label} must have shape (3,), got {a.shape}.")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}.{label} contains NaN or infinity: {a}.")
    check_rotation(R, name=f"{name}.R")
    return State(jnp.asarray(x), jnp.asarray(v), jnp.asarray(R), jnp.asarray(w))


class Vehicle(eqx.Module):
    """Rigid-body parameters of a VTOL vehicle (paper Sec. II).

    Parameters
    ----------
    mass : float
        Mass ``m`` in kg, ``m > 0``.
    inertia : array_like, shape (3, 3) or (3,)
        Inertia matrix ``J`` in kg m^2 (body frame), symmetric positive definite; a vector
        is taken as its diagonal.
    gravity : float
        Gravitational acceleration ``g`` in m/s^2, ``g > 0``. Gravity is ``+g e3``.

    The paper's vehicle is :meth:`Vehicle.paper`: ``m = 2``, ``J = 1.2416 I``, ``g = 9.81``.
    """

    mass: jnp.ndarray
    inertia: jnp.ndarray
    inertia_inv: jnp.ndarray
    gravity: jnp.ndarray

    def __init__(
        self,
        mass: ScalarLike,
        inertia: Float[ArrayLike, "3 3"] | Float[ArrayLike, " 3"],
        gravity: ScalarLike = 9.81,
    ):
        require_x64("a Vehicle")
        m = as_float_array(mass, "mass")
        if m.shape != () or not np.isfinite(m) or m <= 0:
            raise ValueError(f"mass must be a finite scalar > 0 (kg), got {mass!r}.")
        J = as_float_array(inertia, "inertia")
        if J.shape == (3,):
            J = np.diag(J)
        if J.shape != (3, 3):
            raise ValueError(f"inertia must be a 3x3 matrix or a 3-vector diagonal, got shape {J.shape}.")
        if not np.all(np.isfinite(J)):
            raise ValueError("inertia contains NaN or infinity.")
        if np.max(np.abs(J - J.T)) > 1e-12 * max(1.0, np.max(np.abs(J))):
            raise ValueError("inertia must be symmetric (J == J^T); got an asymmetric matrix.")
        eig = np.linalg.eigvalsh(J)
        if eig.min() <= 0:
            raise ValueError(f"inertia must be positive definite; its smallest eigenvalue is {eig.min():.4g}.")
        g = as_float_array(gravity, "gravity")
        if g.shape != () or not np.isfinite(g) or g <= 0:
            raise ValueError(f"gravity must be a finite scalar > 0 (m/s^2), got {gravity!r}.")
        self.mass = jnp.asarray(m)
        self.inertia = jnp.asarray(J)
        self.inertia_inv = jnp.asarray(np.linalg.inv(J))
        self.gravity = jnp.asarray(g)

    @classmethod
    def paper(cls) -> Vehicle:
        """The vehicle of the paper's Sec. VII: ``m = 2 kg``, ``J = 1.2416 I``, ``g = 9.81``."""
        return cls(2.0, 1.2416 * np.eye(3), 9.81)

    def to_dict(self) -> dict:
        return {
            "mass": float(self.mass),
            "inertia": np.asarray(self.inertia).tolist(),
            "gravity": float(self.gravity),
        }


def rigid_body_rates(
    vehicle: Vehicle, state: State, thrust: Scalar, torque: Vector3
) -> tuple[Vector3, Vector3, Vector3]:
    """Right-hand side of the paper's eq. (1)-(2).

    ``x' = v``, ``m v' = m g e3 - u R e3``, ``J w' + w x J w = tau``. The attitude kinematics
    ``R' = R hat(w)`` are left to the integrator (a Lie-group step), so this returns
    ``(x', v', w')`` only.

    Parameters
    ----------
    vehicle : Vehicle
    state : State
    thrust : scalar ``u >= 0`` (N), along ``-b3``.
    torque : (3,) body torque ``tau`` (N m).
    """
    x_dot = state.v
    v_dot = vehicle.gravity * E3_EXACT - (thrust / vehicle.mass) * state.R[:, 2]
    Jw = matvec(vehicle.inertia, state.w)
    w_dot = matvec(vehicle.inertia_inv, torque - cross(state.w, Jw))
    return x_dot, v_dot, w_dot

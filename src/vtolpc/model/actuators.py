"""Quadrotor actuation (paper Sec. III): mixer, rotor limits and rotor lag.

The paper's map from the rotor reaction torques ``r = (tau_r1, .., tau_r4)`` to the inputs::

    u    = c (r1 + r2 + r3 + r4)
    tau1 = c d (-r2 + r4)
    tau2 = c d (r1 - r3)
    tau3 = r1 - r2 + r3 - r4

is inverted in closed form (:meth:`QuadrotorMixer.rotor_torques`). With rotor limits
``rotor_min <= r_i <= rotor_max`` the achievable ``(u, tau)`` form a polytope; a command outside
it is reduced with this priority (as PX4's multirotor mixer does, thrust and roll/pitch before yaw):

1. thrust: clipped to ``[4 c rotor_min, 4 c rotor_max]`` and otherwise kept exactly;
2. roll/pitch ``(tau1, tau2)``: scaled by the largest ``alpha in [0, 1]`` that fits with that thrust
   (direction kept);
3. yaw ``tau3``: scaled by the largest ``beta in [0, 1]`` that still fits: yaw is dropped first.

The result is mapped back to ``(u, tau)``, which is then achievable. Without limits (the default,
``rotor_min = -inf``, ``rotor_max = inf``) the mixer passes the command through unchanged.

Rotor lag: with ``time_constant = T`` each rotor follows its (clipped) command by
``r' = (r_cmd - r) / T``; the rotor torques are then part of the plant state and the plant gets
``(u, tau)`` of the actual rotors.

:class:`ThrustTorqueLimits` is the actuator range of a vehicle without a rotor model: the thrust
in ``[0, u_max]`` (a rotor cannot pull) and each body torque within ``|tau_i| <= tau_max_i``, a
command outside clipped to it. Both classes answer :meth:`achievable`, the input the vehicle
actually produces for a command; a command is outside the actuator range exactly where it differs
from its achievable input (what ``vtolpc compare`` flags).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from vtolpc.geometry.types import Scalar, ScalarLike, Vector3, Vector3Like

if TYPE_CHECKING:
    from vtolpc.model.vehicle import Vehicle

__all__ = ["QuadrotorMixer", "ThrustTorqueLimits"]

Rotors = Float[Array, " 4"]
"""The four rotor reaction torques ``r = (tau_r1, .., tau_r4)`` (N m)."""


class QuadrotorMixer(eqx.Module):
    """Quadrotor mixer with per-rotor limits and optional first-order rotor lag.

    Parameters
    ----------
    c : float
        Thrust per unit rotor reaction torque (``u = c sum r_i``), > 0.
    d : float
        Arm length (m), > 0.
    rotor_min, rotor_max : float
        Limits of each rotor's reaction torque (N m); ``rotor_min < rotor_max``; infinite for none.
    time_constant : float, optional
        Rotor time constant (s) of the first-order lag; ``None`` for instantaneous rotors.
    """

    c: jnp.ndarray
    d: jnp.ndarray
    rotor_min: jnp.ndarray
    rotor_max: jnp.ndarray
    time_constant: float | None = eqx.field(static=True)
    limited: bool = eqx.field(static=True)

    def __init__(
        self,
        c: float = 50.0,
        d: float = 0.25,
        rotor_min: float = -np.inf,
        rotor_max: float = np.inf,
        time_constant: float | None = None,
    ):
        for name, val in (("c", c), ("d", d)):
            if not (np.isfinite(float(val)) and float(val) > 0):
                raise ValueError(f"QuadrotorMixer {name} must be a finite number > 0, got {val!r}.")
        lo, hi = float(rotor_min), float(rotor_max)
        if np.isnan(lo) or np.isnan(hi) or not lo < hi or lo == np.inf or hi == -np.inf:
            raise ValueError(
                f"QuadrotorMixer needs rotor_min < rotor_max, got rotor_min = {rotor_min!r}, rotor_max = {rotor_max!r}."
            )
        if time_constant is not None and not (np.isfinite(float(time_constant)) and float(time_constant) > 0):
            raise ValueError(
                f"QuadrotorMixer time_constant must be a finite time > 0 s (or None), got {time_constant!r}."
            )
        self.c, self.d = jnp.asarray(float(c)), jnp.asarray(float(d))
        self.rotor_min, self.rotor_max = jnp.asarray(lo), jnp.asarray(hi)
        self.time_constant = None if time_constant is None else float(time_constant)
        self.limited = bool(np.isfinite(lo) or np.isfinite(hi))

    # ----------------------------------------------------------------- the paper's map
    def matrix(self) -> Float[Array, "4 4"]:
        """The 4x4 matrix ``M`` with ``(u, tau1, tau2, tau3) = M r``."""
        c, cd = self.c, self.c * self.d
        z = jnp.zeros(())
        o = jnp.ones(())
        return jnp.stack(
            [
                jnp.stack([c, c, c, c]),
                jnp.stack([z, -cd, z, cd]),
                jnp.stack([cd, z, -cd, z]),
                jnp.stack([o, -o, o, -o]),
            ]
        )

    def wrench(self, r: Rotors) -> tuple[Scalar, Vector3]:
        """``(u, tau)`` produced by rotor reaction torques ``r`` (4,)."""
        c, cd = self.c, self.c * self.d
        u = c * (r[0] + r[1] + r[2] + r[3])
        tau = jnp.stack([cd * (r[3] - r[1]), cd * (r[0] - r[2]), r[0] - r[1] + r[2] - r[3]])
        return u, tau

    def _parts(self, u: Scalar, tau: Vector3) -> tuple[Rotors, Rotors, Rotors]:
        """Rotor torques of the thrust, roll/pitch and yaw parts (they add up to ``M^-1 (u, tau)``)."""
        S = u / self.c
        A = tau[0] / (self.c * self.d)
        B = tau[1] / (self.c * self.d)
        Y = tau[2]
        thrust = jnp.stack([S, S, S, S]) * 0.25
        rp = jnp.stack([B, -A, -B, A]) * 0.5
        yaw = jnp.stack([Y, -Y, Y, -Y]) * 0.25
        return thrust, rp, yaw

    def rotor_torques(self, u: Scalar, tau: Vector3) -> Rotors:
        """The exact inverse ``M^-1 (u, tau)`` (no limits)."""
        thrust, rp, yaw = self._parts(u, tau)
        return thrust + rp + yaw

    def _max_scale(self, base: Rotors, direction: Rotors) -> Scalar:
        """Largest ``s in [0, 1]`` with ``rotor_min <= base + s direction <= rotor_max`` (``base`` inside)."""
        pos, neg = direction > 0, direction < 0
        up = jnp.where(pos, (self.rotor_max - base) / jnp.where(pos, direction, 1.0), jnp.inf)
        down = jnp.where(neg, (self.rotor_min - base) / jnp.where(neg, direction, 1.0), jnp.inf)
        return jnp.clip(jnp.min(jnp.minimum(up, down)), 0.0, 1.0)

    def allocate(self, u: Scalar, tau: Vector3) -> Rotors:
        """Rotor torque commands for ``(u, tau)``, reduced with the documented priority to fit the limits."""
        if not self.limited:
            return self.rotor_torques(u, tau)
        thrust, rp, yaw = self._parts(u, tau)
        base = jnp.clip(thrust, self.rotor_min, self.rotor_max)
        alpha = self._max_scale(base, rp)
        base = base + alpha * rp
        beta = self._max_scale(base, yaw)
        return jnp.clip(base + beta * yaw, self.rotor_min, self.rotor_max)

    def __call__(self, u: Scalar, tau: Vector3) -> tuple[Scalar, Vector3]:
        """The achieved ``(u, tau)`` for a command (unchanged without limits)."""
        if not self.limited:
            return u, tau
        return self.wrench(self.allocate(u, tau))

    def achievable(self, u: Scalar, tau: Vector3) -> tuple[Scalar, Vector3]:
        """The ``(u, tau)`` the rotors produce for a command, once it settles (with or without lag)."""
        return self.wrench(self.allocate(u, tau)) if self.limited else (u, tau)

    def hover_rotors(self, thrust: ScalarLike) -> Rotors:
        """Rotor torques (clipped) of a hover at thrust ``thrust`` with zero torque."""
        return self.allocate(jnp.asarray(thrust, float), jnp.zeros(3))


class ThrustTorqueLimits(eqx.Module):
    """Actuator range of a vehicle without a rotor model: ``0 <= u <= thrust_max``, ``|tau_i| <= torque_max_i``.

    A command outside is clipped to the range (thrust first to ``[0, thrust_max]``, each torque
    component to its bound), applied at once (no lag). It flies in the loop where a
    :class:`QuadrotorMixer` does (``simulate(..., actuator=...)``).

    Parameters
    ----------
    thrust_max : float
        Largest thrust (N), > 0.
    torque_max : float or (3,)
        Largest magnitude of each body torque component (N m), > 0.
    """

    thrust_max: jnp.ndarray
    torque_max: jnp.ndarray
    time_constant: float | None = eqx.field(static=True, default=None)
    limited: bool = eqx.field(static=True, default=True)

    def __init__(self, thrust_max: ScalarLike, torque_max: float | Vector3Like):
        u_max = np.asarray(thrust_max, dtype=float)
        t_max = np.broadcast_to(np.asarray(torque_max, dtype=float), (3,))
        if u_max.shape != () or not (np.isfinite(u_max) and u_max > 0):
            raise ValueError(f"ThrustTorqueLimits thrust_max must be a finite thrust > 0 N, got {thrust_max!r}.")
        if not (np.all(np.isfinite(t_max)) and np.all(t_max > 0)):
            raise ValueError(
                f"ThrustTorqueLimits torque_max must be finite torques > 0 N m (a number or 3), got {torque_max!r}."
            )
        self.thrust_max = jnp.asarray(float(u_max))
        self.torque_max = jnp.asarray(t_max.copy())
        self.time_constant = None
        self.limited = True

    DEFAULT_THRUST_TO_WEIGHT = 2.0
    """``u_max / (m g)`` of :meth:`for_vehicle`: PX4's default hover thrust ``MPC_THR_HOVER = 0.5``."""
    DEFAULT_ANGULAR_ACCELERATION = 150.0
    """``tau_max_i / J_ii`` of :meth:`for_vehicle` (rad/s^2): the torque authority of the PX4 baseline's
    unit normalised torque (:class:`~vtolpc.control.baselines.PX4Cascade` ``torque_authority``)."""

    @classmethod
    def for_vehicle(
        cls, vehicle: Vehicle, thrust_to_weight: float | None = None, angular_acceleration: float | None = None
    ) -> ThrustTorqueLimits:
        """The range ``u_max = thrust_to_weight m g``, ``tau_max_i = angular_acceleration J_ii``.

        The defaults (:attr:`DEFAULT_THRUST_TO_WEIGHT`, :attr:`DEFAULT_ANGULAR_ACCELERATION`) are
        the actuator model of the PX4 baseline, so every controller compared meets the limits that one
        is designed for.
        """
        ratio = cls.DEFAULT_THRUST_TO_WEIGHT if thrust_to_weight is None else float(thrust_to_weight)
        alpha = cls.DEFAULT_ANGULAR_ACCELERATION if angular_acceleration is None else float(angular_acceleration)
        weight = float(vehicle.mass) * float(vehicle.gravity)
        return cls(ratio * weight, alpha * np.diag(np.asarray(vehicle.inertia)))

    def achievable(self, u: Scalar, tau: Vector3) -> tuple[Scalar, Vector3]:
        """The command clipped to the range."""
        return jnp.clip(u, 0.0, self.thrust_max), jnp.clip(tau, -self.torque_max, self.torque_max)

    def __call__(self, u: Scalar, tau: Vector3) -> tuple[Scalar, Vector3]:
        """The applied ``(u, tau)`` for a command: :meth:`achievable`."""
        return self.achievable(u, tau)

r"""Position and velocity by a Kalman filter driven by the accelerometer.

The translational dynamics of eq. (1) seen through the IMU: ``x' = v``, ``v' = R a_y + g e3``
(``a_y`` the accelerometer's specific force), so with the attitude estimate ``Rh`` the input
``a = Rh a_y + g e3`` drives a double integrator per axis. Over an IMU period ``T`` (input held)::

    [x; v] <- F [x; v] + G a,   F = [[1, T], [0, 1]],   G = [T^2/2, T],
    P <- F P F^T + s_a^2 G G^T

and a position reading ``y`` (at the position sensor's rate, ``H = [1, 0]``, variance ``s_p^2``)
corrects it: ``K = P H^T / (H P H^T + s_p^2)``. The three axes share one 2x2 covariance (their
noise is isotropic), so the filter costs a few scalars per period. With a correction every period
``P`` converges to the solution of the discrete algebraic Riccati equation (a test checks it
against SciPy's ``solve_discrete_are``).

Latency
-------
A reading with a latency of ``m`` sensor periods is the position ``m`` samples ago. The filter
keeps its own estimates at its last ``m`` samples and forms the innovation against the one taken
when the reading was (``y - xh(t - L)``); the correction is applied to the current estimate and
to the kept ones (so a later reading does not correct the same error again). This is a buffer of
past *estimates*, not a re-run of the filter over the latency: one correction costs the same as
without latency (``3 m`` additions), while re-propagating would cost ``m`` prediction steps per
reading; the price is that the gain is the current one, not that of the past instant (exact in
steady state, where the gain is constant).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.estimation.base import AbstractEstimator
from vtolpc.geometry.linalg import E3_EXACT, matvec
from vtolpc.model.sensors import Measurements
from vtolpc.model.vehicle import State
from vtolpc.validation import as_float_array, positive_scalar

__all__ = ["PositionKalmanFilter", "spd_2x2"]


def spd_2x2(value, name: str) -> np.ndarray:
    """A symmetric positive definite 2x2 matrix (a scalar or a 2-vector: that diagonal)."""
    a = as_float_array(value, name)
    if a.shape in ((), (2,)):
        a = np.diag(np.broadcast_to(a, (2,)))
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 2x2 matrix (or its diagonal), got {np.asarray(value).tolist()}.")
    if abs(a[0, 1] - a[1, 0]) > 1e-12 * max(1.0, np.max(np.abs(a))):
        raise ValueError(f"{name} must be symmetric, got {a.tolist()}.")
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0:
        raise ValueError(
            f"{name} must be positive definite (a covariance); its smallest eigenvalue is {eig.min():.4g}: "
            "give positive variances and |covariance| < sqrt(product of variances)."
        )
    return a


class PositionKalmanFilter(AbstractEstimator):
    """Kalman filter of ``(x, v)`` (see the module docstring).

    Parameters
    ----------
    accel_std : float > 0
        Standard deviation (m/s^2) of the acceleration input's error per IMU period: the
        accelerometer's noise (``density / sqrt(T)``) and what the attitude error adds.
    position_std : float > 0
        Standard deviation (m) of a position reading.
    P0 : (2, 2) SPD, or its diagonal
        Initial covariance of ``(x_i, v_i)`` per axis (m^2, m^2/s, m^2/s^2).
    gravity : float > 0
        ``g`` (m/s^2) of the input ``Rh a_y + g e3``.
    latency : int >= 0
        The position reading's latency in sensor periods (the length of the buffer of past estimates).

    Notes
    -----
    ``update`` needs ``measurements.attitude`` (the attitude estimate; the cascade
    :class:`~vtolpc.estimation.cascade.Observer` passes the complementary filter's).
    """

    accel_std: jnp.ndarray
    position_std: jnp.ndarray
    P0: jnp.ndarray
    gravity: jnp.ndarray
    latency: int = eqx.field(static=True)

    def __init__(self, accel_std=0.5, position_std=5e-4, P0=(1.0, 1.0), gravity=9.81, latency=0):
        self.accel_std = jnp.asarray(positive_scalar(accel_std, "PositionKalmanFilter accel_std"))
        self.position_std = jnp.asarray(positive_scalar(position_std, "PositionKalmanFilter position_std"))
        self.P0 = jnp.asarray(spd_2x2(P0, "PositionKalmanFilter P0"))
        self.gravity = jnp.asarray(positive_scalar(gravity, "PositionKalmanFilter gravity"))
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise ValueError(f"PositionKalmanFilter latency must be an integer >= 0 (sensor periods), got {latency!r}.")
        self.latency = int(latency)

    def init(self, initial: State):
        P = jnp.stack([self.P0[0, 0], self.P0[0, 1], self.P0[1, 1]]).astype(initial.x.dtype)
        return (initial.x, initial.v, P, jnp.broadcast_to(initial.x, (self.latency, 3)))

    def predict(self, state, accel, dt):
        """The prediction over ``dt`` with the inertial acceleration ``accel``."""
        x, v, P, buf = state
        p00, p01, p11 = P[0], P[1], P[2]
        q = self.accel_std * self.accel_std
        h = 0.5 * dt * dt
        # F P F^T + q G G^T, written out for the symmetric 2x2 P
        n00 = p00 + 2.0 * dt * p01 + dt * dt * p11 + q * h * h
        n01 = p01 + dt * p11 + q * h * dt
        n11 = p11 + q * dt * dt
        return (x + dt * v + h * accel, v + dt * accel, jnp.stack([n00, n01, n11]), buf)

    def correct(self, state, position):
        """The correction by a position reading (against the estimate ``latency`` samples ago)."""
        x, v, P, buf = state
        p00, p01, p11 = P[0], P[1], P[2]
        s = p00 + self.position_std * self.position_std
        k0, k1 = p00 / s, p01 / s
        innovation = position - (buf[0] if self.latency else x)
        dx = k0 * innovation
        x1, v1 = x + dx, v + k1 * innovation
        P1 = jnp.stack([p00 - k0 * p00, p01 - k0 * p01, p11 - k1 * p01])
        buf1 = jnp.concatenate([buf[1:] + dx, x1[None]], axis=0) if self.latency else buf
        return (x1, v1, P1, buf1)

    def update(self, state, measurements: Measurements, dt):
        accel = matvec(measurements.attitude, measurements.accel) + self.gravity * E3_EXACT
        predicted = self.predict(state, accel, dt)
        corrected = self.correct(predicted, measurements.position)
        fresh = measurements.position_fresh
        return tuple(jnp.where(fresh, c, p) for c, p in zip(corrected, predicted))

    def estimate(self, state) -> State:
        x, v, _, _ = state
        return State(x, v, jnp.eye(3, dtype=x.dtype), jnp.zeros_like(x))

    @staticmethod
    def covariance(state):
        """The per-axis covariance of ``(x_i, v_i)`` as a 2x2 matrix."""
        P = state[2]
        return jnp.array([[P[0], P[1]], [P[1], P[2]]])

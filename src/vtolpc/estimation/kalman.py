r"""Position and velocity by a Kalman filter driven by the accelerometer.

The translational dynamics of eq. (1) seen through the IMU: ``x' = v``, ``v' = R a_y + g e3``
(``a_y`` the accelerometer's specific force), so with the attitude estimate ``Rh`` the input
``a = Rh a_y + g e3`` drives a double integrator per axis. Over an IMU period ``T`` (input held)::

    [x; v] <- F [x; v] + G a,   F = [[1, T], [0, 1]],   G = [T^2/2, T],
    P <- F P F^T + s_a^2 G G^T

and a position reading ``y`` (at the position sensor's rate, ``H = [1, 0]``, variance ``s_p^2``)
corrects it: ``K = P H^T / (H P H^T + s_p^2)``. The three axes share one covariance (their
noise is isotropic), so the filter costs a few scalars per period. With a correction every period
``P`` converges to the solution of the discrete algebraic Riccati equation (a test checks it
against SciPy's ``solve_discrete_are``).

The input's error as a state
----------------------------
With ``accel_error_walk`` given, each axis has a third state ``beta``, the error of the input:
``v' = Rh a_y + g e3 + beta``, a random walk of density ``accel_error_walk`` (m/s^2/sqrt(s)).
The true ``beta = (R - Rh) a_y`` is, to first order, ``f x theta`` for a tilt error ``theta`` of
the attitude estimate (``f = R a_y`` the specific force, ``-g e3`` at hover), plus the
accelerometer's bias: the position sensor observes the attitude estimate's tilt through it. The
complementary filter turns it into an attitude correction
(:meth:`~vtolpc.estimation.complementary.ComplementaryFilter.correction`); each period the filter
moves ``beta`` by what that correction changed in ``Rh a_y`` (``-T Rh (c x a_y)`` for a body-rate
correction ``c``, :class:`~vtolpc.model.sensors.Measurements` ``attitude_correction``), so that
``beta`` keeps estimating the error of the current ``Rh``. ``F`` and ``G`` become
``[[1, T, T^2/2], [0, 1, T], [0, 0, 1]]`` and ``[T^2/2, T, 0]``, and ``Q`` gains
``accel_error_walk^2 T`` on ``beta``.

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

import functools
import operator
from collections.abc import Iterable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from vtolpc.estimation.base import AbstractEstimator
from vtolpc.geometry.linalg import E3_EXACT, cross, matvec
from vtolpc.geometry.types import Scalar, ScalarLike, Vector3
from vtolpc.model.sensors import Measurements
from vtolpc.model.vehicle import State
from vtolpc.validation import as_float_array, nonnegative_scalar, positive_scalar

__all__ = ["PositionKalmanFilter", "spd_matrix", "spd_2x2"]

KalmanState = tuple[Vector3, Vector3, Float[Array, "n n"], Float[Array, "latency 3"], Vector3 | tuple[()]]
"""The state of a :class:`PositionKalmanFilter`: ``(xh, vh, P, past estimates, beta)``, ``beta``
the input's error with ``accel_error_walk`` and ``()`` without."""


def spd_matrix(value: ArrayLike, n: int, name: str, hint: str = "") -> np.ndarray:
    """A symmetric positive definite ``n x n`` matrix (a scalar or an ``n``-vector: that diagonal);
    ``hint`` ends the message of a wrong shape."""
    a = as_float_array(value, name)
    if a.shape in ((), (n,)):
        a = np.diag(np.broadcast_to(a, (n,)))
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        got = np.asarray(value).tolist()
        raise ValueError(f"{name} must be a finite {n}x{n} matrix (or its diagonal), got {got}{hint}.")
    if np.max(np.abs(a - a.T)) > 1e-12 * max(1.0, np.max(np.abs(a))):
        raise ValueError(f"{name} must be symmetric, got {a.tolist()}.")
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0:
        raise ValueError(
            f"{name} must be positive definite (a covariance); its smallest eigenvalue is {eig.min():.4g}: "
            "give positive variances and |covariance| < sqrt(product of variances)."
        )
    return a


def spd_2x2(value: ArrayLike, name: str) -> np.ndarray:
    """A symmetric positive definite 2x2 matrix (a scalar or a 2-vector: that diagonal)."""
    return spd_matrix(value, 2, name)


def _total(terms: Iterable[Array]) -> Array:
    """The sum of the terms (no ``0 +`` operation first, as :func:`sum` would trace)."""
    return functools.reduce(operator.add, terms)


class PositionKalmanFilter(AbstractEstimator):
    """Kalman filter of ``(x, v)``, and of the input's error ``beta`` (see the module docstring).

    Parameters
    ----------
    accel_std : float > 0
        Standard deviation (m/s^2) of the acceleration input's error per IMU period: the
        accelerometer's noise (``density / sqrt(T)``) and what the attitude error adds.
    position_std : float > 0
        Standard deviation (m) of a position reading.
    P0 : (n, n) SPD, or its diagonal
        Initial covariance of ``(x_i, v_i)`` per axis (m^2, m^2/s, m^2/s^2), and of ``beta_i``
        ((m/s^2)^2) with ``accel_error_walk``; default the identity.
    gravity : float > 0
        ``g`` (m/s^2) of the input ``Rh a_y + g e3``.
    latency : int >= 0
        The position reading's latency in sensor periods (the length of the buffer of past estimates).
    accel_error_walk : float >= 0 or None
        Random-walk density (m/s^2/sqrt(s)) of the input's error ``beta``; ``None``: no such state
        (the two-state filter).

    Notes
    -----
    ``update`` needs ``measurements.attitude`` (the attitude estimate; the cascade
    :class:`~vtolpc.estimation.cascade.Observer` passes the complementary filter's, and its
    correction as ``attitude_correction``).
    """

    accel_std: jnp.ndarray
    position_std: jnp.ndarray
    P0: jnp.ndarray
    gravity: jnp.ndarray
    accel_error_walk: jnp.ndarray | None
    latency: int = eqx.field(static=True)

    def __init__(
        self,
        accel_std: float = 0.5,
        position_std: float = 5e-4,
        P0: ArrayLike | None = None,
        gravity: float = 9.81,
        latency: int = 0,
        accel_error_walk: float | None = None,
    ):
        self.accel_std = jnp.asarray(positive_scalar(accel_std, "PositionKalmanFilter accel_std"))
        self.position_std = jnp.asarray(positive_scalar(position_std, "PositionKalmanFilter position_std"))
        walk = (
            None
            if accel_error_walk is None
            else nonnegative_scalar(accel_error_walk, "PositionKalmanFilter accel_error_walk")
        )
        n = 2 if walk is None else 3
        states = "(x_i, v_i)" if n == 2 else "(x_i, v_i, beta_i) with accel_error_walk"
        hint = f": one row per state of {states}, or leave it out for the identity"
        self.P0 = jnp.asarray(spd_matrix(np.ones(n) if P0 is None else P0, n, "PositionKalmanFilter P0", hint))
        self.gravity = jnp.asarray(positive_scalar(gravity, "PositionKalmanFilter gravity"))
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise ValueError(f"PositionKalmanFilter latency must be an integer >= 0 (sensor periods), got {latency!r}.")
        self.latency = int(latency)
        self.accel_error_walk = None if walk is None else jnp.asarray(walk)

    @property
    def n_states(self) -> int:
        """States per axis: 2 (``x, v``), or 3 with the input's error ``beta``."""
        return 2 if self.accel_error_walk is None else 3

    def init(self, initial: State) -> KalmanState:
        beta = jnp.zeros_like(initial.x) if self.n_states == 3 else ()
        P = self.P0.astype(initial.x.dtype)
        return (initial.x, initial.v, P, jnp.broadcast_to(initial.x, (self.latency, 3)), beta)

    def predict(self, state: KalmanState, accel: Vector3, dt: ScalarLike) -> KalmanState:
        """The prediction over ``dt`` with the inertial acceleration ``accel`` (plus ``beta``)."""
        x, v, P, buf, beta = state
        n = self.n_states
        a = accel if n == 2 else accel + beta
        h = 0.5 * dt * dt
        # F P F^T + Q, written out elementwise: F is upper triangular with ones on its diagonal,
        # so only its off-diagonal entries multiply (no operation on a known 0 or 1)
        F = [[None, dt, h], [None, None, dt], [None, None, None]]  # None: the diagonal's 1
        G = [h, dt]
        q = self.accel_std * self.accel_std

        def times(f: ScalarLike | None, p: Scalar) -> Scalar:
            return p if f is None else f * p

        FP = [[_total(times(F[i][k], P[k, j]) for k in range(i, n)) for j in range(n)] for i in range(n)]
        rows = []
        for i in range(n):
            row = []
            for j in range(n):
                e = _total(times(F[j][k], FP[i][k]) for k in range(j, n))
                if i < 2 and j < 2:
                    e = e + q * G[i] * G[j]
                if i == j == 2:
                    # a third state (n == 3) exists only with accel_error_walk, which mypy cannot narrow
                    e = e + self.accel_error_walk * self.accel_error_walk * dt  # type: ignore[operator]
                row.append(e)
            rows.append(jnp.stack(row))
        return (x + dt * v + h * a, v + dt * a, jnp.stack(rows), buf, beta)

    def correct(self, state: KalmanState, position: Vector3) -> KalmanState:
        """The correction by a position reading (against the estimate ``latency`` samples ago)."""
        x, v, P, buf, beta = state
        n = self.n_states
        s = P[0, 0] + self.position_std * self.position_std
        K = [P[i, 0] / s for i in range(n)]
        innovation = position - (buf[0] if self.latency else x)
        dx = K[0] * innovation
        x1, v1 = x + dx, v + K[1] * innovation
        beta1 = beta + K[2] * innovation if n == 3 else beta
        P1 = jnp.stack([jnp.stack([P[i, j] - K[i] * P[0, j] for j in range(n)]) for i in range(n)])
        buf1 = jnp.concatenate([buf[1:] + dx, x1[None]], axis=0) if self.latency else buf
        return (x1, v1, P1, buf1, beta1)

    def update(self, state: KalmanState, measurements: Measurements, dt: ScalarLike) -> KalmanState:
        R_hat = measurements.attitude
        if self.n_states == 3 and measurements.attitude_correction is not None:
            # beta estimates the error of Rh a_y: move it by what the attitude correction changed
            shift = matvec(R_hat, cross(measurements.attitude_correction, measurements.accel))
            state = state[:4] + (state[4] - dt * shift,)
        accel = matvec(R_hat, measurements.accel) + self.gravity * E3_EXACT
        predicted = self.predict(state, accel, dt)
        corrected = self.correct(predicted, measurements.position)
        fresh = measurements.position_fresh
        return jax.tree.map(lambda c, p: jnp.where(fresh, c, p), corrected, predicted)

    def estimate(self, state: KalmanState) -> State:
        x, v = state[0], state[1]
        return State(x, v, jnp.eye(3, dtype=x.dtype), jnp.zeros_like(x))

    def accel_error(self, state: KalmanState) -> Vector3 | None:
        """The estimate of the input's error ``beta`` (inertial, m/s^2), ``None`` without that state."""
        return state[4] if self.n_states == 3 else None

    @staticmethod
    def covariance(state: KalmanState) -> Float[Array, "n n"]:
        """The per-axis covariance of the states (2x2, or 3x3 with ``beta``)."""
        return state[2]

r"""Attitude and gyro bias by the explicit complementary filter on SO(3).

Mahony, Hamel & Pflimlin, "Nonlinear complementary filters on the special orthogonal group",
IEEE TAC 53(5), 2008, Sec. V (the explicit filter with bias correction, eq. 32 and Thm. 5.1).
With body-frame measurements ``v_i`` of known inertial directions ``v0_i`` (here the gravity
direction ``e3`` from the accelerometer, ``v_a = -a_y / |a_y|``, and the magnetic field ``m0``
from the magnetometer) and their predictions ``vh_i = Rh^T v0_i``::

    w_mes = sum_i k_i v_i x vh_i
    Rh'   = Rh hat(w_y - bh + k_P w_mes)
    bh'   = -k_I w_mes

For a constant bias and exact directions,
``V = sum_i k_i (1 - v0_i . Rt v0_i) + |b - bh|^2 / (2 k_I)`` with ``Rt = Rh R^T`` has
``V' = -k_P |w_mes|^2`` (Thm. 5.1; derived in docs/how-to/observers.md): the estimate converges
from almost any initial attitude. One update integrates these over an IMU period ``T`` with the
readings held: ``Rh <- Rh exp(T hat(.))``, ``bh <- bh - T k_I w_mes`` (the exponential keeps
``Rh`` on SO(3)). The accelerometer reads the gravity direction only when the vehicle does not
accelerate: its weight ``k_a`` trades the gyro's drift against the manoeuvres' error.

Position-aided reference direction
----------------------------------
For the rigid body of eq. (1) without drag the accelerometer reads ``(-u e3 + R^T F) / m``: the
thrust axis, whatever the tilt, so the gravity reference ``v0_a = e3`` pulls the estimate to
level (its tilt error is then the vehicle's own tilt, low-passed). The direction the
accelerometer really measures is that of ``g e3 - v'``. When a position filter supplies an
estimate ``beta`` of the error of the rotated accelerometer (``v' = Rh a_y + g e3 + beta``,
:class:`~vtolpc.model.sensors.Measurements` ``accel_error``), the reference becomes
``v0_a = -(Rh a_y + beta) / |Rh a_y + beta|`` (the acceleration-compensated direction of
velocity-aided attitude observers: M.-D. Hua, "Attitude estimation for accelerated vehicles using
GPS/INS measurements", Control Eng. Practice 18(7), 2010), and its term of ``w_mes`` is
``k_a v_a x (Rh^T v0_a) = k_a a_y x (Rh^T beta) / (|a_y| |a_y + Rh^T beta|)``: the tilt is read
from the position sensor through ``beta``, and the accelerometer's own noise, common to both
directions, cancels. For a small tilt error ``theta`` at hover (``beta = f x theta``,
``f = -g e3``) the correction rotates the estimate by ``-k_P k_a theta`` (its horizontal part)
per second: ``k_P k_a`` (1/s) is the tilt loop's bandwidth.

Heading-only magnetometer
-------------------------
With ``mag_heading_only=True`` the magnetometer's term is projected on the estimated vertical
``Rh^T e3`` (``w_m <- (w_m . Rh^T e3) Rh^T e3``): it then corrects the heading only, and its
noise does not tilt the estimate (the roll and pitch come from the accelerometer alone). This is a
common variant, not the filter of the paper's theorem: Thm. 5.1's Lyapunov function holds for
the default, ``False``.

Start-up gains
--------------
Low gains filter the sensors' noise, high ones converge fast from a wrong initial estimate or
bias. The filter can start with its gains boosted and relax them to their nominal values:
``k_P(t) = s(t) k_P``, ``k_I(t) = s(t)^2 k_I`` with ``s(t) = 1 + (boost - 1) exp(-t / boost_time)``
(scaling ``k_P`` by ``s`` and ``k_I`` by ``s^2`` speeds the linearised error dynamics up by ``s``
with the same damping). ``boost = 1`` (the default) is the filter of the paper, constant gains.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.estimation.base import AbstractEstimator
from vtolpc.geometry.linalg import E3_EXACT, cross, dot, matmul, matvec, normalize, tmatvec
from vtolpc.geometry.rotations import hat
from vtolpc.geometry.types import (
    BatchMatrix3,
    BatchScalar,
    BatchVector3,
    Matrix3,
    Scalar,
    ScalarLike,
    Vector3,
    Vector3Like,
)
from vtolpc.model.sensors import Measurements
from vtolpc.model.vehicle import State
from vtolpc.validation import nonnegative_scalar, positive_scalar

__all__ = ["ComplementaryFilter", "expm_so3", "mahony_lyapunov"]

_SERIES = 1e-4  # theta^2 below which exp's coefficients are their Taylor series (error < 1e-16)

AttitudeState = tuple[Matrix3, Vector3, Vector3, Vector3, Vector3, Scalar]
"""The state of a :class:`ComplementaryFilter` (``Rh, bh, wh, x, v, t``; see its Notes)."""


def expm_so3(phi: BatchVector3) -> BatchMatrix3:
    """``exp(hat(phi))`` by Rodrigues' formula, written elementwise (fuses in the loop)."""
    t2 = dot(phi, phi)
    small = t2 < _SERIES
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(t)) / t2s)
    W = hat(phi)
    return jnp.eye(3, dtype=jnp.float32) + a * W + b * matmul(W, W)


def mahony_lyapunov(
    R_hat: BatchMatrix3,
    R: BatchMatrix3,
    b_hat: BatchVector3,
    b: BatchVector3,
    field: BatchVector3,
    k_a: ScalarLike,
    k_m: ScalarLike,
    k_I: ScalarLike,
) -> BatchScalar:
    """Thm. 5.1's ``V = sum_i k_i (1 - v0_i . Rh R^T v0_i) + |b - bh|^2 / (2 k_I)`` (directions
    ``e3`` with weight ``k_a`` and ``field`` with ``k_m``)."""
    Rt = matmul(R_hat, jnp.swapaxes(R, -1, -2))
    v = sum(k * (1.0 - dot(d, matvec(Rt, d))) for k, d in ((k_a, E3_EXACT), (k_m, field)))
    e = b - b_hat
    return v + dot(e, e) / (2.0 * k_I)


class ComplementaryFilter(AbstractEstimator):
    """Explicit complementary filter with bias estimation (see the module docstring).

    Parameters
    ----------
    k_P : float > 0
        Proportional gain (rad/s per unit of ``w_mes``): the filter's bandwidth.
    k_I : float >= 0
        Bias gain; ``0`` switches bias estimation off (the estimate stays at its initial value).
    k_a, k_m : float > 0
        Weights of the accelerometer's and the magnetometer's directions.
    boost : float >= 1, boost_time : float > 0 (s)
        Start-up gains (see the module docstring); ``boost = 1``: constant gains.
    mag_heading_only : bool
        Project the magnetometer's correction on the vertical (see the module docstring).

    Notes
    -----
    Its state is ``(Rh, bh, wh, x, v, t)``: attitude, gyro bias, the latest bias-corrected rate,
    the initial position and velocity, and the time since the start.
    ``estimate`` gives ``(Rh, wh)`` (position and velocity: those of the initial estimate; the
    cascade :class:`~vtolpc.estimation.cascade.Observer` adds them).
    """

    k_P: jnp.ndarray
    k_I: jnp.ndarray
    k_a: jnp.ndarray
    k_m: jnp.ndarray
    boost: jnp.ndarray
    boost_time: jnp.ndarray
    mag_heading_only: bool = eqx.field(static=True)

    def __init__(
        self,
        k_P: float = 1.0,
        k_I: float = 0.3,
        k_a: float = 1.0,
        k_m: float = 1.0,
        boost: float = 1.0,
        boost_time: float = 1.0,
        mag_heading_only: bool = False,
    ):
        self.k_P = jnp.asarray(positive_scalar(k_P, "ComplementaryFilter k_P"))
        self.k_I = jnp.asarray(nonnegative_scalar(k_I, "ComplementaryFilter k_I"))
        self.k_a = jnp.asarray(positive_scalar(k_a, "ComplementaryFilter k_a"))
        self.k_m = jnp.asarray(positive_scalar(k_m, "ComplementaryFilter k_m"))
        b = positive_scalar(boost, "ComplementaryFilter boost")
        if b < 1:
            raise ValueError(f"ComplementaryFilter boost must be >= 1 (a start-up gain factor), got {boost!r}.")
        self.boost = jnp.asarray(b)
        self.boost_time = jnp.asarray(positive_scalar(boost_time, "ComplementaryFilter boost_time"))
        if not isinstance(mag_heading_only, (bool, np.bool_)):
            raise TypeError(f"ComplementaryFilter mag_heading_only must be a bool, got {mag_heading_only!r}.")
        self.mag_heading_only = bool(mag_heading_only)

    def init(self, initial: State, bias: Vector3Like | None = None) -> AttitudeState:
        b = jnp.zeros_like(initial.w) if bias is None else jnp.asarray(bias, initial.w.dtype)
        return (initial.R, b, initial.w - b, initial.x, initial.v, jnp.zeros((), initial.x.dtype))

    def correction(self, R_hat: Matrix3, measurements: Measurements) -> Vector3:
        """``w_mes = k_a v_a x (Rh^T v0_a) + k_m v_m x (Rh^T m0)`` (body frame): ``v0_a = e3``,
        or the position-aided direction when ``measurements.accel_error`` is given (module docstring)."""
        v_a = -normalize(measurements.accel)
        v_m = normalize(measurements.mag)
        down = tmatvec(R_hat, E3_EXACT)
        w_m = cross(v_m, tmatvec(R_hat, measurements.field))
        if self.mag_heading_only:
            w_m = dot(w_m, down)[..., None] * down
        if measurements.accel_error is None:
            reference = down
        else:
            reference = -normalize(measurements.accel + tmatvec(R_hat, measurements.accel_error))
        return self.k_a * cross(v_a, reference) + self.k_m * w_m

    def step(self, state: AttitudeState, measurements: Measurements, dt: ScalarLike) -> tuple[AttitudeState, Vector3]:
        """One IMU period: ``(state, c)``, ``c = s k_P w_mes`` the body rate (rad/s) by which the
        update corrected the attitude beyond the gyro."""
        R_hat, b_hat, _, x, v, t = state
        s = 1.0 + (self.boost - 1.0) * jnp.exp(-t / self.boost_time)
        w_mes = self.correction(R_hat, measurements)
        rate = measurements.gyro - b_hat
        c = (s * self.k_P) * w_mes
        R_hat = matmul(R_hat, expm_so3(dt * (rate + c)))
        b_hat = b_hat - (dt * s * s * self.k_I) * w_mes
        return (R_hat, b_hat, measurements.gyro - b_hat, x, v, t + dt), c

    def update(self, state: AttitudeState, measurements: Measurements, dt: ScalarLike) -> AttitudeState:
        return self.step(state, measurements, dt)[0]

    def estimate(self, state: AttitudeState) -> State:
        R_hat, _, w_hat, x, v, _ = state
        return State(x, v, R_hat, w_hat)

    def bias(self, state: AttitudeState) -> Vector3:
        """The gyro bias estimate ``bh``."""
        return state[1]

r"""Onboard sensors: an IMU (gyroscope and accelerometer), a magnetometer and a position sensor.

What a real vehicle measures instead of its state (the paper's Sec. V point 6 and its conclusion
leave the controller's robustness to measurement errors, and the observers that the two-stage
architecture accommodates, open). Every sensor is seeded and sampled at its own rate; its noise is
white, of zero mean and the given variance: at IMU sample ``n`` the Threefry-2x32 hash of the
counters ``(n, 0), (n, 1), ...`` under the sensors' key gives the gyroscope's, the
accelerometer's, the magnetometer's and the position sensor's noise (three words each, in that
order; the last two used only at their own samples) and the gyro bias walk's (three more, when it
walks), so a run is a deterministic function of its key whatever the step size. The draws are uniform (variance matched: ``sigma`` is the standard
deviation), not Gaussian: the paper's own noise model is bounded and uniform, a filter's error
covariance depends only on the noise's covariance, and a uniform draw is one 32-bit word with
no inverse error function (a Gaussian draw made the sensors cost several times the controller
in the native loop).

Models (``e3`` points down, gravity is ``g e3``, as in eq. 1)
---------------------------------------------------------------
Gyroscope
    ``w_y = w + b + b_w(n) + sigma_g n``, a constant bias ``b``, a bias random walk
    ``b_w(n+1) = b_w(n) + sigma_b sqrt(T) n'`` and white noise of density ``sigma_g``
    (rad/s/sqrt(Hz)): per sample of period ``T`` the standard deviation is ``sigma_g / sqrt(T)``.
Accelerometer
    The specific force ``a_y = R^T (v' - g e3) + b_a + sigma_a n / sqrt(T)`` (m/s^2); with the
    plant of eq. (1) ``R^T (v' - g e3) = (-u e3 + R^T F) / m`` (``F`` the disturbance force).
    It is read at the end of each IMU period with the thrust and disturbance of the plant step
    that ends there (the force in effect just before the next command, as a real IMU sees it).
Magnetometer
    The body-frame direction ``R^T m0 + sigma_m n`` of a fixed inertial field ``m0`` (unit vector;
    ``sigma_m`` per sample, in units of the field). ``m0`` must not be parallel to gravity: the
    heading would then be unobservable.
Position sensor (motion capture or GPS)
    ``x(t_n - L) + sigma_p n`` (m) at its own rate, with a latency ``L`` that is a whole number
    of its periods (a frame or a fix is delivered one or more periods after it was taken).

The IMU rate sets the estimator's update rate; the magnetometer and position sensor periods must
be whole multiples of the IMU period, and the IMU period a whole number of plant steps
(:meth:`Sensors.periods`).

Default values
--------------
IMU: InvenSense MPU-9250 product specification (rev. 1.1, 2016), Table 1-2: gyro rate noise
spectral density 0.01 deg/s/sqrt(Hz) (1.75e-4 rad/s/sqrt(Hz)), accelerometer noise power spectral
density 300 ug/sqrt(Hz) (2.94e-3 m/s^2/sqrt(Hz)); its AK8963 magnetometer at 100 Hz, noise about
1 % of the Earth's field. Motion capture: OptiTrack and Vicon report sub-millimetre residuals
(0.1-1 mm; default 0.5 mm at 100 Hz, 10 ms latency). GPS: u-blox M8 horizontal accuracy about
2.5 m CEP (default 1.5 m standard deviation at 10 Hz, one fix of latency).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.random import threefry_2x32
from jaxtyping import Array, ArrayLike, DTypeLike, Float, Int, PRNGKeyArray

from vtolpc.geometry.linalg import tmatvec
from vtolpc.geometry.types import ScalarLike, Vector3, Vector3Like
from vtolpc.model.vehicle import State
from vtolpc.validation import finite_vector

__all__ = [
    "Gyroscope",
    "Accelerometer",
    "Magnetometer",
    "PositionSensor",
    "Sensors",
    "SensorPeriods",
    "Measurements",
    "MPU9250_GYRO_DENSITY",
    "MPU9250_ACCEL_DENSITY",
]

MPU9250_GYRO_DENSITY = math.radians(0.01)  # rad/s/sqrt(Hz), MPU-9250 Table 1
MPU9250_ACCEL_DENSITY = 300e-6 * 9.80665  # m/s^2/sqrt(Hz), MPU-9250 Table 2
_ZERO3 = np.zeros(3)
_E3 = np.array([0.0, 0.0, 1.0])
# The inertial field of the default magnetometer: 60 degrees of inclination below the horizon
# along the x axis (north), a mid-latitude field.
_DEFAULT_FIELD = (0.5, 0.0, math.sqrt(3.0) / 2.0)
_PARALLEL_TOL = 1e-3  # |m0 x e3| below which the heading is unobservable


def _nonnegative(value: float, name: str) -> Float[Array, ""]:
    a = float(value)
    if not (math.isfinite(a) and a >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}; noise levels cannot be negative.")
    return jnp.asarray(a)


def _rate(value: float, name: str) -> float:
    r = float(value)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"{name} must be a finite rate in Hz > 0, got {value!r}.")
    return r


_UNIT_UNIFORM = math.sqrt(3.0) * 2.0**-31  # a uint32 word to a uniform of unit variance


def _normals(key: PRNGKeyArray, index: Int[ArrayLike, ""], n: int, dtype: DTypeLike) -> Float[Array, " n"]:
    """``n`` independent draws of zero mean and unit variance for IMU sample ``index``: uniform on
    ``[-sqrt 3, sqrt 3)`` from one 32-bit word each (see the module docstring for why not Gaussian).

    The words are those of the Threefry-2x32 hash under ``key`` of the counters ``(index, j)``,
    ``j = 0, 1, ...``, two per hash: ``ceil(n / 2)`` hashes, where ``jax.random.bits`` of
    ``fold_in(key, index)`` would spend one to derive the key and one per word."""
    half = -(-n // 2)
    counts = jnp.concatenate(
        [jnp.broadcast_to(jnp.asarray(index).astype(jnp.uint32), (half,)), jnp.arange(half, dtype=jnp.uint32)]
    )
    bits = threefry_2x32(jax.random.key_data(key), counts)[:n]
    return bits.astype(dtype) * _UNIT_UNIFORM - math.sqrt(3.0)


class Measurements(NamedTuple):
    """One IMU period's readings, what an estimator's ``update`` receives.

    Attributes
    ----------
    gyro, accel : (3,) the IMU's angular velocity (rad/s) and specific force (m/s^2), body frame.
    mag : (3,) the magnetometer's latest reading (held between its samples), body frame.
    position : (3,) the position sensor's latest reading (m).
    position_fresh : bool, whether ``position`` is new at this period (a correction is due).
    truth : State, the true state (what only the ground-truth estimator reads).
    field : (3,) the magnetometer's inertial field direction ``m0`` (unit).
    attitude : (3, 3) an attitude estimate supplied by a preceding estimator, or ``None``.
    accel_error : (3,) an estimate of the error ``(R - Rh) a_y`` of the rotated accelerometer
        (inertial), supplied to the attitude filter by a position filter, or ``None``.
    attitude_correction : (3,) the body rate (rad/s) by which the attitude filter corrected ``Rh``
        beyond the gyro in this period, supplied to a following position filter, or ``None``.
    """

    gyro: Any
    accel: Any
    mag: Any
    position: Any
    position_fresh: Any
    truth: Any
    field: Any
    attitude: Any = None
    accel_error: Any = None
    attitude_correction: Any = None


SensorState = tuple[Vector3, Vector3, Float[Array, "latency+1 3"], Vector3]
"""The sensors' state (:meth:`Sensors.start`): the gyro bias walk, the held magnetometer reading, the
positions taken but not yet delivered (oldest first) and the held position reading."""


class SensorPeriods(NamedTuple):
    """The sensors' periods in plant steps (static: they shape the loop)."""

    imu: int
    mag: int
    position: int
    latency: int  # the position sensor's latency, in its own periods


class Gyroscope(eqx.Module):
    """Rate gyroscope: white noise of ``noise_density`` (rad/s/sqrt(Hz)), a constant ``bias``
    (rad/s) and a bias random walk of ``bias_walk`` (rad/s^2/sqrt(Hz)); see the module docstring."""

    noise_density: jnp.ndarray
    bias: jnp.ndarray
    bias_walk: jnp.ndarray
    walks: bool = eqx.field(static=True)  # bias_walk > 0: the walk is drawn (else it costs nothing)

    def __init__(self, noise_density: float = MPU9250_GYRO_DENSITY, bias: Vector3Like = _ZERO3, bias_walk: float = 0.0):
        self.noise_density = _nonnegative(noise_density, "Gyroscope noise_density")
        self.bias = jnp.asarray(finite_vector(bias, "Gyroscope bias"))
        self.bias_walk = _nonnegative(bias_walk, "Gyroscope bias_walk")
        self.walks = bool(self.bias_walk > 0)


class Accelerometer(eqx.Module):
    """Accelerometer: white noise of ``noise_density`` (m/s^2/sqrt(Hz)) and a constant ``bias`` (m/s^2)."""

    noise_density: jnp.ndarray
    bias: jnp.ndarray

    def __init__(self, noise_density: float = MPU9250_ACCEL_DENSITY, bias: Vector3Like = _ZERO3):
        self.noise_density = _nonnegative(noise_density, "Accelerometer noise_density")
        self.bias = jnp.asarray(finite_vector(bias, "Accelerometer bias"))


class Magnetometer(eqx.Module):
    """Magnetometer: the body-frame direction of the inertial unit field ``field`` (normalised),
    white noise of standard deviation ``noise`` per sample (units of the field), at ``rate`` Hz."""

    field: jnp.ndarray
    noise: jnp.ndarray
    rate: float = eqx.field(static=True)

    def __init__(self, field: Vector3Like = _DEFAULT_FIELD, noise: float = 0.01, rate: float = 100.0):
        m = finite_vector(field, "Magnetometer field")
        n = np.linalg.norm(m)
        if n == 0 or np.linalg.norm(np.cross(m / n, _E3)) < _PARALLEL_TOL:
            raise ValueError(
                f"Magnetometer field {m.tolist()} is parallel to gravity (e3): the heading is unobservable; "
                "give a field with a horizontal component, e.g. (0.5, 0, 0.866)."
            )
        self.field = jnp.asarray(m / n)
        self.noise = _nonnegative(noise, "Magnetometer noise")
        self.rate = _rate(rate, "Magnetometer rate")


class PositionSensor(eqx.Module):
    """Position sensor: ``x(t - latency)`` plus white noise of standard deviation ``noise`` (m) per
    sample, at ``rate`` Hz; ``latency`` (s) a whole number of periods. :meth:`mocap` and
    :meth:`gps` give documented defaults."""

    noise: jnp.ndarray
    rate: float = eqx.field(static=True)
    latency: float = eqx.field(static=True)

    def __init__(self, noise: float = 5e-4, rate: float = 100.0, latency: float = 0.0):
        self.noise = _nonnegative(noise, "PositionSensor noise")
        self.rate = _rate(rate, "PositionSensor rate")
        lat = float(latency)
        if not (math.isfinite(lat) and lat >= 0):
            raise ValueError(f"PositionSensor latency must be a finite time >= 0 s, got {latency!r}.")
        m = round(lat * self.rate)
        if abs(m - lat * self.rate) > 1e-9 * max(1.0, m):
            raise ValueError(
                f"PositionSensor latency = {lat:g} s must be a whole number of its periods 1/{self.rate:g} Hz "
                f"(e.g. {max(m, 1) / self.rate:g} s)."
            )
        self.latency = lat

    @classmethod
    def mocap(cls, noise: float = 5e-4, rate: float = 100.0, latency: float = 0.01) -> PositionSensor:
        """Motion capture (OptiTrack / Vicon class: 0.1-1 mm, 100 Hz, one frame of latency)."""
        return cls(noise, rate, latency)

    @classmethod
    def gps(cls, noise: float = 1.5, rate: float = 10.0, latency: float = 0.1) -> PositionSensor:
        """A u-blox class GPS receiver (about 1-2 m, 10 Hz, one fix of latency)."""
        return cls(noise, rate, latency)

    @property
    def latency_periods(self) -> int:
        return round(self.latency * self.rate)


def _steps(period: float, dt: float, what: str, unit_name: str) -> int:
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * period:
        raise ValueError(
            f"{what} period {period:g} s must be a whole number of {unit_name} ({dt:g} s); "
            f"choose a rate that divides 1/{dt:g} s."
        )
    return int(n)


class Sensors(eqx.Module):
    """The sensor suite of one vehicle: an IMU at ``imu_rate`` Hz (gyroscope and accelerometer),
    a magnetometer and a position sensor (see the module docstring)."""

    gyro: Gyroscope
    accel: Accelerometer
    mag: Magnetometer
    position: PositionSensor
    imu_rate: float = eqx.field(static=True)

    def __init__(
        self,
        gyro: Gyroscope | None = None,
        accel: Accelerometer | None = None,
        mag: Magnetometer | None = None,
        position: PositionSensor | None = None,
        imu_rate: float = 1000.0,
    ):
        parts: tuple[tuple[str, eqx.Module | None, type], ...] = (
            ("gyro", gyro, Gyroscope),
            ("accel", accel, Accelerometer),
            ("mag", mag, Magnetometer),
        )
        parts += (("position", position, PositionSensor),)
        for name, obj, cls in parts:
            if obj is not None and not isinstance(obj, cls):
                raise TypeError(f"Sensors {name} must be a {cls.__name__}, got {type(obj).__name__}.")
        self.gyro = Gyroscope() if gyro is None else gyro
        self.accel = Accelerometer() if accel is None else accel
        self.mag = Magnetometer() if mag is None else mag
        self.position = PositionSensor() if position is None else position
        self.imu_rate = _rate(imu_rate, "Sensors imu_rate")

    def periods(self, dt: float, t_final: float) -> SensorPeriods:
        """The periods in plant steps of ``dt`` (validated: whole numbers, the magnetometer's and
        the position sensor's whole multiples of the IMU's, the latency shorter than ``t_final``)."""
        imu = _steps(1.0 / self.imu_rate, dt, "Sensors imu_rate", "plant steps dt")
        imu_period = imu * dt
        mag = imu * _steps(1.0 / self.mag.rate, imu_period, "Magnetometer rate", "IMU periods")
        pos = imu * _steps(1.0 / self.position.rate, imu_period, "PositionSensor rate", "IMU periods")
        if self.position.latency >= t_final:
            raise ValueError(
                f"PositionSensor latency = {self.position.latency:g} s must be shorter than the run "
                f"(t_final = {t_final:g} s); shorten the latency or lengthen the run."
            )
        return SensorPeriods(imu, mag, pos, self.position.latency_periods)

    def start(self, truth: State, periods: SensorPeriods) -> SensorState:
        """The sensors' state at ``t = 0``: the gyro bias walk (zero), the held magnetometer reading
        (noise-free) and the true positions the position sensor has taken but not yet delivered."""
        mag = tmatvec(truth.R, self.mag.field)
        buffer = jnp.broadcast_to(truth.x, (periods.latency + 1, 3))
        return (jnp.zeros_like(truth.x), mag, buffer, truth.x)

    def true_bias(self, state: SensorState) -> Vector3:
        """The gyroscope's total bias (constant plus walk) in the sensor state ``state``."""
        return self.gyro.bias + state[0]

    def read(
        self,
        state: SensorState,
        k: Int[ArrayLike, ""],
        truth: State,
        specific_force: Vector3,
        dt: ScalarLike,
        key: PRNGKeyArray,
        periods: SensorPeriods,
    ) -> tuple[SensorState, Measurements]:
        """The readings at plant step ``k`` (an IMU sample instant): ``(state, Measurements)``.

        ``specific_force`` is the true ``R^T (v' - g e3)``, ``dt`` the plant step (s), ``key``
        the sensors' stream.
        """
        walk, mag_held, buffer, pos_held = state
        period = dt * periods.imu
        root = 1.0 / jnp.sqrt(period)
        n = k // periods.imu
        z = _normals(key, n, 15 if self.gyro.walks else 12, truth.x.dtype)
        if self.gyro.walks:
            walk = walk + (self.gyro.bias_walk * jnp.sqrt(period)) * z[12:15]
        gyro = truth.w + self.gyro.bias + walk + (self.gyro.noise_density * root) * z[0:3]
        accel = specific_force + self.accel.bias + (self.accel.noise_density * root) * z[3:6]
        mag_fresh = k % periods.mag == 0
        mag_new = tmatvec(truth.R, self.mag.field) + self.mag.noise * z[6:9]
        mag = jnp.where(mag_fresh, mag_new, mag_held)
        fresh = k % periods.position == 0
        shifted = jnp.concatenate([buffer[1:], truth.x[None]], axis=0)
        buffer = jnp.where(fresh, shifted, buffer)
        pos_new = buffer[0] + self.position.noise * z[9:12]
        position = jnp.where(fresh, pos_new, pos_held)
        meas = Measurements(gyro, accel, mag, position, fresh, truth, self.mag.field)
        return (walk, mag, buffer, position), meas

"""Plant disturbances and the measurement model (the disturbed case of the paper's Sec. VII).

Plant disturbances
------------------
A disturbance adds a force ``F`` (N, **inertial** frame) and a torque ``M`` (N m, **body** frame)
to the plant of eq. (1)-(2)::

    m v' = m g e3 - u R e3 + F,        J w' + w x J w = tau + M

Every disturbance is an equinox module with two pure methods:

``hold(t, key)``
    Piecewise-constant values, evaluated once per plant step at the step's start time ``t``
    (e.g. the random samples). All four Runge-Kutta stages of a step therefore see the same
    value, and the value is a deterministic function of ``(t, key)``.
``__call__(t, state, held) -> (F, M)``
    The force and torque at the stage time ``t`` and the plant state (true, not measured).

Random values are indexed by ``n = floor(t * rate + 1e-6)`` (a time within ``1e-6`` sample
periods before a sample instant counts as that instant, which absorbs the rounding of ``k dt``)
and drawn from ``fold_in(key, n)``: the same key gives the same values whatever the step size
or control mode. :class:`Sum` gives its ``i``-th term the stream ``fold_in(key, i)``.

Measurement model
-----------------
:class:`MeasurementNoise`: the controller sees ``(x + n_x, v + n_v, R Rpy(n_r, n_p, n_y),
w + n_w + b)``: a body-frame attitude perturbation by random roll, pitch and yaw (each bounded,
uniform in ``[-a_i, a_i]``, as in the paper), bounded gyro noise ``n_w`` plus a constant bias
``b``, and bounded position and velocity noise. Samples are piecewise constant at the
controller's rate (digital control: once per control sample; continuous control: at
``rate`` Hz, default 1000 Hz, indexed from each plant step's start time, so every RK stage of a
step sees the same measurement error). See :func:`vtolpc.simulate`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, DTypeLike, Float, Int, PRNGKeyArray, PyTree

from vtolpc.geometry.linalg import matmul
from vtolpc.geometry.types import Matrix3, ScalarLike, Vector3, Vector3Like
from vtolpc.model.vehicle import State
from vtolpc.validation import check_choice

__all__ = [
    "AbstractDisturbance",
    "RandomDisturbance",
    "ConstantDisturbance",
    "StepDisturbance",
    "SinusoidalGust",
    "FunctionDisturbance",
    "Sum",
    "MeasurementNoise",
    "uniform_ball",
    "uniform_box",
    "sample_index",
]

_INDEX_EPS = 1e-6
_ZERO3 = np.zeros(3)


def sample_index(t: ScalarLike, rate: ScalarLike) -> Int[Array, ""]:
    """Index ``floor(t * rate + 1e-6)`` of the piecewise-constant sample holding at time ``t``."""
    return jnp.floor(t * rate + _INDEX_EPS).astype(jnp.int32)


def uniform_ball(key: PRNGKeyArray, radius: ScalarLike) -> Vector3:
    """A point drawn uniformly from the ball ``|p| <= radius`` in R^3 (per-component variance ``radius^2/5``)."""
    dtype = _float_dtype(radius)
    k1, k2 = jax.random.split(key)
    d = jax.random.normal(k1, (3,), dtype)
    d = d / jnp.sqrt(jnp.sum(d * d))
    return ((radius * jax.random.uniform(k2, (), dtype) ** (1.0 / 3.0)) * d).astype(dtype)


def uniform_box(key: PRNGKeyArray, half_width: float | Vector3Like) -> Vector3:
    """A point drawn uniformly from the box ``|p_i| <= half_width_i`` (variance ``half_width^2/3``)."""
    dtype = _float_dtype(half_width)
    return (jax.random.uniform(key, (3,), dtype, minval=-1.0, maxval=1.0) * half_width).astype(dtype)


def _float_dtype(a: ArrayLike) -> DTypeLike:
    """The dtype of a draw: that of its bound, in which the draw is made (32 random bits for a
    float32 sample, 64 for float64), so that a float32 run draws in float32 throughout."""
    dt = jnp.result_type(a)
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.float64


def _bound(value: ArrayLike, name: str, shape: tuple[int, ...] = ()) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if shape == (3,) and a.shape == ():
        a = np.full(3, float(a))
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape or 'scalar'}, got {a.shape}.")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {a.tolist()}.")
    return a


def _vector(value: Vector3Like, name: str) -> Float[np.ndarray, " 3"]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector, got {np.asarray(value).tolist()}.")
    return a


_SHAPES = ("ball", "box")  # where a bounded random sample lies: the ball |n| <= b or the box |n_i| <= b


def _rate(value: float, name: str) -> float:
    r = float(value)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"{name} must be a finite rate in Hz > 0, got {value!r}.")
    return r


def _sample(key: PRNGKeyArray, bound: ArrayLike, shape: str) -> Vector3:
    return uniform_ball(key, bound) if shape == "ball" else uniform_box(key, bound)


class AbstractDisturbance(eqx.Module):
    """Interface: ``hold(t, key)`` once per plant step, ``__call__(t, state, held) -> (F, M)``."""

    def hold(self, t: ScalarLike, key: PRNGKeyArray) -> PyTree:
        """Piecewise-constant values at a plant step starting at ``t`` (default: none)."""
        return ()

    @abc.abstractmethod
    def __call__(self, t: ScalarLike, state: State, held: PyTree) -> tuple[Vector3, Vector3]:
        """Force (inertial, N) and torque (body, N m) at time ``t``."""


class RandomDisturbance(AbstractDisturbance):
    """Bounded random force and torque, resampled at ``rate`` Hz and held (piecewise constant).

    Parameters
    ----------
    force_bound, torque_bound : float
        ``|F| <= force_bound`` (N) and ``|M| <= torque_bound`` (N m) for ``shape="ball"``
        (uniform in the ball), or per component for ``shape="box"``.
    rate : float
        Resampling rate, Hz. The sample is read at each plant step's start, so a rate above
        ``1/dt`` resamples only once per step; choose ``1/rate`` a multiple of ``dt`` for jumps at
        step boundaries (the paper's disturbed case: 1 kHz with ``dt`` = 1 ms).
    shape : {"ball", "box"}
    """

    force_bound: jnp.ndarray
    torque_bound: jnp.ndarray
    rate: float = eqx.field(static=True)
    shape: str = eqx.field(static=True)

    def __init__(
        self,
        force_bound: float = 0.0,
        torque_bound: float = 0.0,
        rate: float = 1000.0,
        shape: Literal["ball", "box"] = "ball",
    ):
        self.force_bound = jnp.asarray(_bound(force_bound, "RandomDisturbance force_bound"))
        self.torque_bound = jnp.asarray(_bound(torque_bound, "RandomDisturbance torque_bound"))
        self.rate = _rate(rate, "RandomDisturbance rate")
        self.shape = check_choice("RandomDisturbance shape", shape, _SHAPES)

    def hold(self, t: ScalarLike, key: PRNGKeyArray) -> tuple[Vector3, Vector3]:
        k = jax.random.fold_in(key, sample_index(t, self.rate))
        kf, km = jax.random.split(k)
        return _sample(kf, self.force_bound, self.shape), _sample(km, self.torque_bound, self.shape)

    def __call__(self, t: ScalarLike, state: State, held: tuple[Vector3, Vector3]) -> tuple[Vector3, Vector3]:
        return held


class ConstantDisturbance(AbstractDisturbance):
    """A constant force (inertial, N) and torque (body, N m)."""

    force: jnp.ndarray
    torque: jnp.ndarray

    def __init__(self, force: Vector3Like = _ZERO3, torque: Vector3Like = _ZERO3):
        self.force = jnp.asarray(_vector(force, "ConstantDisturbance force"))
        self.torque = jnp.asarray(_vector(torque, "ConstantDisturbance torque"))

    def __call__(self, t: ScalarLike, state: State, held: PyTree) -> tuple[Vector3, Vector3]:
        return self.force, self.torque


class StepDisturbance(AbstractDisturbance):
    """Zero before ``time`` (s), then ``force`` / ``torque``; switches at the first plant step
    starting at or after ``time`` (the value is held over each step)."""

    time: jnp.ndarray
    force: jnp.ndarray
    torque: jnp.ndarray

    def __init__(self, time: float, force: Vector3Like = _ZERO3, torque: Vector3Like = _ZERO3):
        t = float(time)
        if not np.isfinite(t) or t < 0:
            raise ValueError(f"StepDisturbance time must be a finite time >= 0 s, got {time!r}.")
        self.time = jnp.asarray(t)
        self.force = jnp.asarray(_vector(force, "StepDisturbance force"))
        self.torque = jnp.asarray(_vector(torque, "StepDisturbance torque"))

    def hold(self, t: ScalarLike, key: PRNGKeyArray) -> Float[Array, ""]:
        return jnp.where(t >= self.time - 1e-9, 1.0, 0.0)

    def __call__(self, t: ScalarLike, state: State, held: Float[Array, ""]) -> tuple[Vector3, Vector3]:
        return held * self.force, held * self.torque


class SinusoidalGust(AbstractDisturbance):
    """``F = amplitude sin(2 pi frequency t + phase) direction`` (inertial force), and likewise
    a torque ``torque_amplitude sin(...) torque_axis`` (body); directions are normalised."""

    amplitude: jnp.ndarray
    frequency: jnp.ndarray
    phase: jnp.ndarray
    direction: jnp.ndarray
    torque_amplitude: jnp.ndarray
    torque_axis: jnp.ndarray

    def __init__(
        self,
        amplitude: float,
        frequency: float,
        phase: float = 0.0,
        direction: Vector3Like = (1.0, 0.0, 0.0),
        torque_amplitude: float = 0.0,
        torque_axis: Vector3Like = (0.0, 0.0, 1.0),
    ):
        amp = _bound(amplitude, "SinusoidalGust amplitude")
        tamp = _bound(torque_amplitude, "SinusoidalGust torque_amplitude")
        f = float(frequency)
        if not np.isfinite(f) or f < 0:
            raise ValueError(f"SinusoidalGust frequency must be finite and >= 0 Hz, got {frequency!r}.")
        ph = float(phase)
        if not np.isfinite(ph):
            raise ValueError(f"SinusoidalGust phase must be finite, got {phase!r}.")
        vecs = []
        for name, d in (("direction", direction), ("torque_axis", torque_axis)):
            d = _vector(d, f"SinusoidalGust {name}")
            n = np.linalg.norm(d)
            if n == 0:
                raise ValueError(f"SinusoidalGust {name} must be a non-zero vector.")
            vecs.append(d / n)
        self.amplitude, self.frequency, self.phase = jnp.asarray(amp), jnp.asarray(f), jnp.asarray(ph)
        self.direction, self.torque_axis = jnp.asarray(vecs[0]), jnp.asarray(vecs[1])
        self.torque_amplitude = jnp.asarray(tamp)

    def __call__(self, t: ScalarLike, state: State, held: PyTree) -> tuple[Vector3, Vector3]:
        s = jnp.sin(2.0 * np.pi * self.frequency * t + self.phase)
        return (self.amplitude * s) * self.direction, (self.torque_amplitude * s) * self.torque_axis


class FunctionDisturbance(AbstractDisturbance):
    """A user function ``fn(t, state) -> (force, torque)``, traceable by JAX (``jnp`` operations).

    It is evaluated at every Runge-Kutta stage with the true plant state; the function is a
    static field, so a new function compiles a new simulator.
    """

    fn: Callable = eqx.field(static=True)

    def __init__(self, fn: Callable[[Any, State], tuple[Vector3Like, Vector3Like]]):
        if not callable(fn):
            raise TypeError(
                f"FunctionDisturbance needs a callable (t, state) -> (force, torque), got {type(fn).__name__}."
            )
        self.fn = fn

    def __call__(self, t: ScalarLike, state: State, held: PyTree) -> tuple[Vector3, Vector3]:
        f, m = self.fn(t, state)
        return jnp.broadcast_to(jnp.asarray(f, float), (3,)), jnp.broadcast_to(jnp.asarray(m, float), (3,))


class Sum(AbstractDisturbance):
    """The sum of several disturbances; term ``i`` draws from the stream ``fold_in(key, i)``."""

    terms: tuple

    def __init__(self, *terms: AbstractDisturbance | Sequence[AbstractDisturbance]):
        if len(terms) == 1 and isinstance(terms[0], (list, tuple)):
            terms = tuple(terms[0])
        for i, d in enumerate(terms):
            if not isinstance(d, AbstractDisturbance):
                raise TypeError(f"Sum term {i} must be an AbstractDisturbance, got {type(d).__name__}.")
        self.terms = tuple(terms)

    def hold(self, t: ScalarLike, key: PRNGKeyArray) -> tuple[PyTree, ...]:
        return tuple(d.hold(t, jax.random.fold_in(key, i)) for i, d in enumerate(self.terms))

    def __call__(self, t: ScalarLike, state: State, held: tuple[PyTree, ...]) -> tuple[Vector3, Vector3]:
        F, M = jnp.zeros(3), jnp.zeros(3)
        for d, h in zip(self.terms, held):
            f, m = d(t, state, h)
            F, M = F + f, M + m
        return F, M


# ----------------------------------------------------------------------------- measurement
def _rpy_matrix(rpy: Vector3) -> Matrix3:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` written elementwise (fuses inside the simulator)."""
    cr, cp, cy = jnp.cos(rpy[0]), jnp.cos(rpy[1]), jnp.cos(rpy[2])
    sr, sp, sy = jnp.sin(rpy[0]), jnp.sin(rpy[1]), jnp.sin(rpy[2])
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]),
            jnp.stack([-sp, cp * sr, cp * cr]),
        ]
    )


class MeasurementNoise(eqx.Module):
    """What the controller measures: ``(x + n_x, v + n_v, R Rpy(n_rpy), w + n_w + gyro_bias)``.

    Parameters
    ----------
    attitude_bound : float or (3,)
        Bounds (rad) of the random roll, pitch and yaw perturbing the measured attitude, each
        uniform in ``[-a_i, a_i]``; the perturbation is applied in the body frame
        (``R_meas = R Rz(yaw) Ry(pitch) Rx(roll)``).
    gyro_bound : float
        Bound of the gyro noise (rad/s): ``|n_w| <= gyro_bound`` (``gyro_shape="ball"``) or per axis ("box").
    gyro_bias : (3,)
        Constant gyro bias (rad/s).
    position_bound, velocity_bound : float
        Bounds (m, m/s) of the position and velocity noise (uniform in the ball).
    rate : float, optional
        Resampling rate (Hz) under continuous control (default 1000 Hz); under digital control the
        noise is resampled at every control sample and ``rate`` is ignored.
    gyro_shape : {"ball", "box"}

    The four sources draw from independent streams ``fold_in(key, i)``, ``i = 0..3`` (attitude,
    gyro, position, velocity), each then ``fold_in(., n)`` for sample ``n``.
    """

    attitude_bound: jnp.ndarray
    gyro_bound: jnp.ndarray
    gyro_bias: jnp.ndarray
    position_bound: jnp.ndarray
    velocity_bound: jnp.ndarray
    rate: float | None = eqx.field(static=True)
    gyro_shape: str = eqx.field(static=True)

    def __init__(
        self,
        attitude_bound: float | Vector3Like = 0.0,
        gyro_bound: float = 0.0,
        gyro_bias: Vector3Like = _ZERO3,
        position_bound: float = 0.0,
        velocity_bound: float = 0.0,
        rate: float | None = None,
        gyro_shape: Literal["ball", "box"] = "ball",
    ):
        a = _bound(attitude_bound, "MeasurementNoise attitude_bound", (3,))
        if np.any(a >= np.pi):
            raise ValueError(f"MeasurementNoise attitude_bound must be < pi rad per angle, got {a.tolist()}.")
        self.attitude_bound = jnp.asarray(a)
        self.gyro_bound = jnp.asarray(_bound(gyro_bound, "MeasurementNoise gyro_bound"))
        self.gyro_bias = jnp.asarray(_vector(gyro_bias, "MeasurementNoise gyro_bias"))
        self.position_bound = jnp.asarray(_bound(position_bound, "MeasurementNoise position_bound"))
        self.velocity_bound = jnp.asarray(_bound(velocity_bound, "MeasurementNoise velocity_bound"))
        self.rate = None if rate is None else _rate(rate, "MeasurementNoise rate")
        self.gyro_shape = check_choice("MeasurementNoise gyro_shape", gyro_shape, _SHAPES)

    @property
    def is_zero(self) -> bool:
        """Whether every bound and the bias are zero (the model is then off: ``simulate`` skips it)."""
        return all(
            not np.any(np.asarray(a))
            for a in (self.attitude_bound, self.gyro_bound, self.gyro_bias, self.position_bound, self.velocity_bound)
        )

    def sample(self, index: Int[ArrayLike, ""], key: PRNGKeyArray) -> tuple[Vector3, Vector3, Vector3, Vector3]:
        """Noise of sample ``index``: ``(n_x, n_v, rpy, n_w)`` (the bias is added by :meth:`apply`)."""
        ks = [jax.random.fold_in(jax.random.fold_in(key, i), index) for i in range(4)]
        rpy = uniform_box(ks[0], self.attitude_bound)
        n_w = _sample(ks[1], self.gyro_bound, self.gyro_shape)
        return uniform_ball(ks[2], self.position_bound), uniform_ball(ks[3], self.velocity_bound), rpy, n_w

    def apply(self, state: State, noise: tuple[Vector3, Vector3, Vector3, Vector3]) -> State:
        """The measured state for a true ``state`` and a sample of :meth:`sample`."""
        n_x, n_v, rpy, n_w = noise
        x, v, R, w = state
        return State(x + n_x, v + n_v, matmul(R, _rpy_matrix(rpy)), w + n_w + self.gyro_bias)

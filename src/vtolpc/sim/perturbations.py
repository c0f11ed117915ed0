"""Validation of a run's perturbation arguments (disturbance, sensor noise, actuator, delay, seed).

The models are :mod:`vtolpc.model.disturbances` and :mod:`vtolpc.model.actuators`; how the loop
applies them is :mod:`vtolpc.sim.loop`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.model.actuators import QuadrotorMixer, ThrustTorqueLimits
from vtolpc.model.disturbances import AbstractDisturbance, MeasurementNoise

__all__ = ["DEFAULT_NOISE_RATE", "active_measurement", "is_perturbed", "check_perturbations"]

DEFAULT_NOISE_RATE = 1000.0  # Hz: measurement resampling under continuous control


def active_measurement(measurement):
    """``measurement``, or ``None`` when all its bounds and its bias are zero (the controller then
    sees the true state: the unperturbed loop runs)."""
    if isinstance(measurement, MeasurementNoise) and measurement.is_zero:
        return None
    return measurement


def is_perturbed(disturbance, measurement, actuator, delay) -> bool:
    """Whether any perturbation is on (``measurement`` after :func:`active_measurement`)."""
    return not (disturbance is None and measurement is None and actuator is None and not delay)


def check_perturbations(cfg, plant, disturbance, measurement, actuator, delay, seed, rotor0):
    """Validate the perturbation arguments; returns the root key, the initial rotors (``()``
    without rotor lag) and the measurement rate under continuous control."""
    if disturbance is not None and not isinstance(disturbance, AbstractDisturbance):
        raise TypeError(f"disturbance must be an AbstractDisturbance, got {type(disturbance).__name__}.")
    if measurement is not None and not isinstance(measurement, MeasurementNoise):
        raise TypeError(f"measurement must be a MeasurementNoise, got {type(measurement).__name__}.")
    if actuator is not None and not isinstance(actuator, (QuadrotorMixer, ThrustTorqueLimits)):
        raise TypeError(f"actuator must be a QuadrotorMixer or ThrustTorqueLimits, got {type(actuator).__name__}.")
    if delay and cfg.control != "digital":
        raise ValueError("delay (one-sample measurement delay) applies to control='digital' only.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}.")
    key = jax.random.PRNGKey(int(seed))
    lag = actuator is not None and actuator.time_constant is not None
    if not lag:
        if rotor0 is not None:
            raise ValueError("rotor0 applies only with an actuator that has a time_constant (rotor lag).")
        rotor0 = ()
    elif rotor0 is None:
        rotor0 = actuator.hover_rotors(plant.mass * plant.gravity)
    else:
        rotor0 = jnp.asarray(rotor0, dtype=float)
        if rotor0.shape != (4,) or not bool(jnp.all(jnp.isfinite(rotor0))):
            raise ValueError(f"rotor0 must be 4 finite rotor torques, got {np.asarray(rotor0).tolist()}.")
    rate = DEFAULT_NOISE_RATE if measurement is None or measurement.rate is None else measurement.rate
    return key, rotor0, float(rate)

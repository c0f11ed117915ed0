"""Validation of a run's sensors and estimator (:mod:`vtolpc.model.sensors`, :mod:`vtolpc.estimation`).

How the loop runs them is :mod:`vtolpc.sim.loop` ("Observers in the loop").
"""

from __future__ import annotations

from vtolpc.estimation import AbstractEstimator, PassThrough
from vtolpc.model.sensors import Sensors
from vtolpc.model.vehicle import State, check_state

__all__ = ["check_estimation"]


def check_estimation(cfg, sensors, estimator, measurement, estimate0):
    """``(sensors, estimator, periods, estimate0)`` for the loop, all ``None`` when the controller
    sees the (measured) state: no estimator, or the pass-through one (which is the same loop, bit
    for bit). ``cfg`` is the run's :class:`~vtolpc.sim.config.SimulationConfig`."""
    if estimator is not None and not isinstance(estimator, AbstractEstimator):
        raise TypeError(f"estimator must be an AbstractEstimator, got {type(estimator).__name__}.")
    if sensors is not None and not isinstance(sensors, Sensors):
        raise TypeError(f"sensors must be a Sensors suite, got {type(sensors).__name__}.")
    if estimator is None or isinstance(estimator, PassThrough):
        if estimate0 is not None:
            raise ValueError("estimate0 applies only with an estimator other than the pass-through one.")
        return None, None, None, None
    if sensors is None:
        raise ValueError("estimator needs sensors (vtolpc.model.sensors.Sensors) to read; pass sensors=Sensors().")
    if measurement is not None:
        raise ValueError(
            "measurement noise and an estimator exclude each other: the estimator reads the sensors; "
            "put the errors in sensors (Gyroscope, Accelerometer, ...) instead."
        )
    periods = sensors.periods(cfg.dt, cfg.t_final)
    if estimate0 is not None:
        estimate0 = check_state(State(*estimate0), "estimate0")
    return sensors, estimator, periods, estimate0

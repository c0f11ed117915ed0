"""The estimator interface (the fourth module class of the composition) and the ground-truth estimator.

An estimator turns the sensors' readings (:class:`vtolpc.model.sensors.Measurements`, one IMU
period at a time) into the :class:`~vtolpc.model.vehicle.State` the controller sees: the
composition of Sec. IV (PMPC -> extraction -> AC, eq. 6) is then evaluated on the estimate, and so
are its integral states and the reference angular velocity and acceleration. The paper (Sec. V
point 6 and the conclusion) notes that the two-stage architecture accommodates such observers.

Every estimator is an equinox module with three pure methods:

``init(initial) -> state``
    The estimator's state from an initial estimate ``initial`` (a :class:`State`).
``update(state, measurements, dt) -> state``
    One IMU period of length ``dt`` (s) with its readings.
``estimate(state) -> State``
    What the controller sees.
"""

from __future__ import annotations

import abc

import equinox as eqx
from jaxtyping import PyTree

from vtolpc.geometry.types import ScalarLike
from vtolpc.model.sensors import Measurements
from vtolpc.model.vehicle import State

__all__ = ["AbstractEstimator", "PassThrough"]


class AbstractEstimator(eqx.Module):
    """Interface of a state estimator (see the module docstring)."""

    @abc.abstractmethod
    def init(self, initial: State) -> PyTree:
        """The estimator's state from the initial estimate ``initial``."""

    @abc.abstractmethod
    def update(self, state: PyTree, measurements: Measurements, dt: ScalarLike) -> PyTree:
        """The state after one IMU period ``dt`` (s) with ``measurements``."""

    @abc.abstractmethod
    def estimate(self, state: PyTree) -> State:
        """The state estimate ``(x, v, R, w)`` the controller sees."""


class PassThrough(AbstractEstimator):
    """The ground-truth estimator: the estimate is the true state.

    In the closed loop it stands for no estimator at all: the controller sees the state (or the
    measurement model's noisy state, :class:`~vtolpc.model.disturbances.MeasurementNoise`) exactly
    as without one, so the loop and its results are unchanged, bit for bit.
    """

    def init(self, initial: State) -> State:
        return initial

    def update(self, state: State, measurements: Measurements, dt: ScalarLike) -> State:
        return measurements.truth

    def estimate(self, state: State) -> State:
        return state

"""The estimator the controller flies on: the complementary filter's attitude and gyro bias, then
the Kalman filter's position and velocity driven by the accelerometer rotated by that attitude."""

from __future__ import annotations

from vtolpc.estimation.base import AbstractEstimator
from vtolpc.estimation.complementary import AttitudeState, ComplementaryFilter
from vtolpc.estimation.kalman import KalmanState, PositionKalmanFilter
from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.sensors import Measurements
from vtolpc.model.vehicle import State

__all__ = ["Observer"]


class Observer(AbstractEstimator):
    """Attitude by :class:`ComplementaryFilter`, then position by :class:`PositionKalmanFilter`
    (each IMU period: the attitude update first, its new ``Rh`` rotating the accelerometer).

    When the Kalman filter estimates the rotated accelerometer's error ``beta``
    (``accel_error_walk``), the attitude filter reads the tilt from it (the position-aided
    reference direction, :mod:`vtolpc.estimation.complementary`) and the Kalman filter moves
    ``beta`` by the attitude correction (:mod:`vtolpc.estimation.kalman`).

    ``estimate`` is ``(xh, vh, Rh, w_y - bh)``.
    """

    attitude: ComplementaryFilter
    position: PositionKalmanFilter

    def __init__(self, attitude: ComplementaryFilter | None = None, position: PositionKalmanFilter | None = None):
        if attitude is not None and not isinstance(attitude, ComplementaryFilter):
            raise TypeError(f"Observer attitude must be a ComplementaryFilter, got {type(attitude).__name__}.")
        if position is not None and not isinstance(position, PositionKalmanFilter):
            raise TypeError(f"Observer position must be a PositionKalmanFilter, got {type(position).__name__}.")
        self.attitude = ComplementaryFilter() if attitude is None else attitude
        self.position = PositionKalmanFilter() if position is None else position

    def init(self, initial: State) -> tuple[AttitudeState, KalmanState]:
        return (self.attitude.init(initial), self.position.init(initial))

    def update(
        self, state: tuple[AttitudeState, KalmanState], measurements: Measurements, dt: ScalarLike
    ) -> tuple[AttitudeState, KalmanState]:
        aided = measurements._replace(accel_error=self.position.accel_error(state[1]))
        att, c = self.attitude.step(state[0], aided, dt)
        R_hat = self.attitude.estimate(att).R
        pos = self.position.update(state[1], measurements._replace(attitude=R_hat, attitude_correction=c), dt)
        return (att, pos)

    def estimate(self, state: tuple[AttitudeState, KalmanState]) -> State:
        a = self.attitude.estimate(state[0])
        p = self.position.estimate(state[1])
        return State(p.x, p.v, a.R, a.w)

    def bias(self, state: tuple[AttitudeState, KalmanState]) -> Vector3:
        """The gyro bias estimate."""
        return self.attitude.bias(state[0])

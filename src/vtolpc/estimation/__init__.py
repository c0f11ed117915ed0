"""State estimators: what the controller flies on when it sees sensors, not the state.

The fourth module class of the composition (after PMPC, extraction and AC): an estimator maps the
readings of :mod:`vtolpc.model.sensors` to a state estimate (:class:`AbstractEstimator`). The
attitude and gyro bias come from the explicit complementary filter on SO(3) (Mahony, Hamel &
Pflimlin, IEEE TAC 2008), the position and velocity from a Kalman filter driven by the
accelerometer; :class:`PassThrough` is the ground truth. Nothing here simulates: the layer imports
neither :mod:`vtolpc.sim` nor :mod:`vtolpc.engines`.
"""

from __future__ import annotations

from vtolpc.estimation.base import AbstractEstimator, PassThrough
from vtolpc.estimation.cascade import Observer
from vtolpc.estimation.complementary import ComplementaryFilter, expm_so3, mahony_lyapunov
from vtolpc.estimation.kalman import PositionKalmanFilter, spd_2x2

__all__ = [
    "AbstractEstimator",
    "PassThrough",
    "ComplementaryFilter",
    "PositionKalmanFilter",
    "Observer",
    "expm_so3",
    "mahony_lyapunov",
    "spd_2x2",
]

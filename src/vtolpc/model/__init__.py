"""The plant: the VTOL rigid body of the paper's eq. (1), its set point and what acts on it.

:class:`Vehicle` (mass, inertia, gravity) and :class:`State` ``(x, v, R, w)`` with the
rigid-body rates of eq. (1) (``e3`` down), :class:`Target` ``(x*, R*)`` (the set point of the
position control problem, Sec. III), the quadrotor mixer that turns ``(u, tau)`` into rotor
commands, and the force/torque disturbances and measurement noise of the disturbed case of Sec. VII.
"""

from __future__ import annotations

from vtolpc.model.actuators import (
    QuadrotorMixer,
    ThrustTorqueLimits,
)
from vtolpc.model.disturbances import (
    AbstractDisturbance,
    ConstantDisturbance,
    FunctionDisturbance,
    MeasurementNoise,
    RandomDisturbance,
    SinusoidalGust,
    StepDisturbance,
    Sum,
    sample_index,
    uniform_ball,
    uniform_box,
)
from vtolpc.model.target import (
    Target,
)
from vtolpc.model.vehicle import (
    E3,
    State,
    Vehicle,
    check_state,
    rigid_body_rates,
)

__all__ = [
    "Vehicle",
    "State",
    "rigid_body_rates",
    "E3",
    "check_state",
    "Target",
    "QuadrotorMixer",
    "ThrustTorqueLimits",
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

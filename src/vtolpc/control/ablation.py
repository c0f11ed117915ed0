"""An ablation of the eq. (6) composition: the controller without its angular-acceleration
feedforward, what a controller that sets ``wr' = 0`` loses (as the Crazyflie's Lee controller
does; RotorPy's SE3Control ignores it too).

Eq. (6) applies ``tau = tau_d + J Rt^T wr' + (Rt^T wr) x J (Rt^T wr) - ...``: the term
``J Rt^T wr'`` is what keeps the attitude error of eq. (8) a free rigid body when the reference
attitude accelerates. :class:`WithoutAngularAccelerationFeedforward` removes exactly that term
from any composition's torque and changes nothing else; on a set point ``wr' -> 0`` and nothing is
lost at the end, on a turning reference a steady error remains.
"""

from __future__ import annotations

from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.goals import AbstractGoal
from vtolpc.control.state import ControllerState
from vtolpc.geometry.linalg import matvec, tmatvec
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["WithoutAngularAccelerationFeedforward"]


class WithoutAngularAccelerationFeedforward(AbstractController):
    """``inner`` with ``J Rt^T wr'`` removed from its torque (an ablation of eq. 6).

    Parameters
    ----------
    inner : AbstractController
        A composition by eq. (6) (its ``wr_dot`` is the reference angular acceleration); its
        vehicle, goal, state and jump map are this controller's.
    """

    inner: AbstractController
    vehicle: Vehicle
    goal: AbstractGoal

    def __init__(self, inner: AbstractController):
        if not isinstance(inner, AbstractController):
            raise TypeError(
                f"WithoutAngularAccelerationFeedforward inner must be an AbstractController, got {type(inner).__name__}."
            )
        self.inner, self.vehicle, self.goal = inner, inner.vehicle, inner.goal

    @property
    def hybrid(self) -> bool:
        return self.inner.hybrid

    def initial_state(self, state: State | None = None) -> ControllerState:
        return self.inner.initial_state(state)

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        return self.inner.jump(state, z)

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        out = self.inner(state, z)
        return out._replace(torque=out.torque - matvec(self.vehicle.inertia, tmatvec(out.Rt, out.wr_dot)))

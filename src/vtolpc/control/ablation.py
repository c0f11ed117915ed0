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

from vtolpc.control.composition import AbstractController, ControlOutput
from vtolpc.geometry.linalg import matvec, tmatvec
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["WithoutAngularAccelerationFeedforward"]


class WithoutAngularAccelerationFeedforward(AbstractController):
    """``inner`` with ``J Rt^T wr'`` removed from its torque (an ablation of eq. 6).

    Parameters
    ----------
    inner : AbstractController
        A composition by eq. (6) (its ``wr_dot`` is the reference angular acceleration).
    """

    inner: AbstractController
    vehicle: Vehicle
    target: Target

    def __init__(self, inner):
        if not isinstance(inner, AbstractController):
            raise TypeError(
                f"WithoutAngularAccelerationFeedforward inner must be an AbstractController, got {type(inner).__name__}."
            )
        self.inner, self.vehicle, self.target = inner, inner.vehicle, inner.target

    @property
    def integral_dim(self) -> int:
        return self.inner.integral_dim

    @property
    def follows_reference(self) -> bool:
        return self.inner.follows_reference

    def initial_integral_state(self):
        return self.inner.initial_integral_state()

    def initial_integral_state_at(self, state: State):
        return self.inner.initial_integral_state_at(state)

    def __call__(self, state: State, z) -> ControlOutput:
        out = self.inner(state, z)
        return out._replace(torque=out.torque - matvec(self.vehicle.inertia, tmatvec(out.Rt, out.wr_dot)))

    def reference_point(self, t, z):
        return self.inner.reference_point(t, z)

    def reference_samples(self, t, z=None) -> dict:
        return self.inner.reference_samples(t, z)

    def describe_reference(self) -> dict | None:
        return self.inner.describe_reference()

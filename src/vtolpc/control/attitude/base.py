"""The attitude stabiliser interface, class AC (paper Def. 4.2).

An AC law is a smooth ``tau_d(R, w)`` making ``(R, w) = (I, 0)`` almost globally asymptotically
stable for the rigid body ``R' = R hat(w)``, ``J w' + w x J w = tau_d``. In the composition it is
evaluated on the attitude error ``(Rt, wt)`` (eq. 8).
"""

from __future__ import annotations

import abc

import equinox as eqx

from vtolpc.geometry.types import Matrix3, Vector3
from vtolpc.model.vehicle import Vehicle

__all__ = ["AbstractAC"]


class AbstractAC(eqx.Module):
    """Interface of an attitude stabiliser (class AC, Def. 4.2)."""

    @abc.abstractmethod
    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> Vector3:
        """Stabilising torque ``tau_d(R, w)`` (N m, body frame), shape (3,)."""

"""The paper's goal: hover at a set point ``(x*, R*)`` (Sec. IV)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from jaxtyping import ArrayLike, Float

from vtolpc.control.goals.base import AbstractGoal, GoalInstant
from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import Vehicle

if TYPE_CHECKING:
    from vtolpc.control.pmpc.base import AbstractPMPC

__all__ = ["HoldSetPoint"]


class HoldSetPoint(AbstractGoal):
    """Hover at ``(x*, R*)``: the point is at rest, there is no feed-forward and no goal state.

    Parameters
    ----------
    target : Target
        The set point (default ``x* = 0, R* = I``).
    """

    set_point: Target

    def __init__(self, target: Target | None = None):
        target = Target() if target is None else target
        if not isinstance(target, Target):
            raise TypeError(f"HoldSetPoint target must be a Target, got {type(target).__name__}.")
        self.set_point = target

    @property
    def target(self) -> Target:
        return self.set_point

    @property
    def moving(self) -> bool:
        return False

    def initial_state(self, x: Vector3 | None = None) -> dict:
        return {}

    def instant(self, x: Vector3, state: dict) -> GoalInstant:
        return GoalInstant(self.set_point.position, None, None, self.set_point, {})

    def point(self, t: ScalarLike, state: dict) -> Vector3:
        return self.set_point.position

    def samples(self, t: Float[ArrayLike, " N"], states: dict) -> dict:
        return {}

    def describe(self) -> dict | None:
        return None

    def without_authority_check(self) -> HoldSetPoint:
        return self

    def check_composition(self, owner: str, pmpc: AbstractPMPC, vehicle: Vehicle) -> None:
        """Nothing beyond the law's own class conditions (:meth:`AbstractPMPC.check_vehicle`)."""

"""Goals: what a controller asks of the vehicle (a set point, a reference in time, a path at a speed)."""

from __future__ import annotations

from vtolpc.control.goals.base import AbstractGoal, GoalInstant, InstantTarget
from vtolpc.control.goals.path import FollowPath
from vtolpc.control.goals.reference import TrackReference, reference_samples, start_target
from vtolpc.control.goals.set_point import HoldSetPoint
from vtolpc.model.target import Target

__all__ = [
    "AbstractGoal",
    "GoalInstant",
    "InstantTarget",
    "HoldSetPoint",
    "TrackReference",
    "FollowPath",
    "reference_samples",
    "start_target",
    "as_goal",
]


def as_goal(goal: AbstractGoal | Target | None, owner: str = "a controller's") -> AbstractGoal:
    """``goal`` itself if it is a goal, a :class:`HoldSetPoint` for a :class:`~vtolpc.Target` or
    ``None`` (``x* = 0, R* = I``), else ``TypeError`` naming ``owner``'s goal."""
    if goal is None or isinstance(goal, Target):
        return HoldSetPoint(goal)
    if not isinstance(goal, AbstractGoal):
        raise TypeError(
            f"{owner} goal must be a HoldSetPoint, TrackReference or FollowPath (or a Target), got {type(goal).__name__}."
        )
    return goal

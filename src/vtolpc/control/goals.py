"""The one place that picks the eq. (6) composition for what a run asks of the vehicle: a set point
(:class:`~vtolpc.PositionController`), a reference to track in time
(:class:`~vtolpc.control.tracking.TrackingController`) or a closed path to follow at a speed
(:class:`~vtolpc.control.path_following.PathFollowingController`)."""

from __future__ import annotations

from vtolpc.control.composition import AbstractController, PositionController
from vtolpc.control.path_following import PathFollowingController
from vtolpc.control.tracking import TrackingController

__all__ = ["compose_for"]


def compose_for(
    pmpc, extraction, attitude, vehicle, target, reference=None, path_speed=None, *, check_authority: bool = True
) -> AbstractController:
    """The composition of the three modules for the goal.

    Parameters
    ----------
    pmpc, extraction, attitude : the modules.
    vehicle : the nominal vehicle. target : the set point (used without a ``reference``).
    reference : AbstractReference, optional
        Track it in time; with ``path_speed``, follow it as a closed path instead.
    path_speed : float, optional
        The speed along the path (m/s); needs a ``reference``.
    check_authority : bool
        Check the reference's acceleration against the law's authority before flying.
    """
    if reference is None:
        if path_speed is not None:
            raise ValueError("path_speed needs a reference: the path to follow.")
        return PositionController(pmpc, extraction, attitude, vehicle, target)
    if path_speed is not None:
        return PathFollowingController(
            pmpc, extraction, attitude, reference, path_speed, vehicle, check_authority=check_authority
        )
    return TrackingController(pmpc, extraction, attitude, reference, vehicle, check_authority)

"""The ``[reference]`` table of a scenario file: a time-varying reference to track, or a closed
path to follow, named by kind (:data:`vtolpc.references.kinds.REFERENCE_KINDS`, listed by
``vtolpc references``)::

    [reference]
    kind = "circle"          # any kind; its parameters follow, as the constructor names them
    centre = [0.0, 0.0, 0.0]
    radius = 2.0
    period = 8.0
    start = "on-reference"   # or "initial" (default): the [initial] table's state
    # path_speed = 1.57      # follow the curve as a closed path at this speed (m/s), no schedule

    [reference]
    kind = "min-snap"
    csv = "waypoints.csv"    # t,x,y,z[,yaw], relative to the scenario file (or times, waypoints)

The reference's values are checked by its constructor, and the controller's checks (authority,
a closed path) run when the file is read: every error names the field ``reference``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from vtolpc.control.composition import reference_initial_state
from vtolpc.control.goals import FollowPath, TrackReference
from vtolpc.references.kinds import build_reference
from vtolpc.scenarios.library import Scenario

__all__ = ["ReferenceTable", "with_reference"]


class ReferenceTable(BaseModel):
    """``kind``, ``start``, ``path_speed``; every other key is a parameter of the kind."""

    model_config = ConfigDict(extra="allow", strict=True)
    kind: str
    start: Literal["initial", "on-reference"] = "initial"
    path_speed: Annotated[float, Field(gt=0)] | None = None


def with_reference(scenario: Scenario, table: ReferenceTable, base_dir: Path | None) -> Scenario:
    """``scenario`` tracking (or following) the reference of ``table``; ``ValueError`` naming the
    field otherwise. ``target`` becomes the reference at its start."""
    params = dict(table.model_extra or {})
    if "csv" in params and base_dir is not None and not Path(params["csv"]).is_absolute():
        params["csv"] = str(base_dir / params["csv"])
    try:
        reference = build_reference(table.kind, **params)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"field 'reference': {exc}") from None
    try:
        goal = TrackReference(reference) if table.path_speed is None else FollowPath(reference, table.path_speed)
        tracked = scenario.replace(goal=goal)
        ctl = tracked.build_controller()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"field 'reference': {exc}") from None
    if table.start == "on-reference":
        if table.path_speed is not None:
            raise ValueError("field 'reference.start': 'on-reference' applies to tracking, not to path_speed.")
        return tracked.replace(initial=reference_initial_state(ctl))
    return tracked

"""The reference kinds by name: what a scenario file's ``[reference]`` table and ``vtolpc
references`` name, each with its constructor and parameters.

Every kind is built by its class's own constructor, which checks the values (a one-line
``ValueError`` naming the parameter); :func:`build_reference` adds the check that every given
parameter is one the kind takes.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
from collections.abc import Callable
from typing import Any

from jaxtyping import ArrayLike

from vtolpc.references.base import AbstractReference
from vtolpc.references.heading import AbstractHeading
from vtolpc.references.minimum_snap import MinimumSnap
from vtolpc.references.orbits import Circle, Ellipse, Helix, Lemniscate
from vtolpc.references.points import Line, SetPoint
from vtolpc.references.smoothstep import SmoothStep

__all__ = ["ReferenceKind", "REFERENCE_KINDS", "build_reference"]


@dataclasses.dataclass(frozen=True)
class ReferenceKind:
    """A named reference: its one-line ``summary`` and the callable that ``build``\\ s it from keyword
    parameters (whose names and defaults :attr:`parameters` lists)."""

    summary: str
    build: Callable[..., AbstractReference]

    @property
    def parameters(self) -> dict:
        """``{name: default}`` (``inspect.Parameter.empty`` for a required one)."""
        return {n: p.default for n, p in inspect.signature(self.build).parameters.items() if n != "self"}

    def signature(self) -> str:
        """The parameters as ``name`` (required) or ``name=default``, comma separated."""
        return ", ".join(n if d is inspect.Parameter.empty else f"{n}={d!r}" for n, d in self.parameters.items())


def _min_snap(
    times: ArrayLike | None = None,
    waypoints: ArrayLike | None = None,
    heading: float | AbstractHeading | None = None,
    csv: str | os.PathLike | None = None,
) -> MinimumSnap:
    """Minimum snap through ``waypoints`` at ``times``, or through the waypoints of a ``csv`` file
    ``t,x,y,z[,yaw]``."""
    if csv is not None:
        if times is not None or waypoints is not None:
            raise ValueError("min-snap takes either csv or times and waypoints, not both.")
        return MinimumSnap.from_csv(csv, heading)
    if times is None or waypoints is None:
        raise ValueError("min-snap needs times and waypoints (or csv, a file t,x,y,z[,yaw]).")
    return MinimumSnap(times, waypoints, 0.0 if heading is None else heading)


REFERENCE_KINDS: dict[str, ReferenceKind] = {
    "set-point": ReferenceKind("A fixed point and heading (the set-point case).", SetPoint),
    "line": ReferenceKind("A straight line at constant velocity from start (at start_time).", Line),
    "circle": ReferenceKind("A circle of radius, once per period, in a plane (xy: horizontal).", Circle),
    "ellipse": ReferenceKind("An ellipse of semi_axes (a, b), once per period.", Ellipse),
    "lemniscate": ReferenceKind("Gerono's figure eight, half_length by half_width, once per period.", Lemniscate),
    "helix": ReferenceKind("A horizontal circle climbing at climb_rate (m/s, up).", Helix),
    "smooth-step": ReferenceKind("A C^4 smooth step from start to end over duration.", SmoothStep),
    "min-snap": ReferenceKind(
        "Minimum snap through timed waypoints (times, waypoints) or a csv file t,x,y,z[,yaw].", _min_snap
    ),
}
"""Name -> :class:`ReferenceKind`."""


def build_reference(kind: str, **params: Any) -> AbstractReference:
    """The reference ``kind`` (a key of :data:`REFERENCE_KINDS`) with ``params``.

    Raises
    ------
    ValueError
        An unknown kind (listing the known ones), a parameter the kind does not take (listing
        those it takes), or a value its constructor refuses.
    """
    if kind not in REFERENCE_KINDS:
        raise ValueError(f"unknown reference kind {kind!r}; known kinds: {', '.join(REFERENCE_KINDS)}.")
    spec = REFERENCE_KINDS[kind]
    known = spec.parameters
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ValueError(f"{kind} takes no parameter {', '.join(unknown)}; it takes {', '.join(known)}.")
    missing = [n for n, d in known.items() if d is inspect.Parameter.empty and n not in params]
    if missing:
        raise ValueError(f"{kind} needs {', '.join(missing)}.")
    return spec.build(**params)

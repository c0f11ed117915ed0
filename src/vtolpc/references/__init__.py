"""References as functions of time: set points, lines, orbits, smooth steps and minimum-snap paths.

Every reference is an :class:`AbstractReference` (an equinox module): ``position(t)``,
``heading(t)`` and ``jet(t, order)``, the derivatives up to snap by automatic differentiation.
See ``docs/references.md`` for the formulas and conventions.
"""

from vtolpc.references.base import AbstractReference, ReferenceJet, time_derivatives
from vtolpc.references.heading import (
    AbstractHeading,
    ConstantHeading,
    SplineHeading,
    VelocityHeading,
)
from vtolpc.references.minimum_snap import MinimumSnap
from vtolpc.references.orbits import Circle, Ellipse, Helix, Lemniscate
from vtolpc.references.points import Line, SetPoint
from vtolpc.references.polynomial import PiecewisePolynomial
from vtolpc.references.smoothstep import SmoothStep
from vtolpc.references.waypoints import read_waypoints_csv

__all__ = [
    "AbstractHeading",
    "AbstractReference",
    "Circle",
    "ConstantHeading",
    "Ellipse",
    "Helix",
    "Lemniscate",
    "Line",
    "MinimumSnap",
    "PiecewisePolynomial",
    "ReferenceJet",
    "SetPoint",
    "SmoothStep",
    "SplineHeading",
    "VelocityHeading",
    "read_waypoints_csv",
    "time_derivatives",
]

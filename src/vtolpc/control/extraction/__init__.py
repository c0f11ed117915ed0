"""Attitude extraction maps (paper Def. 4.3).

The paper's fixed-heading map (eq. 12), ``Rr(T, x)`` with ``|T| Rr e3 = -T`` and
``Rr(-m g e3, x*) = R*``, and two more heading laws of that form: one that turns toward the
target near hover thrust, one that holds the current heading through a filter state.
"""

from __future__ import annotations

from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.control.extraction.heading import (
    HeadingHoldExtraction,
    TargetFacingExtraction,
)
from vtolpc.control.extraction.paper import (
    FixedHeadingExtraction,
    extract_attitude,
)

__all__ = [
    "AbstractExtraction",
    "FixedHeadingExtraction",
    "extract_attitude",
    "TargetFacingExtraction",
    "HeadingHoldExtraction",
]

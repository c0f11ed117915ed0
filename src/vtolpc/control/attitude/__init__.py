"""Attitude stabilisers, class AC (paper Def. 4.2).

Chaturvedi et al.'s almost-globally stabilising law (eq. 13, gradient form and as printed) and
two more smooth laws of the class: Lee, Leok & McClamroch's geometric law and a quaternion law.
"""

from __future__ import annotations

from vtolpc.control.attitude.lee import (
    LeeAttitude,
    QuaternionAttitude,
)
from vtolpc.control.attitude.paper import (
    AbstractAC,
    ChaturvediAttitude,
)

__all__ = [
    "AbstractAC",
    "ChaturvediAttitude",
    "LeeAttitude",
    "QuaternionAttitude",
]

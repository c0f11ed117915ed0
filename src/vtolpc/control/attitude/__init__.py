"""Attitude stabilisers, class AC (paper Def. 4.2).

Chaturvedi et al.'s almost-globally stabilising law (eq. 13, gradient form and as printed) and
two more smooth laws of the class: Lee, Leok & McClamroch's geometric law and a quaternion law;
and two hybrid laws with a logic state (global, not almost global): switching among synergistic
potentials and the hysteretic quaternion law.
"""

from __future__ import annotations

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.hybrid import AbstractHybridAC, HeldLogic
from vtolpc.control.attitude.hysteretic import HystereticQuaternionAttitude
from vtolpc.control.attitude.lee import (
    LeeAttitude,
    QuaternionAttitude,
)
from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.control.attitude.synergistic import SynergisticAttitude

__all__ = [
    "AbstractAC",
    "ChaturvediAttitude",
    "LeeAttitude",
    "QuaternionAttitude",
    "AbstractHybridAC",
    "HeldLogic",
    "SynergisticAttitude",
    "HystereticQuaternionAttitude",
]

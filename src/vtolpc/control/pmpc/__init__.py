"""Point-mass position controllers, class PMPC (paper Def. 4.1).

The paper's sample laws of Sec. VI-A: nested saturation (eq. 9), nested saturation with integral
action (eq. 10) and the saturated PID with anti-windup (eq. 11); a single-level saturated PD (in
the class) and an unbounded linear PD (outside it, for comparison); and the hover-authority
analysis that says whether a law holds hover under a mass error and with what steady offset.
"""

from __future__ import annotations

from vtolpc.control.pmpc.authority import (
    AuthorityLevel,
    HoverAuthorityError,
    HoverEquilibrium,
    check_hover_authority,
    hover_deficit,
    propagate_levels,
)
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.pmpc.paper import (
    NestedSaturation,
    NestedSaturationIntegral,
    SaturatedPID,
)
from vtolpc.control.pmpc.pd import (
    LinearPD,
    OutsideClassWarning,
    SaturatedPD,
)

__all__ = [
    "AbstractPMPC",
    "NestedSaturation",
    "NestedSaturationIntegral",
    "SaturatedPID",
    "SaturatedPD",
    "LinearPD",
    "OutsideClassWarning",
    "AuthorityLevel",
    "HoverEquilibrium",
    "HoverAuthorityError",
    "check_hover_authority",
    "hover_deficit",
    "propagate_levels",
]

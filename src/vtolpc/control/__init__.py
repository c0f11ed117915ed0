"""The controller class PC of the paper: PMPC -> attitude extraction -> AC, composed by eq. (6).

Point-mass position controllers (class PMPC, Def. 4.1, :mod:`vtolpc.control.pmpc`), their
saturation functions (Sec. VI), attitude extraction maps (Def. 4.3,
:mod:`vtolpc.control.extraction`), attitude stabilisers (class AC, Def. 4.2,
:mod:`vtolpc.control.attitude`), the composition :class:`PositionController` (Def. 4.5, eq. 6,
whose reference angular velocity and acceleration come from automatic differentiation) over any
goal (:mod:`vtolpc.control.goals`: a set point, a reference in time by law T1, a path at a
speed), the typed controller state (:mod:`vtolpc.control.state`), two baseline controllers from outside the architecture, and the registry that builds any of them by
name (:mod:`vtolpc.control.registry`). Nothing here simulates: the layer imports neither
:mod:`vtolpc.sim` nor :mod:`vtolpc.engines`.
"""

from __future__ import annotations

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.attitude.hysteretic import HystereticQuaternionAttitude
from vtolpc.control.attitude.lee import (
    LeeAttitude,
    QuaternionAttitude,
)
from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.control.attitude.synergistic import SynergisticAttitude
from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.baselines import (
    LeeGeometricController,
    PX4Cascade,
)
from vtolpc.control.composition import (
    PositionController,
    reference_initial_state,
    reference_jet,
    tracking_thrust,
)
from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.control.extraction.heading import (
    HeadingHoldExtraction,
    TargetFacingExtraction,
)
from vtolpc.control.extraction.paper import (
    FixedHeadingExtraction,
    extract_attitude,
)
from vtolpc.control.goals import AbstractGoal, FollowPath, GoalInstant, HoldSetPoint, InstantTarget, TrackReference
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
from vtolpc.control.registry import (
    ATTITUDE_LAWS,
    CONTROLLERS,
    EXTRACTION_MAPS,
    PMPC_LAWS,
    POSITION_LAWS,
    SATURATIONS,
    ControllerSpec,
    PositionLaw,
    UnknownController,
    UnknownLaw,
    build_attitude,
    build_controller,
    build_extraction,
    build_pmpc,
    build_position_law,
    build_saturation,
    controller_kind,
    controller_spec,
    controller_summary,
)
from vtolpc.control.saturation import (
    AbstractSaturation,
    LinearZoneSaturation,
    TanhSaturation,
)
from vtolpc.control.state import ControllerState

__all__ = [
    "AbstractSaturation",
    "TanhSaturation",
    "LinearZoneSaturation",
    "AbstractController",
    "PositionController",
    "ControlOutput",
    "reference_jet",
    "ControllerState",
    "AbstractGoal",
    "GoalInstant",
    "HoldSetPoint",
    "TrackReference",
    "FollowPath",
    "InstantTarget",
    "reference_initial_state",
    "tracking_thrust",
    "LeeGeometricController",
    "PX4Cascade",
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
    "AbstractExtraction",
    "FixedHeadingExtraction",
    "extract_attitude",
    "TargetFacingExtraction",
    "HeadingHoldExtraction",
    "AbstractAC",
    "ChaturvediAttitude",
    "LeeAttitude",
    "QuaternionAttitude",
    "AbstractHybridAC",
    "SynergisticAttitude",
    "HystereticQuaternionAttitude",
    "PositionLaw",
    "POSITION_LAWS",
    "PMPC_LAWS",
    "SATURATIONS",
    "EXTRACTION_MAPS",
    "ATTITUDE_LAWS",
    "ControllerSpec",
    "CONTROLLERS",
    "UnknownLaw",
    "UnknownController",
    "build_position_law",
    "build_pmpc",
    "build_saturation",
    "build_extraction",
    "build_attitude",
    "build_controller",
    "controller_spec",
    "controller_summary",
    "controller_kind",
]

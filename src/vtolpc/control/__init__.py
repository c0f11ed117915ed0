"""The controller class PC of the paper: PMPC -> attitude extraction -> AC, composed by eq. (6).

Point-mass position controllers (class PMPC, Def. 4.1, :mod:`vtolpc.control.pmpc`), their
saturation functions (Sec. VI), attitude extraction maps (Def. 4.3,
:mod:`vtolpc.control.extraction`), attitude stabilisers (class AC, Def. 4.2,
:mod:`vtolpc.control.attitude`), the composition :class:`PositionController` (Def. 4.5, eq. 6,
whose reference angular velocity and acceleration come from automatic differentiation), its
tracking form :class:`TrackingController` (a time-varying reference, law T1), two
baseline controllers from outside the architecture, and the registry that builds any of them by
name (:mod:`vtolpc.control.registry`). Nothing here simulates: the layer imports neither
:mod:`vtolpc.sim` nor :mod:`vtolpc.engines`.
"""

from __future__ import annotations

from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.attitude.hysteretic import HystereticQuaternionAttitude
from vtolpc.control.attitude.lee import (
    LeeAttitude,
    QuaternionAttitude,
)
from vtolpc.control.attitude.paper import (
    AbstractAC,
    ChaturvediAttitude,
)
from vtolpc.control.attitude.synergistic import SynergisticAttitude
from vtolpc.control.baselines import (
    LeeGeometricController,
    PX4Cascade,
)
from vtolpc.control.composition import (
    AbstractController,
    ControlOutput,
    PositionController,
    reference_jet,
)
from vtolpc.control.extraction.heading import (
    HeadingHoldExtraction,
    TargetFacingExtraction,
)
from vtolpc.control.extraction.paper import (
    AbstractExtraction,
    FixedHeadingExtraction,
    extract_attitude,
)
from vtolpc.control.path_following import PathFollowingController
from vtolpc.control.pmpc.authority import (
    AuthorityLevel,
    HoverAuthorityError,
    HoverEquilibrium,
    check_hover_authority,
    hover_deficit,
    propagate_levels,
)
from vtolpc.control.pmpc.paper import (
    AbstractPMPC,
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
from vtolpc.control.tracking import (
    InstantTarget,
    TrackingController,
    heading_attitude,
    reference_initial_state,
    tracking_thrust,
)

__all__ = [
    "AbstractSaturation",
    "TanhSaturation",
    "LinearZoneSaturation",
    "AbstractController",
    "PositionController",
    "ControlOutput",
    "reference_jet",
    "TrackingController",
    "PathFollowingController",
    "InstantTarget",
    "heading_attitude",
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

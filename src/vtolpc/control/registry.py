r"""Every named module and controller: position laws, saturations, extraction maps, AC laws, controllers.

A command line or a scenario file names its modules; this module maps each name to a
constructor with working defaults, and nothing else in :mod:`vtolpc.control` imports it:

* :data:`POSITION_LAWS`: the point-mass position laws (Def. 4.1): the paper's nested
  saturation (eq. 9), its integral variant (eq. 10), the saturated PID (eq. 11), a single-level
  saturated PD (class PMPC) and an unbounded linear PD (outside class PMPC), each recorded with
  whether it takes a saturation and whether it is in class PMPC. :data:`PMPC_LAWS` is its view on
  the paper's sample laws (eqs. 9-11), which :func:`build_pmpc` builds with any saturation;
* :data:`SATURATIONS` (Sec. VI): ``tanh`` (the paper's) and ``linear-zone``;
* :data:`EXTRACTION_MAPS` (Def. 4.3): eq. (12) and two heading laws;
* :data:`ATTITUDE_LAWS` (Def. 4.2): eq. (13) in gradient and printed form, Lee's and a quaternion law,
  and two hybrid laws (synergistic potentials, hysteretic quaternion);
* :data:`CONTROLLERS`: compositions by eq. (6) that differ from the paper's (9) + (12) + (13) in
  one module each, named by the module registries above, and two complete baselines from outside
  the architecture. :func:`build_controller` builds one from the controller's nominal vehicle
  and its goal (:mod:`vtolpc.control.goals`): every registered controller flies every goal.

An unknown name raises :class:`UnknownLaw` (modules) or :class:`UnknownController`, a
``KeyError`` whose message lists the known names.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.hysteretic import HystereticQuaternionAttitude
from vtolpc.control.attitude.lee import LeeAttitude, QuaternionAttitude
from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.control.attitude.synergistic import SynergisticAttitude
from vtolpc.control.base import AbstractController
from vtolpc.control.baselines import LeeGeometricController, PX4Cascade
from vtolpc.control.composition import PositionController
from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.control.extraction.heading import HeadingHoldExtraction, TargetFacingExtraction
from vtolpc.control.extraction.paper import FixedHeadingExtraction
from vtolpc.control.goals import AbstractGoal, as_goal
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.pmpc.paper import NestedSaturation, NestedSaturationIntegral, SaturatedPID
from vtolpc.control.pmpc.pd import LinearPD, OutsideClassWarning, SaturatedPD
from vtolpc.control.saturation import AbstractSaturation, LinearZoneSaturation, TanhSaturation
from vtolpc.model.target import Target
from vtolpc.model.vehicle import Vehicle

__all__ = [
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


class UnknownLaw(KeyError):
    """An unregistered position-law, saturation, extraction-map or attitude-law name; the message
    lists the known ones."""

    def __str__(self) -> str:  # KeyError quotes its argument; show the plain message
        return str(self.args[0])


class UnknownController(KeyError):
    """An unregistered controller name; the message lists the known ones."""

    def __str__(self) -> str:
        return str(self.args[0])


_T = TypeVar("_T")


def _lookup(
    registry: Mapping[str, _T], name: str, what: str, error: type[KeyError] = UnknownLaw, known: str = "known"
) -> _T:
    """``registry[name]``, or ``error`` naming ``what`` and listing the registered names after ``known``."""
    try:
        return registry[name]
    except (KeyError, TypeError):
        raise error(f"unknown {what} {name!r}; {known}: {', '.join(registry)}") from None


# ----------------------------------------------------------------------------- position laws
@dataclasses.dataclass(frozen=True)
class PositionLaw:
    """A registered point-mass position law.

    Attributes
    ----------
    cls : type of AbstractPMPC
        Its class; ``cls()`` has working default gains.
    equation : str or None
        The paper's equation it implements (``"eq. (9)"``), ``None`` for a law from outside the paper.
    saturation : bool
        Whether ``cls`` takes ``saturation=`` (an :class:`AbstractSaturation`).
    in_class : bool
        Whether it is in class PMPC (Def. 4.1: bounded thrust with an upward component), the
        hypothesis of Theorem 4.6.
    """

    cls: type[AbstractPMPC]
    equation: str | None
    saturation: bool
    in_class: bool


POSITION_LAWS: dict[str, PositionLaw] = {
    "nested-saturation": PositionLaw(NestedSaturation, "eq. (9)", saturation=True, in_class=True),
    "nested-integral": PositionLaw(NestedSaturationIntegral, "eq. (10)", saturation=True, in_class=True),
    "pid-antiwindup": PositionLaw(SaturatedPID, "eq. (11)", saturation=True, in_class=True),
    "saturated-pd": PositionLaw(SaturatedPD, None, saturation=True, in_class=True),
    "linear-pd": PositionLaw(LinearPD, None, saturation=False, in_class=False),
}
"""Name -> :class:`PositionLaw`, every position law that can be named."""

PMPC_LAWS: dict[str, type[AbstractPMPC]] = {n: law.cls for n, law in POSITION_LAWS.items() if law.equation is not None}
"""The paper's sample laws (Sec. VI-A), name -> class: eq. (9) with the paper's gains, eq. (10)
and eq. (11) with the defaults documented on the class; each takes ``saturation=``."""

SATURATIONS: dict[str, type[AbstractSaturation]] = {
    "tanh": TanhSaturation,
    "linear-zone": LinearZoneSaturation,
}
"""Saturation name -> class; the defaults are ``M = 5`` (the paper's) and, for the linear zone,
``L = 3``: ``|g (rho - 1)| <= 2.45 < L`` for ``rho = m/m_hat in [0.8, 1.25]``, so a PID with
integral action holds hover inside the linear zone with zero offset."""


def build_position_law(name: str) -> AbstractPMPC:
    """The law registered in :data:`POSITION_LAWS` as ``name``, with its default gains (and the
    default ``tanh`` saturation where it takes one)."""
    return _lookup(POSITION_LAWS, name, "position law").cls()


def build_saturation(name: str = "tanh", **params: Any) -> AbstractSaturation:
    """The saturation registered as ``name`` (``"tanh"`` or ``"linear-zone"``), with ``params``
    passed to its class (e.g. ``bound=5.0, linear=3.0``)."""
    return _lookup(SATURATIONS, name, "saturation")(**params)


def build_pmpc(
    name: str = "nested-saturation", saturation: str | AbstractSaturation = "tanh", **gains: Any
) -> AbstractPMPC:
    """One of the paper's position laws with the given saturation.

    Parameters
    ----------
    name : str
        A key of :data:`PMPC_LAWS`: ``"nested-saturation"`` (eq. 9), ``"nested-integral"``
        (eq. 10) or ``"pid-antiwindup"`` (eq. 11).
    saturation : str or AbstractSaturation
        A key of :data:`SATURATIONS` (built with its defaults) or an instance.
    **gains
        Passed to the law's class (e.g. ``KI=0.5``); invalid gains raise ``ValueError``.
    """
    cls = _lookup(PMPC_LAWS, name, "position law")
    sat = saturation if isinstance(saturation, AbstractSaturation) else build_saturation(saturation)
    return cls(saturation=sat, **gains)


# ----------------------------------------------------------------------------- extraction and AC
EXTRACTION_MAPS: dict[str, Callable[[], AbstractExtraction]] = {
    "fixed-heading": FixedHeadingExtraction,
    "target-facing": TargetFacingExtraction,
    "heading-hold": HeadingHoldExtraction,
}
"""Name -> factory of an extraction map (Def. 4.3): eq. (12) and the heading laws of
:mod:`vtolpc.control.extraction.heading`, with default parameters."""

ATTITUDE_LAWS: dict[str, Callable[[], AbstractAC]] = {
    "chaturvedi": ChaturvediAttitude,
    "chaturvedi-printed": lambda: ChaturvediAttitude(form="printed"),
    "lee": LeeAttitude,
    "quaternion": QuaternionAttitude,
    "synergistic": SynergisticAttitude,
    "hysteretic-quaternion": HystereticQuaternionAttitude,
}
"""Name -> factory of an AC module (Def. 4.2) with default gains.

``chaturvedi`` is eq. (13) in gradient form (the erratum), ``chaturvedi-printed`` the form
printed in the paper (``-K_R sum a_i e_i x (R e_i) - K_w w``: the same linearisation, not an exact
gradient, so the Lyapunov identity ``V' = -w.K_w w`` fails away from ``I``). ``synergistic`` and
``hysteretic-quaternion`` are hybrid (a logic state with jumps, global stability:
:mod:`vtolpc.control.attitude.hybrid`)."""


def build_extraction(name: str) -> AbstractExtraction:
    """The extraction map registered as ``name`` (see :data:`EXTRACTION_MAPS`)."""
    return _lookup(EXTRACTION_MAPS, name, "extraction map")()


def build_attitude(name: str) -> AbstractAC:
    """The AC module registered as ``name`` (see :data:`ATTITUDE_LAWS`)."""
    return _lookup(ATTITUDE_LAWS, name, "attitude law")()


# ----------------------------------------------------------------------------- controllers
@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    Either a composition by eq. (6) of registered modules (``pmpc``, ``extraction``, ``attitude``:
    names in :data:`POSITION_LAWS`, :data:`EXTRACTION_MAPS`, :data:`ATTITUDE_LAWS`; by default the
    paper's (9), (12), (13), never a scenario's own modules, so that a name means the same modules
    on every scenario), or a ``baseline``: a complete controller class taking ``(vehicle, goal)``.
    ``summary`` is its one-line description.
    """

    summary: str
    pmpc: str = "nested-saturation"
    extraction: str = "fixed-heading"
    attitude: str = "chaturvedi"
    baseline: Callable[..., AbstractController] | None = None

    def __post_init__(self) -> None:
        if self.baseline is None:  # every module must be registered (UnknownLaw names the bad one)
            _lookup(POSITION_LAWS, self.pmpc, "position law")
            _lookup(EXTRACTION_MAPS, self.extraction, "extraction map")
            _lookup(ATTITUDE_LAWS, self.attitude, "attitude law")
        elif not callable(self.baseline):
            raise TypeError(
                f"ControllerSpec baseline must be a controller class or factory(vehicle, goal), got {self.baseline!r}."
            )

    @property
    def kind(self) -> str:
        """``"composition"`` (class PC), ``"composition (outside PMPC)"`` or ``"baseline"``."""
        if self.baseline is not None:
            return "baseline"
        return "composition" if POSITION_LAWS[self.pmpc].in_class else "composition (outside PMPC)"

    def build(self, vehicle: Vehicle, goal: AbstractGoal | Target | None = None) -> AbstractController:
        """The controller for the nominal ``vehicle`` flying ``goal`` (a set point, a reference in
        time or a path at a speed, :mod:`vtolpc.control.goals`; a :class:`~vtolpc.Target` is a set
        point). A composition checks the goal's authority conditions on its law (a law outside class
        PMPC has none to check and is built without them)."""
        goal = as_goal(goal)
        if self.baseline is not None:
            return self.baseline(vehicle, goal)
        with warnings.catch_warnings():
            if not POSITION_LAWS[self.pmpc].in_class:  # registered as outside the class: no warning to repeat
                warnings.simplefilter("ignore", OutsideClassWarning)
                goal = goal.without_authority_check()
            modules = (build_position_law(self.pmpc), build_extraction(self.extraction), build_attitude(self.attitude))
            return PositionController(*modules, vehicle, goal)


CONTROLLERS: dict[str, ControllerSpec] = {
    "paper": ControllerSpec(
        "Paper: nested saturation (9) + fixed-heading extraction (12) + Chaturvedi (13, gradient form)."
    ),
    "paper-printed": ControllerSpec(
        "Paper's modules with eq. (13) as printed (-K_R sum a_i e_i x (R e_i) - K_w w).", attitude="chaturvedi-printed"
    ),
    "lee-ac": ControllerSpec(
        "Paper's (9) + (12) with Lee et al.'s attitude law tau = -k_R vee(R - R^T)/2 - K_w w.", attitude="lee"
    ),
    "quaternion-ac": ControllerSpec(
        "Paper's (9) + (12) with the smooth quaternion law tau = -k_q q_w q_v - K_w w.", attitude="quaternion"
    ),
    "synergistic-ac": ControllerSpec(
        "Paper's (9) + (12) with hybrid switching among four central synergistic potentials (global, hysteresis 0.5; eq. (13) near the target).",
        attitude="synergistic",
    ),
    "hysteretic-ac": ControllerSpec(
        "Paper's (9) + (12) with the hysteretic quaternion law tau = -c h eps - K_w w (global, hysteresis 0.4).",
        attitude="hysteretic-quaternion",
    ),
    "synergistic-integral": ControllerSpec(
        "Nested saturation with integral action (10) + (12) + the synergistic hybrid AC law.",
        pmpc="nested-integral",
        attitude="synergistic",
    ),
    "hysteretic-integral": ControllerSpec(
        "Nested saturation with integral action (10) + (12) + the hysteretic quaternion hybrid AC law.",
        pmpc="nested-integral",
        attitude="hysteretic-quaternion",
    ),
    "target-facing": ControllerSpec(
        "Paper's (9) + (13) with a heading that turns toward the target near hover thrust.", extraction="target-facing"
    ),
    "heading-hold": ControllerSpec(
        "Paper's (9) + (13) with a held heading (filter state h, k_h = 1/s): keeps its yaw, R*'s is not enforced.",
        extraction="heading-hold",
    ),
    "saturated-pd": ControllerSpec("Single-level saturated PD (class PMPC) + (12) + (13).", pmpc="saturated-pd"),
    "linear-pd": ControllerSpec(
        "Unbounded linear PD, OUTSIDE class PMPC (no thrust bound) + (12) + (13).", pmpc="linear-pd"
    ),
    "nested-integral": ControllerSpec(
        "Nested saturation with integral action (10) + (12) + (13).", pmpc="nested-integral"
    ),
    "pid-antiwindup": ControllerSpec(
        "Saturated PID with anti-windup (11, corrected sign) + (12) + (13).", pmpc="pid-antiwindup"
    ),
    "lee-geometric": ControllerSpec(
        "Baseline: Lee, Leok & McClamroch (2010) geometric SE(3) controller (unsaturated, b1d = R* e1).",
        baseline=LeeGeometricController,
    ),
    "px4": ControllerSpec(
        "Baseline: PX4-style cascade (P pos -> PID vel -> tilt-priority quaternion P -> PID rate, D on filtered measurements).",
        baseline=PX4Cascade,
    ),
}
"""Name -> :class:`ControllerSpec`; build one with :func:`build_controller`."""


def controller_spec(name: str) -> ControllerSpec:
    """The :class:`ControllerSpec` registered as ``name`` (:class:`UnknownController` lists the known names)."""
    return _lookup(CONTROLLERS, name, "controller", UnknownController, "known controllers")


def build_controller(name: str, vehicle: Vehicle, goal: AbstractGoal | Target | None = None) -> AbstractController:
    """The controller registered as ``name`` for the nominal ``vehicle`` (the one the controller
    believes it flies) flying ``goal`` (:meth:`ControllerSpec.build`)."""
    return controller_spec(name).build(vehicle, goal)


def controller_summary(name: str) -> str:
    """One line describing the registered controller ``name``."""
    return controller_spec(name).summary


def controller_kind(name: str, controller: AbstractController | None = None) -> str:
    """``"composition"`` (class PC), ``"composition (outside PMPC)"`` or ``"baseline"``.

    For a registered ``name``, its :attr:`ControllerSpec.kind`; for another label, the kind of
    ``controller`` (a :class:`PositionController` is a composition).
    """
    if name in CONTROLLERS or controller is None:
        return controller_spec(name).kind
    return "composition" if isinstance(controller, PositionController) else "baseline"

"""Named scenarios: the paper's simulations (Sec. VII, SPEC section 6).

A :class:`Scenario` bundles the initial state, the set point, the vehicle and the default
module composition. ``build_controller()`` returns the paper's composition (eq. 9, 12, 13 with
the paper's gains) unless other modules are given.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ._attitude import ChaturvediAttitude
from ._controller import PositionController
from ._extraction import FixedHeadingExtraction
from ._pmpc import NestedSaturation
from ._target import Target
from ._vehicle import State, Vehicle

__all__ = ["Scenario", "SCENARIOS", "get_scenario", "scenario_names", "UnknownScenario"]


class UnknownScenario(KeyError):
    """Raised for a scenario name that is not registered; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError quotes its argument; show the plain message
        return str(self.args[0])


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment.

    Attributes
    ----------
    name, description : str
    initial : State
        Initial ``(x, v, R, w)``.
    target : Target
        Set point ``(x*, R*)``.
    vehicle : Vehicle
        The simulated plant; the controller's nominal vehicle unless ``nominal`` is given.
    nominal : Vehicle or None
        The controller's nominal vehicle (``None``: same as ``vehicle``).
    t_final : float
        Suggested duration (s).
    """

    name: str
    description: str
    initial: State
    target: Target
    vehicle: Vehicle
    nominal: Vehicle | None = None
    t_final: float = 30.0

    def build_controller(self, pmpc=None, extraction=None, attitude=None) -> PositionController:
        """The composed controller for this scenario; modules default to the paper's (eq. 9, 12, 13)."""
        return PositionController(
            NestedSaturation() if pmpc is None else pmpc,
            FixedHeadingExtraction() if extraction is None else extraction,
            ChaturvediAttitude() if attitude is None else attitude,
            self.vehicle if self.nominal is None else self.nominal,
            self.target,
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "initial": {k: np.asarray(getattr(self.initial, k)).tolist() for k in ("x", "v", "R", "w")},
            "target": {
                "position": np.asarray(self.target.position).tolist(),
                "attitude": np.asarray(self.target.attitude).tolist(),
            },
            "vehicle": self.vehicle.to_dict(),
            "nominal": (self.nominal or self.vehicle).to_dict(),
        }


# R* of case 1: columns [e2, -e1, e3], a heading of +90 degrees about e3.
_HEADING_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _paper_case1() -> Scenario:
    return Scenario(
        name="paper-case1",
        description="Paper Sec. VII case 1: upright start at x0 = (1, 1, 1) m, 90 deg heading change, no disturbance.",
        initial=State(np.ones(3), np.zeros(3), np.eye(3), np.zeros(3)),
        target=Target(np.zeros(3), _HEADING_90),
        vehicle=Vehicle.paper(),
        t_final=30.0,
    )


def _paper_case2() -> Scenario:
    return Scenario(
        name="paper-case2",
        description="Paper Sec. VII case 2: upside-down start R0 = diag(1, -1, -1) at x0 = (1, 1, 1) m, R* = I.",
        initial=State(np.ones(3), np.zeros(3), np.diag([1.0, -1.0, -1.0]), np.zeros(3)),
        target=Target(np.zeros(3), np.eye(3)),
        vehicle=Vehicle.paper(),
        t_final=45.0,
    )


def _mass_mismatch() -> Scenario:
    """Paper case 1 flown by a controller that believes the 2 kg vehicle weighs 1.8 kg.

    ``m / m_hat = 10/9``: the outer saturation must supply ``g (m/m_hat - 1) = 1.09 m/s^2`` at
    hover (SPEC section 5). The paper's static law (9) keeps a steady offset of about 3.1 m
    (:meth:`NestedSaturation.hover_equilibrium`); the integral laws (10), (11) remove it.
    """
    case1 = _paper_case1()
    return dataclasses.replace(
        case1,
        name="mass-mismatch",
        description=(
            "Paper case 1 with an unknown mass: plant m = 2 kg, controller's nominal m_hat = 1.8 kg "
            "(SPEC section 7). Eq. (9) keeps a ~3.1 m offset; integral action (10)/(11) removes it."
        ),
        nominal=Vehicle(1.8, case1.vehicle.inertia, case1.vehicle.gravity),
        t_final=60.0,
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper-case1": _paper_case1,
    "paper-case2": _paper_case2,
    "mass-mismatch": _mass_mismatch,
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """The scenario registered as ``name``; :class:`UnknownScenario` lists the known names."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise UnknownScenario(
            f"unknown scenario {name!r}; known scenarios: {', '.join(SCENARIOS)}"
        ) from None
    return factory()

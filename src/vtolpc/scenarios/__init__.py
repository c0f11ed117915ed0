"""Named experiments and scenario files: the paper's simulations of Sec. VII and more.

A :class:`Scenario` bundles the initial state, the goal (a set point ``(x*, R*)``, a reference or
a path), the plant and the controller's nominal vehicle, its timing, perturbations and seed; the library holds the paper's case 1
(upright start, 90 degree heading change), its disturbed variant and case 2 (upside-down start),
the mass-mismatch case of the integral laws (eqs. 10, 11) and the comparison scenarios. Scenario
files (TOML) describe the same in text.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vtolpc.scenarios.library import (
    FIGURE3_CASES,
    SCENARIOS,
    Scenario,
    UnknownScenario,
    figure3_trajectories,
    get_scenario,
    scenario_names,
)
from vtolpc.scenarios.settings import ScenarioFileError

if TYPE_CHECKING:
    from vtolpc.scenarios.toml_file import load_scenario_file, parse_scenario_toml, scenario_toml

# The file reader (pydantic) is imported on first use (PEP 562): naming a built-in scenario
# does not pay for it.
_FILE_READER = ("load_scenario_file", "parse_scenario_toml", "scenario_toml")


def __getattr__(name: str):
    if name in _FILE_READER:
        from vtolpc.scenarios import toml_file

        return getattr(toml_file, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Scenario",
    "SCENARIOS",
    "get_scenario",
    "scenario_names",
    "UnknownScenario",
    "figure3_trajectories",
    "FIGURE3_CASES",
    "load_scenario_file",
    "scenario_toml",
    "ScenarioFileError",
    "parse_scenario_toml",
]

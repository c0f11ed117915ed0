"""Plain functions behind the CLI's scenario-file, ``--seed`` and ``scenarios --show`` options.

They raise ``ValueError`` (:class:`ScenarioFileError` or :class:`UnknownScenario`'s message) with
one-line messages; the commands turn those into the ``vtolpc: error:`` line and exit status 2
(:mod:`vtolpc.cli.errors`).
"""

from __future__ import annotations

from pathlib import Path

from vtolpc.scenarios.library import FIGURE3_CASES, Scenario, UnknownScenario, figure3_trajectories, get_scenario
from vtolpc.scenarios.settings import ScenarioFileError

__all__ = [
    "resolve_scenario",
    "show_scenario",
    "check_seed",
    "figure3_runs",
    "FIGURE3_CASES",
]


def resolve_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML scenario file (a path ending in ``.toml``; its
    ``[simulation]`` table is the scenario's timing, seed and delay). Raises ``ValueError`` naming
    the unknown scenario or the bad field of the file.
    """
    if name_or_path.lower().endswith(".toml") or Path(name_or_path).is_file():
        from vtolpc.scenarios.toml_file import load_scenario_file  # pydantic: only for a file

        return load_scenario_file(name_or_path)
    try:
        return get_scenario(name_or_path)
    except UnknownScenario as exc:
        raise ValueError(f"{exc} (or give a scenario file FILE.toml)") from None


def show_scenario(name: str) -> str:
    """The documented TOML example of a built-in scenario (``vtolpc scenarios --show NAME``)."""
    from vtolpc.scenarios.toml_file import scenario_toml

    try:
        return scenario_toml(name)
    except UnknownScenario as exc:
        raise ValueError(str(exc)) from None


def check_seed(seed: int) -> int:
    """Validate ``--seed`` (an integer in ``[0, 2**32)``)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ValueError(f"--seed must be an integer in [0, 4294967295], got {seed!r}.")
    return seed


def figure3_runs(seed: int = 0, meta=None) -> dict:
    """The three columns of Figure 3 (case 1, case 1 disturbed from ``seed``, case 2).

    ``meta``: optional callable ``(scenario, controller) -> dict`` for each run's metadata.
    """
    return figure3_trajectories(check_seed(seed), meta=meta)


__all__ += ["ScenarioFileError"]

"""The ``[simulation]`` settings of a scenario file and the file's error, without the file reader.

:mod:`vtolpc.scenarios.toml_file` validates files with pydantic, which takes a noticeable part of
a short command's start-up to import; ``vtolpc simulate NAME`` needs only these two names (the
defaults of its options, and the error a bad file raises), so they live here and the reader is
imported when a file is read.
"""

from __future__ import annotations

import dataclasses

__all__ = ["ScenarioFileError", "SimulationSettings"]


class ScenarioFileError(ValueError):
    """A scenario file that cannot be read or is invalid; the message names the field."""


@dataclasses.dataclass(frozen=True)
class SimulationSettings:
    """The ``[simulation]`` table: keyword arguments of :func:`vtolpc.simulate` (with the
    scenario's ``t_final``); :meth:`kwargs` returns them."""

    t_final: float = 30.0
    dt: float = 1e-3
    control: str = "continuous"
    control_rate: float | None = None
    seed: int = 0
    delay: bool = False

    def kwargs(self) -> dict:
        return dataclasses.asdict(self)

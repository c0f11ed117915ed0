"""The error of a scenario file, without the file reader.

:mod:`vtolpc.scenarios.toml_file` validates files with pydantic, which takes a noticeable part of
a short command's start-up to import; ``vtolpc simulate NAME`` needs only the error a bad file
raises, so it lives here and the reader is imported when a file is read.
"""

from __future__ import annotations

__all__ = ["ScenarioFileError"]


class ScenarioFileError(ValueError):
    """A scenario file that cannot be read or is invalid; the message names the field."""

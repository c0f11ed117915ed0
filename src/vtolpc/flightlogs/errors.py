"""How a flight log is refused or doubted: one-line errors and warnings that name the file and the field."""

from __future__ import annotations

__all__ = ["FlightLogError", "FlightLogWarning"]


class FlightLogError(ValueError):
    """A flight log or an info file that cannot be used: the message names the file, what is wrong
    (the byte offset, the missing variables or keys) and how to fix it, in one line."""


class FlightLogWarning(UserWarning):
    """A flight log that is read but doubtful (a CRC mismatch): the message names the bytes."""

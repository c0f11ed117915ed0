"""How every command fails: exit codes, the user-facing failure and its one-line message.

Exit status of ``vtolpc``: :data:`EXIT_OK` (0) on success, :data:`EXIT_FAILED` (1) when a
simulation diverges or an output cannot be written or read back, :data:`EXIT_BAD_INPUT` (2) on bad
input (checked before anything is simulated). A failure prints exactly one line,
``vtolpc: error: ...``, on stderr. Messages of the library name its Python parameters
(``t_final``, ``control_rate``, ...); :func:`option_names` rewrites them into the command-line
options (``--t-final``, ``--control-rate``, ...).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from typing import NoReturn, TypeVar

import typer

__all__ = [
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_BAD_INPUT",
    "CLIError",
    "one_line",
    "fail",
    "warn",
    "reports_errors",
    "option_names",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

# Library parameter spellings -> option spellings (applied in this order).
_OPTION_NAMES = (
    (re.compile(r"control='(\w+)'"), r"--control \1"),
    (re.compile(r"(?<![\w'-])control(?= must\b)"), "--control"),
    (re.compile(r"\bcontrol_rate\b"), "--control-rate"),
    (re.compile(r"\bt_final\b"), "--t-final"),
    (re.compile(r"(?<![\w-])dt\b"), "--dt"),
    (re.compile(r"engine='(\w+)'"), r"--engine \1"),
)

F = TypeVar("F", bound=Callable)


class CLIError(Exception):
    """A user-facing failure: one line on stderr and the exit status ``code``.

    Parameters
    ----------
    message : str
        What is wrong and how to fix it (whitespace is folded into one line when shown).
    code : int
        :data:`EXIT_BAD_INPUT` (the default) or :data:`EXIT_FAILED`.
    """

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT):
        super().__init__(message)
        self.code = code


def one_line(message) -> str:
    """``message`` with every run of whitespace (newlines included) folded into one space."""
    return " ".join(str(message).split())


def fail(err: CLIError) -> NoReturn:
    """Print ``vtolpc: error: MESSAGE`` on stderr and exit with ``err.code``."""
    typer.echo(f"vtolpc: error: {one_line(err)}", err=True)
    raise typer.Exit(err.code)


def warn(message: str) -> None:
    """Print ``vtolpc: warning: MESSAGE`` (one line) on stderr; the command goes on."""
    typer.echo(f"vtolpc: warning: {one_line(message)}", err=True)


def reports_errors(command: F) -> F:
    """Decorate a command function so that a :class:`CLIError` it raises ends it through :func:`fail`."""

    @functools.wraps(command)
    def run(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except CLIError as exc:
            fail(exc)

    return run  # type: ignore[return-value]


def option_names(message: str) -> str:
    """A library message with its parameter names written as the command-line options.

    ``"control='digital' needs control_rate (Hz)"`` becomes ``"--control digital needs
    --control-rate (Hz)"``; ``t_final``, ``dt`` and ``engine='x'`` likewise.
    """
    for pattern, name in _OPTION_NAMES:
        message = pattern.sub(name, message)
    return message

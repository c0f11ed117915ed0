"""How every command fails: exit codes, the user-facing failure and its one-line message.

Exit status of ``vtolpc``: :data:`EXIT_OK` (0) on success, :data:`EXIT_FAILED` (1) when a
simulation diverges or an output cannot be written or read back, :data:`EXIT_BAD_INPUT` (2) on bad
input (checked before anything is simulated). A failure prints exactly one line,
``vtolpc: error: ...``, on stderr. A bad value the library refuses carries the name of its
field (:class:`vtolpc.validation.SpecError`: ``t_final``, ``control_rate``, ...);
:func:`spec_error` puts the command-line option that sets it (``--t-final``, ``--control-rate``,
...) in front of the library's own message, which is not reworded.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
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
    "OPTIONS",
    "spec_error",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

OPTIONS = {
    "t_final": "--t-final",
    "dt": "--dt",
    "control": "--control",
    "control_rate": "--control-rate",
    "engine": "--engine",
    "seed": "--seed",
    "delay": "--delay",
    "precision": "--precision",
    "attitude": "--attitude",
    "eps_x": "--eps-x",
    "eps_R_deg": "--eps-deg",
    "t_hold": "--t-hold",
    "chunk": "--chunk",
    "samples": "--samples",
    "center": "--center",
    "radius": "--radius",
    "max_speed": "--max-speed",
    "max_rate": "--max-rate",
    "controllers": "--controller",
}
"""A library field -> the option that sets it, for the commands whose options share these names."""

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


def spec_error(exc: Exception, options: Mapping[str, str] = OPTIONS) -> CLIError:
    """The :class:`CLIError` (exit 2) of a refused value: the library's message after the option
    that sets its field (``exc.field``, looked up in ``options``), or the message alone when the
    field has no option here."""
    field = getattr(exc, "field", None)
    option = options.get(field) if isinstance(field, str) else None
    return CLIError(f"{option}: {exc}" if option else str(exc))

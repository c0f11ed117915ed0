"""What the commands print besides their errors: progress lines and tables.

Progress goes to stderr, and only to a terminal, so that a log holds the results and the one-line
errors only. A table printed to a pipe or a file is as wide as it needs, so its rows stay whole.
"""

from __future__ import annotations

import sys

import typer
from rich.console import Console

__all__ = ["progress", "print_table"]


def progress(message: str) -> None:
    """``message`` on stderr when stderr is a terminal (nothing otherwise)."""
    if sys.stderr.isatty():
        typer.echo(message, err=True)


def print_table(table, width: int = 0) -> None:
    """Print a Rich ``table`` on stdout; in a pipe or a file, at least ``width`` characters wide."""
    console = Console()
    if width and not console.is_terminal:
        console = Console(width=max(console.width, width))
    console.print(table)

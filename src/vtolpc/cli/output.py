"""What the commands print besides their errors: progress lines, progress bars and tables.

Progress goes to stderr, and only to a terminal (and not with ``--quiet``), so that a log holds the
results and the one-line errors only. A long command shows one Rich bar (:func:`progress_bar`: the
steps done of all, elapsed time and ETA). A table printed to a pipe or a file is as wide as it needs,
so its rows stay whole.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

__all__ = ["progress", "progress_bar", "ProgressBar", "print_table"]


def progress(message: str) -> None:
    """``message`` on stderr when stderr is a terminal (nothing otherwise)."""
    if sys.stderr.isatty():
        typer.echo(message, err=True)


class ProgressBar:
    """The steps of one command on a Rich bar; a command reports them in one of two ways.

    :meth:`update` sets how many are done (a callback ``(done, total)`` such as ``run_verify``'s);
    :meth:`begin` announces the next step (a callback called before each step, such as
    ``compare``'s): the steps begun before it are done, and its message is shown beside the bar.
    """

    def __init__(self, bar: Progress, label: str, total: int):
        self._bar = bar
        self._label = label
        self._task = bar.add_task(label, total=total)
        self._begun = 0

    def update(self, done: int, total: int | None = None) -> None:
        """``done`` steps of ``total`` (default: the total given to :func:`progress_bar`) are finished."""
        self._bar.update(self._task, completed=done, total=total)

    def begin(self, message: str = "") -> None:
        """The next step starts (``message`` says which); the ones begun before it are finished."""
        self._bar.update(self._task, completed=self._begun, description=f"{self._label} {message}".rstrip())
        self._begun += 1

    def finish(self) -> None:
        """Every step begun is finished (a :meth:`update` caller's count stays as it set it)."""
        if self._begun:
            self._bar.update(self._task, completed=self._begun, description=self._label)


@contextlib.contextmanager
def progress_bar(label: str, total: int, *, quiet: bool = False) -> Iterator[ProgressBar]:
    """A progress bar of ``total`` steps on stderr, named ``label``, with the elapsed time and the ETA.

    Shown only when stderr is a terminal and ``quiet`` is false (``--quiet``); otherwise the
    :class:`ProgressBar` still takes every call and prints nothing. On leaving the block normally
    the steps begun (:meth:`ProgressBar.begin`) are counted as finished, the last one included.
    """
    console = Console(stderr=True)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=False,
    ) as bar:
        steps = ProgressBar(bar, label, total)
        yield steps
        steps.finish()


def print_table(table, width: int = 0) -> None:
    """Print a Rich ``table`` on stdout; in a pipe or a file, at least ``width`` characters wide."""
    console = Console()
    if width and not console.is_terminal:
        console = Console(width=max(console.width, width))
    console.print(table)

"""``vtolpc report``: a ``verify`` or ``compare`` output folder as one self-contained HTML page.

The page itself is :func:`vtolpc.plots.report.write_report`'s; it is imported inside the function
(the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors

__all__ = ["report"]


@reports_errors
def report(
    run_dir: Annotated[
        Path,
        typer.Argument(
            metavar="DIR",
            help="An output folder of `vtolpc verify --out DIR` or `vtolpc compare --out DIR`.",
            show_default=False,
        ),
    ],
    out: options.out("The HTML page. Default: DIR/report.html.") = None,
):
    """Turn a verify or compare output folder into one HTML page that opens offline.

    The page holds the command that made the folder and its settings, the tables (summary.json and the worst cases, comparison.csv, or table.csv) and every PNG figure, embedded. Prints the path written. Exits 2 when DIR is not such a folder.
    """
    from vtolpc.plots.report import NotAnOutputFolder, folder_kind, write_report

    path = run_dir / "report.html" if out is None else out
    try:
        folder_kind(run_dir)
        checks.check_writable(path, "--out")
        written = write_report(run_dir, path)
    except NotAnOutputFolder as exc:
        raise CLIError(str(exc)) from None
    except OSError as exc:
        raise CLIError(f"could not write --out {str(path)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    typer.echo(str(written))

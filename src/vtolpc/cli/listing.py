"""The registry listings (``vtolpc controllers``, ``vtolpc scenarios``): a table, plain lines or JSON.

On a terminal, a Rich table; otherwise (a pipe, a file, a test runner) one plain line per entry,
its columns padded to line up, under a title line; with ``--json`` a JSON array of objects with
the same fields (``name``, ``kind``, ``description``, ...).
"""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.console import Console

__all__ = ["Json", "print_listing"]

Json = Annotated[
    bool, typer.Option("--json", help="Print a JSON array of objects (name, kind, description, ...) instead.")
]


def _plain(title: str, rows: list[dict]) -> str:
    fields = list(rows[0]) if rows else []
    widths = {f: max(len(str(r[f])) for r in rows) for f in fields[:-1]}
    lines = [f"{title} ({', '.join(fields)}):"]
    for r in rows:
        cells = [str(r[f]).ljust(widths[f]) for f in fields[:-1]] + [str(r[fields[-1]])]
        lines.append("  " + "  ".join(cells))
    return "\n".join(lines)


def print_listing(title: str, rows: list[dict], as_json: bool, shown: dict | None = None) -> None:
    """Print ``rows`` (dicts with the same keys, ``description`` last) as JSON, a table or plain lines.

    ``shown`` maps a field to its text in the table and the plain lines (e.g. ``t_final`` in
    seconds); JSON keeps the values.
    """
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    shown = shown or {}
    text = [{k: shown.get(k, str)(v) for k, v in r.items()} for r in rows]
    console = Console()
    if not console.is_terminal:
        typer.echo(_plain(title, text))
        return
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    fields = list(text[0]) if text else []
    for i, field in enumerate(fields):  # the short columns whole, the description wrapped
        table.add_column(field, style="bold" if i == 0 else None, no_wrap=i < len(fields) - 1)
    for r in text:
        table.add_row(*r.values())
    console.print(table)

"""``python -m vtolpc`` runs the command-line tool."""

from .cli import main

main()

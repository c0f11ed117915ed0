"""``python -m vtolpc`` runs the command-line tool."""

from vtolpc.cli.main import main

main()

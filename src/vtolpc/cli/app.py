"""The ``vtolpc`` Typer application: every command registered under its name.

Importing this module builds the command line only: the command modules import JAX, Equinox,
Matplotlib and vtolpc's numerical modules inside their functions, so that ``vtolpc --help`` answers
at once (a test checks that none of them is imported here).
"""

import typer

from vtolpc.cli.animate import animate
from vtolpc.cli.bench import bench
from vtolpc.cli.cache import cache_app
from vtolpc.cli.compare import compare_command, controllers_command
from vtolpc.cli.compare_laws import compare_laws
from vtolpc.cli.export import export
from vtolpc.cli.figure3 import figure3
from vtolpc.cli.flightlogs import refly_command, replay_command
from vtolpc.cli.references import references_command
from vtolpc.cli.report import report
from vtolpc.cli.saddles import saddles_command
from vtolpc.cli.scenarios import scenarios
from vtolpc.cli.simulate import simulate
from vtolpc.cli.tune import tune_command
from vtolpc.cli.verify import verify_command

__all__ = ["app", "EPILOG"]

EPILOG = (
    "Exit status: 0 success; 2 bad input (one 'vtolpc: error:' line on stderr); "
    "1 the simulation diverged or an output file could not be written. "
    "Compiled simulators are cached in $VTOLPC_CACHE_DIR (default $XDG_CACHE_HOME/vtolpc/jax "
    "or ~/.cache/vtolpc/jax; VTOLPC_CACHE_DIR=off disables it)."
)

app = typer.Typer(
    name="vtolpc",
    help="Modular two-stage position control of underactuated VTOL vehicles (Roza & Maggiore, IEEE TAC 2014).",
    epilog=EPILOG,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

for _name, _command in (
    ("simulate", simulate),
    ("compare-laws", compare_laws),
    ("figure3", figure3),
    ("scenarios", scenarios),
    ("bench", bench),
    ("compare", compare_command),
    ("controllers", controllers_command),
    ("references", references_command),
    ("verify", verify_command),
    ("saddles", saddles_command),
    ("animate", animate),
    ("report", report),
    ("export", export),
    ("replay", replay_command),
    ("refly", refly_command),
    ("tune", tune_command),
):
    app.command(_name, epilog=EPILOG)(_command)
app.add_typer(cache_app, name="cache")

"""``vtolpc scenarios``: the registered scenarios, or one of them as a scenario file.

The scenario library is imported inside the function (the start-up time of ``vtolpc --help``).
"""

from typing import Annotated

import typer

from vtolpc.cli.errors import CLIError, reports_errors
from vtolpc.cli.listing import Json, print_listing

__all__ = ["scenarios"]


@reports_errors
def scenarios(
    show: Annotated[
        str | None,
        typer.Option(
            "--show",
            metavar="NAME",
            help="Print the documented TOML file of scenario NAME (for `simulate --config`).",
            show_default=False,
        ),
    ] = None,
    as_json: Json = False,
):
    """List the registered scenarios (name, kind, suggested duration, description), or print one as a scenario file.

    A scenario's kind is 'perturbed' when it has disturbances, sensor noise or an actuator model, else 'nominal'.
    """
    from vtolpc.cli.config import show_scenario
    from vtolpc.scenarios.library import get_scenario, scenario_names

    if show is not None:
        try:
            typer.echo(show_scenario(show))
        except ValueError as exc:
            raise CLIError(str(exc)) from None
        return
    rows = []
    for name in scenario_names():
        sc = get_scenario(name)
        kind = "perturbed" if sc.perturbed else "nominal"
        rows.append({"name": name, "kind": kind, "t_final": sc.t_final, "description": sc.description})
    print_listing("vtolpc scenarios", rows, as_json, shown={"t_final": lambda t: f"{t:g} s"})

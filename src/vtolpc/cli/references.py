"""``vtolpc references``: the reference kinds a scenario file's ``[reference]`` table names."""

from vtolpc.cli.errors import reports_errors
from vtolpc.cli.listing import Json, print_listing

__all__ = ["references_command"]


@reports_errors
def references_command(as_json: Json = False):
    """List the reference kinds of a scenario file's [reference] table, with their parameters (name=default)."""
    from vtolpc.references.kinds import REFERENCE_KINDS

    rows = [
        {"kind": name, "parameters": k.signature(), "description": k.summary} for name, k in REFERENCE_KINDS.items()
    ]
    print_listing("vtolpc references", rows, as_json)

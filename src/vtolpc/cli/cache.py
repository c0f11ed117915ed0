"""``vtolpc cache info | clear``: what the compiled-kernel and JAX caches hold, and emptying them.

The work is :mod:`vtolpc.cache_admin`'s; it (and with it JAX) is imported inside the functions
(the start-up time of ``vtolpc --help``).
"""

from typing import Annotated

import typer

from vtolpc.cli.errors import CLIError, reports_errors
from vtolpc.cli.listing import print_listing

__all__ = ["cache_app", "info", "clear"]

cache_app = typer.Typer(
    name="cache",
    help="See or clear the caches of compiled code: the native engine's kernels and JAX's compilation cache.",
    no_args_is_help=True,
)

_MB = 2**20


def _size(n_bytes) -> str:
    return "unbounded" if n_bytes is None else f"{n_bytes / _MB:.1f} MB"


@cache_app.command("info")
@reports_errors
def info(
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print a JSON array of objects (name, path, entries, bytes, max_bytes) instead."),
    ] = False,
):
    """Show each cache: its directory, number of entries, total size and bound.

    The kernel cache is held to $VTOLPC_NATIVE_CACHE_MAX_MB megabytes (512 by default), least recently used kernels removed first; JAX's cache is unbounded unless JAX's own jax_compilation_cache_max_size is set.
    """
    from vtolpc.cache_admin import cache_info

    try:
        caches = cache_info()
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    rows = [{"name": name, **fields} for name, fields in caches.items()]
    shown = {"path": lambda p: "off" if p is None else p, "bytes": _size, "max_bytes": _size}
    print_listing("vtolpc cache info", rows, as_json, shown=shown)


@cache_app.command("clear")
@reports_errors
def clear(
    kernels: Annotated[
        bool, typer.Option("--kernels", help="Clear the native engine's compiled kernels only.")
    ] = False,
    jax_cache: Annotated[bool, typer.Option("--jax", help="Clear JAX's compilation cache only.")] = False,
    everything: Annotated[bool, typer.Option("--all", help="Clear both caches (the default).")] = False,
):
    """Remove the cached kernels and compiled executables (both caches unless --kernels or --jax), and print what was removed.

    Asks nothing. Only cache files are removed: other files in the directories stay. A cache directory that belongs to another user is refused. The next run compiles afresh.
    """
    from vtolpc.cache_admin import clear_cache
    from vtolpc.engines.toolchain import UnsafeKernelCache

    which = (
        "kernels"
        if kernels and not (jax_cache or everything)
        else "jax"
        if jax_cache and not (kernels or everything)
        else "all"
    )
    try:
        cleared = clear_cache(which)
    except UnsafeKernelCache as exc:  # a directory of another user
        raise CLIError(str(exc)) from None
    for name, result in cleared.items():
        if result["path"] is None:
            typer.echo(f"{name}: the cache is off (VTOLPC_CACHE_DIR=off); nothing removed")
            continue
        typer.echo(f"{name}: removed {len(result['removed'])} files from {result['path']}")
        for path in result["removed"]:
            typer.echo(f"  {path.name}")

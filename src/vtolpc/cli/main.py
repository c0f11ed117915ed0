"""The ``vtolpc`` console script (``python -m vtolpc`` too): ``simulate | compare-laws | figure3 |
scenarios | bench | compare | controllers | verify``.

Exit status (:mod:`vtolpc.cli.errors`): 0 on success, 2 on bad input (one ``vtolpc: error: ...``
line on stderr, checked before anything is simulated), 1 when a simulation diverges or an output
file cannot be written or read back. Compiled simulators are kept in JAX's persistent compilation
cache (see :mod:`vtolpc.cache`), so repeating a command does not compile again.
"""

import os
import sys

from vtolpc.cli.app import app

__all__ = ["app", "main"]


def _configure_jax() -> None:
    """The process-wide JAX settings the command-line tool runs with (the library sets none).

    float64 (the controller's derivatives and the simulator's accuracy need it) and synchronous
    CPU dispatch (one small call from Python is about three times faster; set
    ``VTOLPC_CPU_ASYNC_DISPATCH=1`` to keep JAX's default). Imported here, not at the top: a
    request for help never imports JAX.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    if os.environ.get("VTOLPC_CPU_ASYNC_DISPATCH", "0") != "1":
        jax.config.update("jax_cpu_enable_async_dispatch", False)


def main() -> None:
    """Entry point of the ``vtolpc`` console script."""
    if not {"-h", "--help"} & set(sys.argv[1:]) and len(sys.argv) > 1:
        _configure_jax()
    app(prog_name="vtolpc")


if __name__ == "__main__":  # pragma: no cover
    main()

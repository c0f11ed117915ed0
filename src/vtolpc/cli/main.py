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
    ``VTOLPC_CPU_ASYNC_DISPATCH=1`` to keep JAX's default), and XLA's C++ log quiet unless
    ``TF_CPP_MIN_LOG_LEVEL`` is set: on some CPUs (AMD Zen 4) XLA prints two long
    ``cpu_aot_loader`` error lines for every program it loads from the persistent cache, a false
    alarm (it counts two LLVM tuning flags as CPU features; the programs load and run), which
    buried the tool's own output. Failures still reach the user as Python errors; set
    ``TF_CPP_MIN_LOG_LEVEL=0`` to see XLA's log. Imported here, not at the top: a request for help
    never imports JAX.
    """
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # read when jaxlib loads, so before the import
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

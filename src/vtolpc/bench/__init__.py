"""The benchmark behind ``vtolpc bench``: every performance row of vtolpc, measured in one run.

Each row is timed next to its baseline in the same run (never against a number from another
machine or day), and every ratio is a median over rounds that time both sides:

:mod:`vtolpc.bench.simulator`
    ``compile_s``, ``continuous_steps_per_s`` and ``digital_steps_per_s`` of
    :func:`vtolpc.simulate` (default engine), with XLA's rows and the kernel alone.
:mod:`vtolpc.bench.controller`
    ``controller_call_us`` (one compiled feedback call from Python) and ``export_call_ns``
    (one call of the float64 C export, timed in C).
:mod:`vtolpc.bench.baseline`
    An adaptive SciPy DOP853 integration of the same closed loop: the ``speedup_vs_scipy``.
:mod:`vtolpc.bench.batch`
    The batched simulator of ``vtolpc verify`` (``batch*`` rows: float64/float32, perturbed,
    observers, tracking, hybrid laws, kernel widths) against XLA's vmapped scan.
:mod:`vtolpc.bench.run`
    :func:`run_benchmark`, which measures them all, and the :data:`TARGETS` recorded with them.

The package imports JAX when imported; the command imports it inside its function.
"""

from vtolpc.bench.run import TARGETS, run_benchmark

__all__ = ["run_benchmark", "TARGETS"]

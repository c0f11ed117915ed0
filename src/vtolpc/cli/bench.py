"""``vtolpc bench``: the benchmark of :mod:`vtolpc.bench`, printed as one JSON object.

The benchmark (and with it JAX) is imported inside the function (the start-up time of
``vtolpc --help``).
"""

import json
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import reports_errors

__all__ = ["bench"]

_BATCH_SIZES = (1, 100, 1000, 10000)


@reports_errors
def bench(
    repeats: Annotated[
        int, typer.Option("--repeats", min=1, help="Timed runs per measurement (the median is reported).")
    ] = 5,
    t_final: options.t_final(hidden=True) = 30.0,
    baseline: Annotated[
        bool, typer.Option("--baseline/--no-baseline", hidden=True, help="Time the SciPy reference.")
    ] = True,
    controller_calls: Annotated[int, typer.Option("--controller-calls", hidden=True, min=1)] = 2000,
    batch_sizes: Annotated[
        list[int] | None,
        typer.Option("--batch-size", hidden=True, min=1, help="Batch sizes of the batched simulator (tests)."),
    ] = None,
    batch: Annotated[bool, typer.Option("--batch/--no-batch", hidden=True, help="Time the batched simulator.")] = True,
):
    """Benchmark the simulator (paper case 1, 30 s at dt = 1 ms) and print ONE JSON object on stdout.

    Measures the cold compile time (persistent cache disabled), continuous and digital (1 kHz) steps per second (median of --repeats runs), one jitted controller call from Python, and the time of an adaptive SciPy DOP853 integration of the same closed loop (skipped if SciPy is missing). Progress goes to stderr.
    """
    checks.timing(t_final, 1e-3, "digital", 1000.0)

    import vtolpc.bench.run as benchmark
    from vtolpc.cache import enable_compilation_cache

    enable_compilation_cache()
    result = benchmark.run_benchmark(
        repeats,
        t_final=t_final,
        baseline=baseline,
        controller_calls=controller_calls,
        batch_sizes=(tuple(batch_sizes) if batch_sizes else _BATCH_SIZES) if batch else (),
        progress=lambda msg: typer.echo(f"[bench] {msg}", err=True),
    )
    typer.echo(json.dumps(result, indent=2, allow_nan=False))

"""The controller rows of ``vtolpc bench``: one feedback call from Python, one call of its C export.

``controller_call_us``
    Median time of one call of :func:`vtolpc.compile_feedback`'s compiled feedback from Python
    with NumPy inputs (``controller_call_plain_jit_us``: the same feedback through a plain
    :func:`jax.jit` returning the full :class:`~vtolpc.ControlOutput`, for reference).
``export_call_ns``
    One call of the controller's float64 C export (:func:`vtolpc.deploy.c_export.export_c`),
    compiled with the strict flags (:data:`vtolpc.deploy.c_binding.STRICT_FLAGS`, ``-O2``) and
    timed **in C** by the generated driver: ``clock_gettime(CLOCK_MONOTONIC)`` around 20,000 calls
    cycling over 64 states near the initial state, the mean per call; the row is the median of 9
    such means. No Python or ctypes overhead is included.
"""

from __future__ import annotations

import statistics
import time

import jax
import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.deploy.c_binding import CompiledExport, c_compiler
from vtolpc.deploy.c_export import export_c
from vtolpc.deploy.feedback import compile_feedback
from vtolpc.model.vehicle import State

__all__ = ["controller_call_rows", "export_call_row"]


def controller_call_rows(controller: AbstractController, initial: State, calls: int) -> dict:
    """``controller_call_us`` (median), its 90th percentile and the plain-jit reference."""
    feedback = compile_feedback(controller)
    rng = np.random.default_rng(0)
    args = [np.asarray(a, dtype=float) for a in initial]
    feedback(*args)
    times = []
    for _ in range(calls):
        xs = (args[0] + 0.01 * rng.standard_normal(3), args[1], args[2], args[3])
        t0 = time.perf_counter_ns()
        feedback(*xs)  # returns NumPy values: the computation has finished
        times.append(time.perf_counter_ns() - t0)
    z0 = controller.initial_state(initial)
    plain_jit = jax.jit(lambda x, v, R, w: controller(State(x, v, R, w), z0))
    jax.block_until_ready(plain_jit(*args))
    plain = []
    for _ in range(min(calls, 500)):
        t0 = time.perf_counter_ns()
        jax.block_until_ready(plain_jit(*args))
        plain.append(time.perf_counter_ns() - t0)
    return {
        "controller_call_plain_jit_us": statistics.median(plain) / 1e3,
        "controller_call_us": statistics.median(times) / 1e3,
        "controller_call_us_p90": float(np.percentile(times, 90)) / 1e3,
    }


def export_call_row(controller: AbstractController, initial: State, *, calls: int = 20_000, repeats: int = 9) -> dict:
    """``{"export_call_ns": median ns, "export_statements": n, "export_call_method": ...}``, or
    ``{"export_call_ns": None, "export_call_note": why}`` without a C compiler."""
    if c_compiler() is None:
        return {"export_call_ns": None, "export_call_note": "no C compiler (cc, gcc or clang): not measured"}
    compiled = CompiledExport(export_c(controller, name="bench"))
    rng = np.random.default_rng(0)
    n = 64
    x = np.asarray(initial.x) + 0.1 * rng.standard_normal((n, 3))
    v = np.tile(np.asarray(initial.v), (n, 1))
    R = np.tile(np.asarray(initial.R), (n, 1, 1))
    w = np.tile(np.asarray(initial.w), (n, 1))
    z = np.tile(np.asarray(controller.initial_state().flatten()), (n, 1))
    rows = compiled.pack(x, v, R, w, z)
    return {
        "export_call_ns": compiled.time_ns(rows, calls=calls, repeats=repeats),
        "export_statements": compiled.export.n_statements,
        "export_call_method": f"clock_gettime in C over {calls} calls, median of {repeats} means; -O2",
    }

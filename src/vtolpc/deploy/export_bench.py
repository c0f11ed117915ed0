"""The ``export_call_ns`` row of ``vtolpc bench``: one call of a controller's float64 C export.

The export (:func:`vtolpc.deploy.c_export.export_c`) is compiled with the strict flags
(:data:`vtolpc.deploy.c_binding.STRICT_FLAGS`, ``-O2``) and timed **in C** by the generated
driver: ``clock_gettime(CLOCK_MONOTONIC)`` around 20,000 calls cycling over 64 states near the
scenario's initial state, the mean per call; the row is the median of 9 such means. No Python
or ctypes overhead is included.
"""

from __future__ import annotations

import numpy as np

from vtolpc.control.composition import AbstractController
from vtolpc.deploy.c_binding import CompiledExport, c_compiler
from vtolpc.deploy.c_export import export_c
from vtolpc.model.vehicle import State

__all__ = ["export_call_row"]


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
    z = np.tile(np.asarray(controller.initial_integral_state()), (n, 1))
    rows = compiled.pack(x, v, R, w, z)
    return {
        "export_call_ns": compiled.time_ns(rows, calls=calls, repeats=repeats),
        "export_statements": compiled.export.n_statements,
        "export_call_method": f"clock_gettime in C over {calls} calls, median of {repeats} means; -O2",
    }

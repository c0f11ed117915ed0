"""What runs a closed loop: XLA (``lax.scan``) or the native engine (the traced loop body
compiled to SIMD C++), and the policy that chooses between them.

The native engine is four parts along its data path: :mod:`~vtolpc.engines.scalarise` (jaxpr to
a scalar program, with :mod:`~vtolpc.engines.integers` for XLA's integer semantics and
:mod:`~vtolpc.engines.random` for JAX's random streams),
:mod:`~vtolpc.engines.emit` (program to C++, with :mod:`~vtolpc.engines.erfinv` for XLA's
``erf_inv``), :mod:`~vtolpc.engines.toolchain` (compiler, flags,
the instruction set and lane width, the kernel cache on disk) and :mod:`~vtolpc.engines.native`
(the loop runner).
None of them imports the domain: only JAX, NumPy, the standard library and :mod:`vtolpc.cache`.
"""

from vtolpc.engines.errors import NativeUnsupported
from vtolpc.engines.native import (
    NativeLoop,
    cached_loop,
    clear_loop_cache,
    packed_call,
    structure_key,
)
from vtolpc.engines.policy import (
    ENGINES,
    EngineReport,
    auto_declines,
    check_engine,
    fallback_lines,
    run_engine,
)
from vtolpc.engines.toolchain import build_cache_disabled, native_available

__all__ = [
    "ENGINES",
    "EngineReport",
    "NativeLoop",
    "NativeUnsupported",
    "auto_declines",
    "build_cache_disabled",
    "cached_loop",
    "check_engine",
    "clear_loop_cache",
    "fallback_lines",
    "native_available",
    "packed_call",
    "run_engine",
    "structure_key",
]

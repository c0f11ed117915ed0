"""What runs a closed loop: XLA (``lax.scan``) or the native engine (the traced loop body
compiled to SIMD C++), and the policy that chooses between them."""

from vtolpc.engines.native import (
    NativeLoop,
    NativeUnsupported,
    cached_loop,
    clear_loop_cache,
    native_available,
    packed_call,
    structure_key,
)
from vtolpc.engines.policy import ENGINES, EngineReport, auto_declines, check_engine, perturbed_engine, run_engine

__all__ = [
    "ENGINES",
    "EngineReport",
    "auto_declines",
    "check_engine",
    "NativeLoop",
    "NativeUnsupported",
    "cached_loop",
    "clear_loop_cache",
    "native_available",
    "packed_call",
    "perturbed_engine",
    "run_engine",
    "structure_key",
]

"""What every benchmark row shares: a median of wall times, the machine's record, strict JSON."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable

import jax
import numpy as np

__all__ = ["median_time", "machine_record", "strict_json"]


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """``(median, all)`` wall times (s) of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def machine_record() -> dict:
    """The machine and the software the numbers were measured on."""
    dev = jax.devices()[0]
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        usable = os.cpu_count() or 1
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "cpu_usable": usable,
        "python": platform.python_version(),
        "jax_version": jax.__version__,
        "jaxlib_version": getattr(__import__("jaxlib"), "__version__", None),
        "numpy_version": np.__version__,
        "backend": jax.default_backend(),
        "device": str(dev),
        "device_kind": getattr(dev, "device_kind", None),
        "x64": bool(jax.config.jax_enable_x64),
    }


def strict_json(obj):
    """``obj`` with NaN and infinities as ``None`` and NumPy scalars as Python's (strict JSON)."""
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj

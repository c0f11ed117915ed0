"""The one JSON describer of vtolpc's values: a module tree as plain data, field by field.

What a run's metadata, a scenario's description, a ``verify`` manifest and a perturbation's
record say of a controller, a vehicle, a disturbance or a sensor: its type and every field, arrays
as nested lists.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import numpy as np

__all__ = ["describe_module"]


def describe_module(obj):
    """A JSON-serialisable description of ``obj``.

    An equinox module becomes ``{"type": "vtolpc.ClassName", field: description, ...}`` (a class
    from outside vtolpc keeps its module path); arrays become nested lists (a 0-d array its
    number); dicts, lists and tuples are described item by item; a callable by its qualified
    name; numbers, strings, booleans and ``None`` stay as they are; anything else is its ``repr``.
    """
    if isinstance(obj, eqx.Module):
        cls = type(obj)
        name = (
            f"vtolpc.{cls.__qualname__}"
            if cls.__module__.startswith("vtolpc.")
            else f"{cls.__module__}.{cls.__qualname__}"
        )
        out = {"type": name}
        for f in dataclasses.fields(obj):
            out[f.name] = describe_module(getattr(obj, f.name))
        return out
    if hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        a = np.asarray(obj)
        return a.item() if a.ndim == 0 else a.tolist()
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): describe_module(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [describe_module(v) for v in obj]
    if callable(obj):
        return getattr(obj, "__qualname__", repr(obj))
    return repr(obj)

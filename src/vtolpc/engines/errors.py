"""The one exception of the native engine: a loop it cannot compile, or cannot load safely."""

from __future__ import annotations

__all__ = ["NativeUnsupported"]


class NativeUnsupported(Exception):
    """The loop body cannot be compiled natively (the reason is the message).

    Raised for a primitive the scalariser does not know, for a missing or failing C++ compiler
    and for a kernel cache that is not safe to load from; ``engine="auto"`` then runs XLA and
    records the message as the engine note.
    """

"""Constructor checks of the references: one-line ``ValueError`` naming the field."""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike

from vtolpc.validation import as_float_array

__all__ = ["finite_scalar"]


def finite_scalar(value: ArrayLike, name: str) -> np.ndarray:
    """A finite scalar (any sign), or a ``ValueError`` naming ``name``."""
    a = as_float_array(value, name)
    if a.shape != () or not np.isfinite(a):
        raise ValueError(f"{name} must be a finite number, got {value!r}.")
    return a

"""Shape aliases for the annotations of the data path (no runtime checking: they document shapes).

``Scalar``, ``Vector3`` and ``Matrix3`` are one traced value of shape ``()``, ``(3,)`` and
``(3, 3)``; the ``Batch`` forms allow any leading batch axes (none included), as the elementwise
kernels of :mod:`vtolpc.geometry` do; the ``Like`` forms are inputs that also accept Python
numbers, lists and NumPy arrays (anything ``jnp.asarray`` takes).
"""

from __future__ import annotations

from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "Scalar",
    "Vector3",
    "Matrix3",
    "ScalarLike",
    "Vector3Like",
    "Matrix3Like",
    "BatchScalar",
    "BatchVector3",
    "BatchMatrix3",
]

Scalar = Float[Array, ""]
Vector3 = Float[Array, " 3"]
Matrix3 = Float[Array, "3 3"]

ScalarLike = Float[ArrayLike, ""]
Vector3Like = Float[ArrayLike, " 3"]
Matrix3Like = Float[ArrayLike, "3 3"]

BatchScalar = Float[Array, "*batch"]
BatchVector3 = Float[Array, "*batch 3"]
BatchMatrix3 = Float[Array, "*batch 3 3"]

r"""Piecewise polynomials in normalised local time, evaluated in JAX.

Segment ``k`` covers ``[t_k, t_{k+1}]`` with duration ``T_k`` and is a polynomial in the local time
``s = (t - t_k) / T_k in [0, 1]``:

.. math:: p(t) = \sum_{i=0}^{n} b_{k,i}\, s^i, \qquad t_k \le t \le t_{k+1}. \tag{P1}

Coefficients in ``s`` (not in ``t - t_k``) keep every ``b_{k,i}`` in the units of the curve, so
Horner's scheme is well conditioned for long and short segments alike. The segment is found with
``jnp.searchsorted``; the result is differentiable in ``t`` to any order (the index is a
selection). Outside ``[t_0, t_N]`` the curve holds its end values.

The NumPy half, :func:`hermite_map`, maps endpoint derivatives to coefficients: the building
block of the minimum-snap solution (:mod:`vtolpc.references.minimum_snap`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from vtolpc.geometry.types import ScalarLike
from vtolpc.references.base import hold

__all__ = ["PiecewisePolynomial", "endpoint_derivative_matrix", "hermite_map"]


def endpoint_derivative_matrix(degree: int, orders: int) -> np.ndarray:
    r"""``A`` with ``A b = (P(0), P'(0), ..., P^{(orders-1)}(0), P(1), ..., P^{(orders-1)}(1))``.

    For ``P(s) = sum_i b_i s^i`` of the given degree: ``P^{(j)}(0) = j! b_j`` and
    ``P^{(j)}(1) = sum_{i >= j} i!/(i-j)! b_i``. Shape ``(2 orders, degree + 1)``.
    """
    A = np.zeros((2 * orders, degree + 1))
    for j in range(orders):
        A[j, j] = math.factorial(j)
        for i in range(j, degree + 1):
            A[orders + j, i] = math.factorial(i) / math.factorial(i - j)
    return A


def hermite_map(orders: int) -> np.ndarray:
    """The inverse of :func:`endpoint_derivative_matrix` for degree ``2 orders - 1`` (square):
    coefficients in ``s`` from derivatives ``0 .. orders-1`` at ``s = 0`` and ``s = 1``."""
    return np.linalg.inv(endpoint_derivative_matrix(2 * orders - 1, orders))


class PiecewisePolynomial(eqx.Module):
    """A piecewise polynomial curve, eq. (P1).

    Parameters
    ----------
    breaks : (N + 1,)
        Strictly increasing times ``t_0 < ... < t_N`` (s).
    coefficients : (N, n + 1, dim)
        ``b_{k,i}``: segment ``k``, power ``i`` of ``s``, component.
    """

    breaks: jnp.ndarray
    rates: jnp.ndarray
    coefficients: jnp.ndarray

    def __init__(self, breaks: Float[ArrayLike, " N+1"], coefficients: Float[ArrayLike, "N n+1 dim"]):
        breaks = np.asarray(breaks, dtype=float)
        coefficients = np.asarray(coefficients, dtype=float)
        if breaks.ndim != 1 or breaks.size < 2 or np.any(np.diff(breaks) <= 0):
            raise ValueError("PiecewisePolynomial breaks must be at least two strictly increasing times.")
        if coefficients.ndim != 3 or coefficients.shape[0] != breaks.size - 1:
            raise ValueError(
                f"PiecewisePolynomial coefficients must have shape (segments = {breaks.size - 1}, degree + 1, dim), "
                f"got {coefficients.shape}."
            )
        self.breaks = jnp.asarray(breaks)
        self.rates = jnp.asarray(1.0 / np.diff(breaks))  # 1/T_k: a product, not a division, per call
        self.coefficients = jnp.asarray(coefficients)

    @property
    def segments(self) -> int:
        """The number of segments ``N``."""
        return int(self.coefficients.shape[0])

    def segment_index(self, t: ScalarLike) -> Int[Array, ""]:
        """The segment that holds ``t`` (the later one at a break; the first or last outside).

        ``jnp.searchsorted`` with ``method="compare_all"``: one vectorised comparison against the
        breaks, no loop, so it traces into any loop body (and the scalarised native engine)."""
        k = jnp.searchsorted(self.breaks, t, side="right", method="compare_all") - 1
        return jnp.clip(k, 0, self.segments - 1)

    def __call__(self, t: ScalarLike, segment: Int[ArrayLike, ""] | None = None) -> Float[Array, " dim"]:
        """``p(t)``, shape ``(dim,)``: eq. (P1) by Horner's scheme.

        Parameters
        ----------
        t : scalar
            Time (s); held in ``[t_0, t_N]``.
        segment : int, optional
            Evaluate this segment's polynomial (extended beyond its interval, no hold) instead of
            the one that holds ``t``: left and right limits at a break.
        """
        if segment is None:
            t = hold(t, self.breaks[0], self.breaks[-1])
            segment = self.segment_index(t)
        s = (t - self.breaks[segment]) * self.rates[segment]
        b = self.coefficients[segment]
        value = b[-1]
        for i in range(b.shape[0] - 2, -1, -1):
            value = value * s + b[i]
        return value

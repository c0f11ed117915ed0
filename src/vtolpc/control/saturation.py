"""Saturation functions (paper Sec. VI).

A saturation ``sigma(s) = (sigma_1(s_1), sigma_2(s_2), sigma_3(s_3))`` is smooth, odd-signed
(``s_i sigma_i(s_i) > 0`` for ``s_i != 0``), has unit slope at zero (``sigma'(0) = I``) and is
bounded, ``|sigma_i| <= M_i``. Class PMPC laws need ``M_3 < g`` so that the thrust always has an
upward component; that is checked when a law is composed with a vehicle.

Two members are provided:

:class:`TanhSaturation`
    ``M tanh(s / M)``, the paper's choice (Sec. VII). It is nowhere exactly linear: ``sigma(s) < s``
    for every ``s > 0``.
:class:`LinearZoneSaturation`
    exactly ``sigma(s) = s`` on ``|s| <= L`` and a smooth bounded tail beyond.
    explains why the saturated PID (11) needs it to reject a mass error with zero offset.

Both are *homogeneous*: ``lam * sigma(s / lam)`` is the same family with every breakpoint scaled
by ``lam``, which is how the nested laws (9)-(11) build their inner levels.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from vtolpc.geometry.types import BatchVector3, ScalarLike, Vector3Like
from vtolpc.validation import positive_diagonal

__all__ = ["AbstractSaturation", "TanhSaturation", "LinearZoneSaturation"]


class AbstractSaturation(eqx.Module):
    """Interface of a componentwise saturation with bounds ``M`` (shape (3,)).

    Subclasses implement :meth:`__call__` (in JAX, traceable and twice differentiable, since the
    controller's ``Rr''`` needs second derivatives of ``Td``) and may override :meth:`inverse`
    (used only by the gain checks, in NumPy) with a closed form.
    """

    bound: eqx.AbstractVar[jnp.ndarray]

    @abc.abstractmethod
    def __call__(self, s: BatchVector3) -> BatchVector3:
        """Apply the saturation componentwise to ``s`` of shape (3,) (or (..., 3))."""

    def scaled(self, factor: ScalarLike) -> AbstractSaturation:
        """The same shape of saturation with bounds ``factor * M``."""
        return eqx.tree_at(lambda sat: sat.bound, self, self.bound * factor)

    def inverse(self, y: float | Vector3Like) -> np.ndarray:
        """``sigma^{-1}(y)`` componentwise for ``|y_i| < M_i`` (NaN where ``|y_i| >= M_i``).

        The default solves ``sigma_i(s) = y_i`` by bisection, which is valid for any strictly
        increasing ``sigma_i``; the library's saturations override it with closed forms. Used by
        the hover-authority analysis (:mod:`vtolpc.control.pmpc.authority`), not inside the simulator.
        """
        y = np.asarray(np.broadcast_to(y, (3,)), dtype=float)
        bound = np.asarray(self.bound, dtype=float)
        ok = np.abs(y) < bound
        yy = np.where(ok, y, 0.0)
        # bracket: sigma is increasing and |sigma(s)| -> M, so grow the bracket until it holds yy
        hi = np.maximum(np.abs(yy), 1.0)
        for _ in range(200):
            if np.all(np.asarray(self(hi)) >= np.abs(yy)):
                break
            hi = hi * 2.0
        lo = -hi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            above = np.asarray(self(mid)) > yy
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        return np.where(ok, 0.5 * (lo + hi), np.nan)


class TanhSaturation(AbstractSaturation):
    """``sigma_i(s) = M_i tanh(s / M_i)``, the saturation used in the paper's Sec. VII.

    Smooth (``C^inf``), odd, ``sigma'(0) = 1``, ``|sigma_i| < M_i``; ``|sigma_i(s)| < |s|`` for
    every ``s != 0``, so it has no exactly linear zone.

    Parameters
    ----------
    bound : float or (3,)
        The bounds ``M_i > 0``. The paper uses ``M_i = 5``.
    """

    bound: jnp.ndarray

    def __init__(self, bound: float | Vector3Like = 5.0):
        self.bound = jnp.asarray(positive_diagonal(bound, "saturation bound M"))

    def __call__(self, s: BatchVector3) -> BatchVector3:
        return self.bound * jnp.tanh(s * (1.0 / self.bound))  # reciprocal: hoisted out of loops

    def inverse(self, y: float | Vector3Like) -> np.ndarray:
        """``M atanh(y / M)`` (NaN where ``|y| >= M``)."""
        bound = np.asarray(self.bound, dtype=float)
        y = np.asarray(np.broadcast_to(y, (3,)), dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = bound * np.arctanh(y / bound)
        return np.where(np.abs(y) < bound, out, np.nan)


def _knee(t: ArrayLike, order: int) -> ArrayLike:
    """``h(t) = t (1 + t^n)^(-1/n)`` for ``t >= 0``: ``h(0) = 0``, ``h' > 0``, ``h < 1``, ``h -> 1``,
    and ``h(t) - t = -t^(n+1)/n + O(t^(2n+1))``, i.e. derivatives 1..n equal those of ``t`` at 0."""
    return t * (1.0 + t**order) ** (-1.0 / order)


class LinearZoneSaturation(AbstractSaturation):
    r"""A saturation that is *exactly* linear on ``|s| <= L`` and smooth everywhere.

    .. math::
        \sigma_i(s) = \begin{cases} s, & |s| \le L_i \\
        \operatorname{sign}(s)\,\big(L_i + c_i\, h\big((|s| - L_i)/c_i\big)\big), & |s| > L_i
        \end{cases}
        \qquad c_i = M_i - L_i,\quad h(t) = \frac{t}{(1 + t^n)^{1/n}}.

    Design. The tail ``h`` is the algebraic "soft-min" ``min(t, 1)``:

    * ``h(0) = 0`` and ``h(t) = t - t^{n+1}/n + O(t^{2n+1})``, so at the joins ``|s| = L`` the
      derivatives of orders ``1..n`` equal those of the identity (1, then zeros): ``sigma`` is
      ``C^n`` (``n = order``, default 4), and ``C^inf`` elsewhere. ``C^2`` is the minimum the
      composition needs (``Rr''`` contains ``sigma''``); with ``n = 4`` the closed-loop vector
      field, which contains ``sigma''``, is itself ``C^2``, so the RK4 simulator loses little
      accuracy when a trajectory crosses a join. (A ``tanh`` tail ``L + c tanh(r/c)`` matches
      only to ``C^2``: its third derivative jumps by ``-2/c^2``.)
    * ``h' = (1 + t^n)^{-(n+1)/n} \in (0, 1]``, so ``sigma`` is strictly increasing with
      ``0 < sigma' <= 1``; hence it is odd, ``s sigma(s) > 0`` for ``s != 0``, ``sigma'(0) = 1``
      (conditions (i)-(iv) of the paper's Sec. VI-A) and ``|sigma| < M`` with ``|sigma| -> M``.
    * The gentlest curvature for the given ``L, M``: ``max |sigma''| = O(1/(M - L))``.

    Parameters
    ----------
    bound : float or (3,)
        The bounds ``M_i > 0``.
    linear : float or (3,)
        The half-widths ``L_i`` of the linear zone, ``0 < L_i < M_i``.
    order : int
        ``n >= 2``, the order of contact at the joins (``sigma`` is ``C^n`` there).

    Raises
    ------
    ValueError
        ``M`` or ``L`` not positive, ``L >= M`` in some component (the message gives the
        component and by how much), or ``order`` not an integer ``>= 2``.
    """

    bound: jnp.ndarray
    linear: jnp.ndarray
    order: int = eqx.field(static=True)

    def __init__(self, bound: float | Vector3Like = 5.0, linear: float | Vector3Like = 3.0, order: int = 4):
        M = positive_diagonal(bound, "LinearZoneSaturation bound M")
        L = positive_diagonal(linear, "LinearZoneSaturation linear L")
        bad = np.flatnonzero(L >= M)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"LinearZoneSaturation linear L must be < bound M in every component (the tail needs "
                f"M - L > 0 to bend); component {i + 1}: L = {L[i]:g} >= M = {M[i]:g} by {L[i] - M[i]:g}."
            )
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 2:
            raise ValueError(
                f"LinearZoneSaturation order must be an integer >= 2 (the joins must be at least C^2), got {order!r}."
            )
        self.bound = jnp.asarray(M)
        self.linear = jnp.asarray(L)
        self.order = int(order)

    def __call__(self, s: BatchVector3) -> BatchVector3:
        L, c = self.linear, self.bound - self.linear
        a = jnp.abs(s)
        inside = a <= L
        # the tail is evaluated on a safe argument so that its unselected branch has finite derivatives
        r = jnp.where(inside, 0.0, a - L)
        tail = jnp.sign(s) * (L + c * _knee(r * (1.0 / c), self.order))
        return jnp.where(inside, s, tail)

    def scaled(self, factor: ScalarLike) -> LinearZoneSaturation:
        """The same saturation with bounds ``factor * M`` and linear zone ``factor * L``."""
        return eqx.tree_at(lambda sat: (sat.bound, sat.linear), self, (self.bound * factor, self.linear * factor))

    def inverse(self, y: float | Vector3Like) -> np.ndarray:
        """Closed form: ``y`` on ``|y| <= L``, else ``sign(y) (L + c t/(1 - t^n)^{1/n})``, ``t = (|y| - L)/c``."""
        M = np.asarray(self.bound, dtype=float)
        L = np.asarray(self.linear, dtype=float)
        y = np.asarray(np.broadcast_to(y, (3,)), dtype=float)
        c, n = M - L, self.order
        a = np.abs(y)
        t = np.clip((a - L) / c, 0.0, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            tail = np.sign(y) * (L + c * t / (1.0 - t**n) ** (1.0 / n))
        out = np.where(a <= L, y, tail)
        return np.where(a < M, out, np.nan)

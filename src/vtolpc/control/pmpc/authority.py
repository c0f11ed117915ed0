"""Hover authority: can a saturated position law hold hover when the true mass differs?

Under a mass error the controller's nominal mass ``m_hat`` differs from the plant's ``m``. At a
hover equilibrium ``v = 0`` and the applied thrust must cancel the true weight,
``Td = -m g e3``. Every law of the paper's Sec. VI has the form ``Td = -m_hat g e3 - m_hat sigma(.)``,
so the outermost saturation must output (vertical component)

.. math:: d(\\rho) = g\\,(\\rho - 1), \\qquad \\rho = m / \\hat m,

the *thrust deficit* per unit nominal mass (m/s^2; multiply by ``m_hat`` for newtons). Each
saturation level is bounded, so an equilibrium exists only if every level can produce the value
it must take at hover. Walking inwards from the outer level, each needed value is the inverse
image of the previous one through that level; the first level whose bound is not larger than its
needed value has no hover equilibrium. The per-law conditions are derived in the
``hover_equilibrium`` methods of :class:`~vtolpc.NestedSaturation` (eq. 9),
:class:`~vtolpc.NestedSaturationIntegral` (eq. 10) and :class:`~vtolpc.SaturatedPID` (eq. 11).

This module is pure NumPy: it analyses gains, it does not simulate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import ArrayLike

if TYPE_CHECKING:
    from vtolpc.control.pmpc.base import AbstractPMPC
    from vtolpc.model.vehicle import Vehicle

__all__ = [
    "AuthorityLevel",
    "HoverEquilibrium",
    "HoverAuthorityError",
    "check_hover_authority",
    "hover_deficit",
    "propagate_levels",
]


class HoverAuthorityError(ValueError):
    """A position law cannot hold hover for some mass ratio in the checked range.

    Attributes
    ----------
    equilibrium : HoverEquilibrium
        The worst failing case (its ``failing_level`` names the saturation level).
    """

    def __init__(self, message: str, equilibrium: HoverEquilibrium):
        super().__init__(message)
        self.equilibrium = equilibrium


@dataclasses.dataclass(frozen=True)
class AuthorityLevel:
    """One saturation level at hover.

    Attributes
    ----------
    name : str
        The level, e.g. ``"lam1 sigma (lam1*M3)"``.
    needed : float
        ``|value|`` the level must output at the hover equilibrium (m/s^2, per unit nominal mass).
    available : float
        Its authority: the supremum of its output, e.g. ``lam1 * M3`` (m/s^2).
    """

    name: str
    needed: float
    available: float

    @property
    def ok(self) -> bool:
        """Whether the level can output ``needed`` (strictly inside its bound)."""
        return bool(self.needed < self.available)

    @property
    def shortfall(self) -> float:
        """``max(0, needed - available)`` (m/s^2)."""
        return max(0.0, float(self.needed - self.available))

    @property
    def margin(self) -> float:
        """``available - needed`` (m/s^2); negative when the level cannot hold hover."""
        return float(self.available - self.needed)


@dataclasses.dataclass(frozen=True)
class HoverEquilibrium:
    """The hover equilibrium of a position law for one mass ratio.

    Attributes
    ----------
    law : str
        Name of the law's class.
    mass_ratio : float
        ``rho = m_true / m_nominal``.
    deficit : float
        ``d = g (rho - 1)``: what the outer saturation must output (m/s^2).
    nominal_mass : float
        ``m_hat`` (kg), to express authorities in newtons.
    levels : tuple of AuthorityLevel
        From the outermost inwards, up to and including the first failing one.
    offset : (3,) array or None
        Steady position error ``x - x*`` at the equilibrium (m); ``None`` if none exists.
    integral_state : (p,) array or None
        ``z`` at the equilibrium (``None`` if none exists; empty for a static law).
    """

    law: str
    mass_ratio: float
    deficit: float
    nominal_mass: float
    levels: tuple
    offset: np.ndarray | None
    integral_state: np.ndarray | None

    @property
    def exists(self) -> bool:
        """Whether every level has the authority, i.e. a hover equilibrium exists."""
        return all(level.ok for level in self.levels)

    @property
    def failing_level(self) -> AuthorityLevel | None:
        """The first level (from the outside) that cannot supply what hover needs."""
        return next((level for level in self.levels if not level.ok), None)

    @property
    def offset_norm(self) -> float:
        """``|x - x*|`` at the equilibrium (m); ``inf`` if there is none."""
        return float(np.linalg.norm(self.offset)) if self.offset is not None else float("inf")

    def describe(self) -> str:
        """One line: the failing level with needed, available and shortfall, or the offset."""
        head = (
            f"{self.law} at m_true/m_nominal = {self.mass_ratio:.4g} "
            f"(outer saturation must supply the thrust deficit g(rho - 1) = {self.deficit:.4g} m/s^2)"
        )
        bad = self.failing_level
        if bad is not None:
            m = self.nominal_mass
            return (
                f"{head}: cannot hold hover: level '{bad.name}' must supply {bad.needed:.4g} m/s^2 "
                f"({bad.needed * m:.4g} N) but its authority is {bad.available:.4g} m/s^2 "
                f"({bad.available * m:.4g} N), a shortfall of {bad.shortfall:.4g} m/s^2 ({bad.shortfall * m:.4g} N)"
            )
        return f"{head}: holds hover with steady position offset {self.offset_norm:.4g} m"


def hover_deficit(mass_ratio: float, gravity: float) -> float:
    """``d = g (rho - 1)``: the vertical output the outer saturation must supply at hover (m/s^2).

    From ``Td = -m_hat g e3 - m_hat sigma(.) = -m g e3`` (eq. 9-11)."""
    return float(gravity) * (float(mass_ratio) - 1.0)


def propagate_levels(
    levels: Sequence[tuple[str, float, Callable[[float], float]]], value: float
) -> tuple[tuple[AuthorityLevel, ...], float | None]:
    """Walk a chain of saturation levels inwards from the value the outermost must output.

    Parameters
    ----------
    levels : sequence of ``(name, available, inverse)``
        ``available`` the level's bound; ``inverse(y)`` the input at which it outputs ``y``.
    value : float
        What the outermost level must output.

    Returns
    -------
    records : tuple of AuthorityLevel
        Up to and including the first level that cannot output its needed value.
    preimage : float or None
        The innermost input (``None`` when some level fails).
    """
    records = []
    for name, available, inverse in levels:
        rec = AuthorityLevel(name, abs(float(value)), float(available))
        records.append(rec)
        if not rec.ok:
            return tuple(records), None
        value = float(inverse(value))
    return tuple(records), value


def _mass_ratios(mass_ratio: float | ArrayLike, samples: int) -> np.ndarray:
    r = np.atleast_1d(np.asarray(mass_ratio, dtype=float))
    if r.ndim != 1 or r.size not in (1, 2) or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(
            f"mass_ratio must be m_true/m_nominal > 0, as one number or a (low, high) pair, got {mass_ratio!r}."
        )
    if r.size == 1:
        return r
    lo, hi = float(r.min()), float(r.max())
    if not (isinstance(samples, (int, np.integer)) and samples >= 2):
        raise ValueError(f"samples must be an integer >= 2 (grid points over the mass-ratio range), got {samples!r}.")
    # the needed authority grows with |rho - 1| for saturations with sigma' <= 1, so the ends are the
    # worst cases; the grid (with rho = 1) also covers saturations without that property
    return np.unique(np.concatenate([np.linspace(lo, hi, samples), [1.0] if lo <= 1.0 <= hi else []]))


def check_hover_authority(
    pmpc: AbstractPMPC,
    nominal: Vehicle,
    mass_ratio: float | tuple[float, float] = (0.8, 1.25),
    *,
    max_offset: float | None = None,
    samples: int = 9,
    raise_on_failure: bool = True,
) -> list[HoverEquilibrium]:
    """Check that a position law can hold hover for every true mass in a range.

    For each ``rho = m_true / m_nominal`` on a grid over ``mass_ratio`` the law's
    ``hover_equilibrium`` walks its saturation levels inwards (see the module docstring and the
    per-law derivations): level ``k`` must output a value ``y_k`` with ``|y_k| < (its bound)``,
    starting from ``y_0 = g (rho - 1)`` at the outer saturation. A law with an integrator
    (eq. 10, 11) then holds hover with the integrator supplying the deficit; the static law (9)
    holds it with the steady offset reported in ``offset``.

    Parameters
    ----------
    pmpc : AbstractPMPC
        A law implementing ``hover_equilibrium(mass_ratio, vehicle)``.
    nominal : Vehicle
        The controller's nominal vehicle (``m_hat``, ``g``).
    mass_ratio : float or (low, high)
        ``m_true / m_nominal``; default ``(0.8, 1.25)``, a 20 % error either way.
    max_offset : float, optional
        Also reject equilibria whose steady position offset ``|x - x*|`` exceeds this (m).
    samples : int
        Grid points over a range (the ends and ``rho = 1`` are always included).
    raise_on_failure : bool
        Raise :class:`HoverAuthorityError` (a ``ValueError``) for the worst failing ratio;
        otherwise just return the equilibria.

    Returns
    -------
    list of HoverEquilibrium
        One per mass ratio, in increasing order.

    Raises
    ------
    HoverAuthorityError
        Some ratio has no equilibrium (the message names the level, the needed and available
        authority and the shortfall), or its offset exceeds ``max_offset``.
    """
    if max_offset is not None and not (np.isfinite(max_offset) and max_offset >= 0):
        raise ValueError(f"max_offset must be a finite distance >= 0 (m), got {max_offset!r}.")
    eqs = [pmpc.hover_equilibrium(float(r), nominal) for r in _mass_ratios(mass_ratio, samples)]
    if not raise_on_failure:
        return eqs
    failing = [e for e in eqs if not e.exists]
    if failing:
        # an equilibrium that does not exist has a failing level, which mypy cannot narrow
        worst = max(failing, key=lambda e: e.failing_level.shortfall)  # type: ignore[union-attr]
        lo = min(e.mass_ratio for e in failing)
        hi = max(e.mass_ratio for e in failing)
        raise HoverAuthorityError(
            f"{worst.describe()}. No hover equilibrium for m_true/m_nominal in [{lo:.4g}, {hi:.4g}] "
            f"(checked {mass_ratio!r}); raise that level's bound or the outer ones' gains.",
            worst,
        )
    if max_offset is not None:
        worst = max(eqs, key=lambda e: e.offset_norm)
        if worst.offset_norm > max_offset:
            raise HoverAuthorityError(
                f"{worst.describe()}, more than max_offset = {max_offset:g} m by {worst.offset_norm - max_offset:.4g} m.",
                worst,
            )
    return eqs

"""Parameter checks shared by the module constructors, the scenarios and the analyses.

Each raises ``ValueError`` naming the parameter and the rule it breaks, so that a bad gain is
reported where it is written, not as a NaN thirty seconds into a simulation. Named options
(precision, attitude criterion, control mode, ...) are checked by :func:`check_choice`, seeds of
the random streams by :func:`check_seed`. :func:`require_x64` checks the one JAX setting the
library needs (float64) and raises ``RuntimeError`` naming the fix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import numpy as np

__all__ = [
    "SpecError",
    "require_x64",
    "as_float_array",
    "positive_scalar",
    "nonnegative_scalar",
    "positive_diagonal",
    "spd_matrix",
    "finite_vector",
    "check_choice",
    "check_seed",
    "SEED_BOUND",
]


class SpecError(ValueError):
    """A bad value of a run's specification or settings. ``field`` is the name of the offending
    field (``"dt"``, ``"control_rate"``, ``"engine"``, ...), for a caller that names it its own way
    (the command line's option, a scenario file's key)."""

    def __init__(self, message: str, field: str):
        super().__init__(message)
        self.field = field


SEED_BOUND = 2**32
"""Seeds of the random streams are integers in ``[0, SEED_BOUND)`` (a uint32 key)."""


def require_x64(what: str) -> None:
    """Refuse to build ``what`` unless JAX computes in float64.

    ``import vtolpc`` changes no JAX setting, and JAX's default is float32: the reference
    derivatives (the jets of eq. (6), see ``docs/derivations.md``) and the simulator's tolerances
    are meaningless in single precision. The check reads the effective setting, so a scoped
    ``with jax.enable_x64(True):`` passes too.

    Parameters
    ----------
    what : str
        What is being built, named in the error (``"a Vehicle"``).

    Raises
    ------
    RuntimeError
        When ``jax_enable_x64`` is off, with the call that turns it on.
    """
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(
            "vtolpc computes in float64: call jax.config.update('jax_enable_x64', True) at the start "
            f"of your program (or set JAX_ENABLE_X64=1) before building {what}."
        )


def _choice_list(choices: Sequence[str] | Mapping[str, str]) -> str:
    """``'a', 'b' or 'c'``; with a mapping choice -> gloss, ``'a' (gloss) or 'b' (gloss)``."""
    if isinstance(choices, Mapping):
        items = [f"{c!r} ({gloss})" if gloss else repr(c) for c, gloss in choices.items()]
    else:
        items = [repr(c) for c in choices]
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} or {items[-1]}"


def check_choice(what: str, value, choices: Sequence[str] | Mapping[str, str]):
    """``value`` if it is one of ``choices``, else a ``ValueError`` listing them.

    Parameters
    ----------
    what : str
        The parameter's name as the caller spells it (e.g. ``"precision"``, ``"--attitude"``).
    value
        The given value.
    choices : sequence of str, or mapping str -> str
        The allowed values; a mapping adds a short gloss of each to the message, e.g.
        ``{"full": "R* itself", "tilt": "R* e3 only"}``.

    Returns
    -------
    The value, unchanged.
    """
    try:
        ok = value in choices
    except TypeError:  # an unhashable value is not a name
        ok = False
    if not ok:
        raise SpecError(f"{what} must be {_choice_list(choices)}, got {value!r}.", what)
    return value


def check_seed(value, what: str = "seed") -> int:
    """``value`` as an ``int`` if it is an integer in ``[0, 2**32)`` (not a bool), else a ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < SEED_BOUND:
        raise SpecError(f"{what} must be an integer in [0, 2**32), got {value!r}.", what)
    return int(value)


def as_float_array(value, name: str) -> np.ndarray:
    """``value`` as a float array, or a ``ValueError`` naming the parameter (not NumPy's message)."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or an array of numbers, got {value!r}.") from None


def positive_scalar(value, name: str) -> np.ndarray:
    """A finite scalar ``> 0``."""
    a = as_float_array(value, name)
    if a.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {a.shape}.")
    if not np.isfinite(a) or a <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return a


def nonnegative_scalar(value, name: str) -> np.ndarray:
    """A finite scalar ``>= 0`` (a gain that may be switched off)."""
    a = as_float_array(value, name)
    if a.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {a.shape}.")
    if not np.isfinite(a) or a < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
    return a


def positive_diagonal(value, name: str) -> np.ndarray:
    """A positive definite diagonal gain, given as a scalar (times I), a 3-vector or a
    diagonal 3x3 matrix; returned as its diagonal (3,)."""
    a = as_float_array(value, name)
    if a.shape == ():
        a = np.full(3, float(a))
    elif a.shape == (3, 3):
        off = a - np.diag(np.diag(a))
        if np.any(off != 0):
            raise ValueError(f"{name} must be diagonal (positive definite diagonal gain); it has off-diagonal entries.")
        a = np.diag(a).copy()
    elif a.shape != (3,):
        raise ValueError(f"{name} must be a scalar, a 3-vector or a diagonal 3x3 matrix, got shape {a.shape}.")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be positive definite: every diagonal entry > 0, got {a.tolist()}.")
    return a


def spd_matrix(value, name: str) -> np.ndarray:
    """A symmetric positive definite 3x3 matrix (a scalar means that multiple of I)."""
    a = as_float_array(value, name)
    if a.shape == ():
        a = float(a) * np.eye(3)
    elif a.shape == (3,):
        a = np.diag(a)
    if a.shape != (3, 3):
        raise ValueError(f"{name} must be a scalar, a 3-vector or a 3x3 matrix, got shape {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinity.")
    if np.max(np.abs(a - a.T)) > 1e-12 * max(1.0, np.max(np.abs(a))):
        raise ValueError(f"{name} must be symmetric.")
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0:
        raise ValueError(f"{name} must be positive definite; its smallest eigenvalue is {eig.min():.4g}.")
    return a


def finite_vector(value, name: str, size: int = 3) -> np.ndarray:
    """A finite vector of shape ``(size,)``."""
    a = as_float_array(value, name)
    if a.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinity: {a.tolist()}.")
    return a

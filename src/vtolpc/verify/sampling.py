"""The initial conditions of a Monte Carlo verification: sampled about a point, or read from a file.

* The first samples are the **special attitudes**, at the ball's centre with zero velocity and
  angular velocity: the identity, the upside-down ``diag(1, -1, -1)`` (which *is* the rotation by
  pi about e1, so it is listed once), and the rotations by pi about e2 and e3,
  ``diag(-1, 1, -1)`` and ``diag(-1, -1, 1)``: 4 distinct rotations. With ``center="initial"``
  (the default) the upside-down one is exactly the paper's case 2. With ``center="target"`` the
  pi-about-e3 sample starts at hover with a 180 deg heading error, an equilibrium of every smooth
  attitude law (the measure-zero exception of "almost global"): it is reported as not converged.
* The others: attitude uniform on SO(3) (Haar; Shoemake's map of three uniforms to a unit
  quaternion), position uniform in the ball of radius ``radius`` about the centre (the scenario's
  ``x0`` or ``x*``), velocity and body angular velocity uniform in balls of radius ``max_speed``
  and ``max_rate`` (default 0). The twelve uniforms per sample come from
  ``jax.random.uniform(PRNGKey(seed))`` or, with ``sobol=True``, from a scrambled Sobol sequence
  (``scipy.stats.qmc.Sobol(d=12, seed=seed)``).
* Or the initial conditions of a CSV file with the columns ``x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz``
  (quaternion scalar-first, normalised on reading unless already of unit norm to 1e-12; other
  columns are ignored, so a ``samples.csv`` written by ``verify`` can be read back); no special
  attitudes are added.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import warnings
from pathlib import Path

import jax
import numpy as np

from vtolpc.geometry.rotations import rotation_from_quaternion

try:  # optional: scrambled Sobol sampling (``sobol=True``)
    from scipy.stats import qmc
except ImportError:  # pragma: no cover - scipy not installed
    qmc = None

__all__ = [
    "INITIAL_COLUMNS",
    "SPECIAL_ATTITUDES",
    "InitialConditions",
    "sample_initial_conditions",
    "read_csv_rows",
    "read_initial_csv",
]

INITIAL_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz")

# Scalar-first quaternions of the special attitudes: I, diag(1,-1,-1) (upside-down = pi about e1),
# pi about e2 = diag(-1,1,-1), pi about e3 = diag(-1,-1,1).
SPECIAL_ATTITUDES = (
    ("identity", (1.0, 0.0, 0.0, 0.0)),
    ("upside-down (pi about e1)", (0.0, 1.0, 0.0, 0.0)),
    ("pi about e2", (0.0, 0.0, 1.0, 0.0)),
    ("pi about e3", (0.0, 0.0, 0.0, 1.0)),
)


@dataclasses.dataclass(frozen=True)
class InitialConditions:
    """``n`` initial states as arrays: ``x, v, w`` (n, 3), ``q`` (n, 4) scalar-first; ``labels``
    names the special attitudes (``""`` for the others)."""

    x: np.ndarray
    v: np.ndarray
    q: np.ndarray
    w: np.ndarray
    labels: tuple

    def __len__(self):
        return len(self.x)

    def table(self) -> np.ndarray:
        """(n, 13) array in the order of :data:`INITIAL_COLUMNS`."""
        return np.concatenate([self.x, self.v, self.q, self.w], axis=1)

    def rotations(self) -> np.ndarray:
        return rotation_from_quaternion(self.q)

    def sha256(self) -> str:
        return hashlib.sha256(np.ascontiguousarray(self.table(), dtype="<f8").tobytes()).hexdigest()


def _ball(u3, radius):
    """Uniform points in the ball of ``radius`` from three uniforms per row."""
    r = radius * np.cbrt(u3[:, 0])
    cos_t = 1.0 - 2.0 * u3[:, 1]
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    phi = 2.0 * np.pi * u3[:, 2]
    return r[:, None] * np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)


def _shoemake(u3):
    """Haar-uniform unit quaternions (scalar-first) from three uniforms per row (Shoemake 1992)."""
    u1, u2, u3_ = u3.T
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    t1, t2 = 2.0 * np.pi * u2, 2.0 * np.pi * u3_
    return np.stack([b * np.cos(t2), a * np.sin(t1), a * np.cos(t1), b * np.sin(t2)], axis=1)


def _uniforms(n, seed, sobol):
    if n == 0:
        return np.zeros((0, 12))
    if sobol:
        if qmc is None:
            raise ValueError(
                "Sobol sampling needs scipy, which is not installed: pip install scipy (or sample without --sobol)."
            )
        eng = qmc.Sobol(d=12, scramble=True, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "balance properties" warning for n not a power of 2
            return np.asarray(eng.random(n))
    return np.asarray(jax.random.uniform(jax.random.PRNGKey(seed), (n, 12), dtype=float))


def sample_initial_conditions(
    n: int,
    center,
    *,
    radius: float = 1.0,
    max_speed: float = 0.0,
    max_rate: float = 0.0,
    seed: int = 0,
    sobol: bool = False,
    special: bool = True,
) -> InitialConditions:
    """``n`` initial conditions about ``center`` (see the module docstring); the first
    ``min(n, 4)`` are the special attitudes when ``special``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"samples must be an integer >= 1, got {n!r}.")
    for name, val in (("radius", radius), ("max_speed", max_speed), ("max_rate", max_rate)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {val!r}.")
    center = np.asarray(center, float).reshape(3)
    n_special = min(n, len(SPECIAL_ATTITUDES)) if special else 0
    u = _uniforms(n - n_special, int(seed), sobol)
    x = np.concatenate([np.tile(center, (n_special, 1)), center + _ball(u[:, 3:6], radius)])
    v = np.concatenate([np.zeros((n_special, 3)), _ball(u[:, 6:9], max_speed)])
    w = np.concatenate([np.zeros((n_special, 3)), _ball(u[:, 9:12], max_rate)])
    q = np.concatenate([np.array([q for _, q in SPECIAL_ATTITUDES[:n_special]]).reshape(-1, 4), _shoemake(u[:, 0:3])])
    labels = tuple(name for name, _ in SPECIAL_ATTITUDES[:n_special]) + ("",) * (n - n_special)
    return InitialConditions(x, v, q, w, labels)


def read_csv_rows(path: Path, what: str, expected: str):
    """``(header, rows)`` of a CSV file (header cells stripped; ``rows`` includes the header row
    first, so ``enumerate(rows[1:], start=2)`` gives file line numbers). ``ValueError`` naming
    ``what`` when the file cannot be read or is empty (``expected`` says what it needs)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror or exc}.") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ValueError(f"{path} is empty; it needs {expected}.")
    return [h.strip() for h in rows[0]], rows


def read_initial_csv(path) -> InitialConditions:
    """Initial conditions from a CSV file with a header naming :data:`INITIAL_COLUMNS` (any order,
    extra columns ignored). Raises ``ValueError`` with the file, line and column of a bad value."""
    path = Path(path)
    header, rows = read_csv_rows(path, "initial conditions", f"a header with the columns {','.join(INITIAL_COLUMNS)}")
    missing = [c for c in INITIAL_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path} lacks the column(s) {','.join(missing)} (needs {','.join(INITIAL_COLUMNS)}).")
    idx = [header.index(c) for c in INITIAL_COLUMNS]
    data = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        vals = []
        for c, i in zip(INITIAL_COLUMNS, idx):
            try:
                val = float(row[i])
            except (IndexError, ValueError):
                got = row[i] if i < len(row) else "<missing>"
                raise ValueError(f"{path} line {line}: column {c} must be a number, got {got!r}.") from None
            if not math.isfinite(val):
                raise ValueError(f"{path} line {line}: column {c} is not finite ({val!r}).")
            vals.append(val)
        qn = math.sqrt(sum(a * a for a in vals[6:10]))
        if qn < 1e-9:
            raise ValueError(f"{path} line {line}: the quaternion qw,qx,qy,qz is zero.")
        if abs(qn - 1.0) > 1e-12:  # keep a unit quaternion's bits (re-runs of samples.csv are exact)
            vals[6:10] = [a / qn for a in vals[6:10]]
        data.append(vals)
    if not data:
        raise ValueError(f"{path} has a header but no initial conditions.")
    a = np.asarray(data, float)
    return InitialConditions(a[:, 0:3], a[:, 3:6], a[:, 6:10], a[:, 10:13], ("",) * len(a))

"""Monte Carlo verification of almost-global stability (Theorem 4.6).

Theorem 4.6 claims that the composed feedback makes ``(x*, 0, R*, 0)`` almost globally
asymptotically stable. :func:`run_verify` checks that claim statistically: it draws many initial
conditions, flies them in batches (:mod:`vtolpc.sim.batch`, ``jax.vmap`` over a compiled loop that
keeps only running summaries), and reports the fraction that converged with a Wilson 95 %
interval, settling-time quantiles and the worst cases with their initial conditions.

Sampling (:func:`sample_initial_conditions`)
--------------------------------------------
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
  (quaternion scalar-first, normalised on reading unless already of unit norm to 1e-12; other columns are ignored, so a
  ``samples.csv`` written here can be read back); no special attitudes are added.

Convergence criteria
--------------------
A sample **converged** when it never diverged and ``|x - x*| < eps_x`` and the geodesic angle of
``R*^T R`` is ``< eps_R`` at every logged instant of the last ``t_hold`` seconds (defaults
0.05 m, 2 deg, 5 s). Its **settling time** is the first time after which ``|x - x*| < eps_x``
holds to the end (``None`` if it is still outside at ``t_final``). A sample **diverged** when its
state became non-finite or left the :class:`~vtolpc.DivergenceBounds` (its time is reported).

Why a sample did not converge (``reason``)
------------------------------------------
With ``N`` the number of steps, ``H = round(t_hold / dt)`` and ``L`` the last logged instant at
which a tolerance was violated (``last_violation``), each sample gets one of :data:`REASONS`:

``converged``
    Never diverged and ``L < N - H``: both tolerances hold over the last ``t_hold``.
``diverged``
    It diverged (the cell reads ``diverged at T s``, ``T`` its ``diverge_time``).
``not settled within the horizon``
    ``N - H <= L < N``: it is within both tolerances at ``t_final`` but entered them less than
    ``t_hold`` before the end, so it was still settling. A horizon of ``t_final + t_hold`` gives
    every such sample a whole ``t_hold`` inside (if it stays there); ``summary.json`` suggests it
    (``suggested_t_final``, see :func:`suggested_horizon`) when these are the only failures.
``settled outside the tolerance``
    ``L = N``: it ends outside a tolerance, e.g. at a steady offset or at another equilibrium (the
    hover with a heading error of pi). The summaries keep no velocity, so a sample still on its
    way at ``t_final`` is counted here too; re-run it alone (``vtolpc simulate --initial
    samples.csv --row I``) to see which.

``summary.json`` counts them in ``reasons``.

Output (``out_dir``)
--------------------
``manifest.json``
    The run's settings; ``resume=True`` refuses a directory whose manifest differs.
``chunks/chunk_NNNNN.npz``
    The summaries of one chunk, written atomically as soon as it is done, with the SHA-256 of its
    arrays: a resumed run recomputes (with a warning) a chunk that is truncated or corrupted.
``summary.json``, ``samples.csv``
    The report, assembled from the chunk files once all exist: the same bytes whether the run was
    interrupted and resumed or not, and whatever the number of worker threads (no timings in it).
    ``summary.json``: ``samples, converged, not_converged, diverged, fraction_converged``, ``ci95``
    (Wilson score interval), ``settle_time_quantiles`` (p50/p90/p95/p99/max over the converged
    samples), ``special`` (the special attitudes' results), ``failing_indices``, ``worst_cases``
    (diverged first, then not converged, then the slowest to settle; each with its initial
    condition) and ``extremes``. ``samples.csv``: one row per sample in input order, the metrics
    then the initial-condition columns (re-run failing rows with ``--initial samples.csv``);
    ``None`` is an empty cell.

Several controllers, perturbations, backends
--------------------------------------------
With a mapping ``{name: controller}`` every controller flies the same samples; each gets
``out_dir/<name>/summary.json`` and ``samples.csv`` (chunks in ``chunks/<name>/``), the top-level
report is the first controller's plus a ``comparison`` block (side by side, paired counts, exact
McNemar p-values), also written as ``comparison.md`` and ``comparison.csv``. ``perturbations``
(disturbance, sensor noise, mixer, delay) run the perturbed loop of :func:`vtolpc.simulate`, sample
``i`` with the seed ``(seed + i) mod 2**32``. Chunks run in threads of this process or on a Dask
cluster (:mod:`vtolpc.verify.backends`); this process writes every chunk file, so the report does not
depend on where they ran.

Safety of the directory
-----------------------
(:mod:`vtolpc.verify.store`) Every file is written atomically (a temporary file of the same
folder renamed over it); ``DIR/.lock`` keeps a second run out of the folder while one runs; a
folder holding another run's results is refused unless ``resume`` (continue it) or ``overwrite``
(replace it). The runner writes no figures: :func:`vtolpc.plots.verify.write_verify_report` draws
them from a finished folder.

Throughput
----------
A chunk is one call of a compiled, vmapped loop, which XLA runs on one core; threads (or Dask
workers) run chunks side by side. :mod:`vtolpc.verify.throughput` measures vehicle-steps/s. Of
one step at ``N = 1000`` about 80 % is the controller (eq. 6 with its nested JVPs).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import jax
import numpy as np

from vtolpc.model.disturbances import describe_perturbation
from vtolpc.sim.batch import batch_summaries
from vtolpc.sim.simulate import DivergenceBounds, SimulationConfig
from vtolpc.verify.backends import Task, ThreadBackend, run_tasks
from vtolpc.verify.store import (
    MANIFEST,
    RunLock,
    check_contents,
    check_destination,
    clear_results,
    load_chunk,
    remove_stale_temporaries,
    report_dirs,
    save_chunk,
    write_atomic,
)

try:  # optional: scrambled Sobol sampling (``sobol=True``)
    from scipy.stats import qmc
except ImportError:  # pragma: no cover - scipy not installed
    qmc = None

__all__ = [
    "VerifyConfig",
    "InitialConditions",
    "sample_initial_conditions",
    "read_initial_csv",
    "read_csv_rows",
    "run_verify",
    "wilson_interval",
    "default_workers",
    "SPECIAL_ATTITUDES",
    "INITIAL_COLUMNS",
    "REASONS",
    "suggested_horizon",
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

_SUMMARY_VERSION = 1

REASONS = ("converged", "diverged", "not settled within the horizon", "settled outside the tolerance")
"""Why a sample did (not) converge, in the order of ``summary.json``'s ``reasons`` (module docstring)."""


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
        return _quat_to_matrix(self.q)

    def sha256(self) -> str:
        return hashlib.sha256(np.ascontiguousarray(self.table(), dtype="<f8").tobytes()).hexdigest()


def _quat_to_matrix(q):
    """Rotation matrices of (n, 4) scalar-first quaternions (normalised), NumPy, exact for the special ones."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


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


@dataclasses.dataclass(frozen=True)
class VerifyConfig:
    """Settings of a verification run (all but the sampling)."""

    t_final: float
    dt: float = 1e-3
    control: str = "digital"
    control_rate: float | None = 1000.0
    eps_x: float = 0.05
    eps_R_deg: float = 2.0
    t_hold: float = 5.0
    chunk: int = 256
    precision: str = "float64"
    attitude: str = "full"
    engine: str = "auto"

    def simulation(self):
        cfg = SimulationConfig.make(self.t_final, self.dt, self.control, self.control_rate)
        for name, val in (("eps_x", self.eps_x), ("eps_R_deg", self.eps_R_deg), ("t_hold", self.t_hold)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {val!r}.")
        if self.eps_R_deg >= 180:
            raise ValueError(f"eps_R_deg must be < 180 degrees, got {self.eps_R_deg!r}.")
        if self.t_hold > self.t_final:
            raise ValueError(f"t_hold = {self.t_hold:g} s must not exceed t_final = {self.t_final:g} s.")
        if isinstance(self.chunk, bool) or not isinstance(self.chunk, (int, np.integer)) or self.chunk < 1:
            raise ValueError(f"chunk must be an integer >= 1, got {self.chunk!r}.")
        if self.precision not in ("float64", "float32"):
            raise ValueError(f"precision must be 'float64' or 'float32', got {self.precision!r}.")
        if self.attitude not in ("full", "tilt"):
            raise ValueError(f"attitude must be 'full' (R* itself) or 'tilt' (R* e3 only), got {self.attitude!r}.")
        if self.engine not in ("auto", "native", "xla"):
            raise ValueError(f"engine must be 'auto', 'native' or 'xla', got {self.engine!r}.")
        return cfg


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> list:
    """Wilson score interval ``[low, high]`` for ``k`` successes in ``n`` trials (95 % by default)."""
    if n <= 0:
        return [0.0, 1.0]
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return [max(0.0, centre - half), min(1.0, centre + half)]


# ----------------------------------------------------------------------------- the run
def default_workers() -> int:
    """Usable CPU cores (XLA runs one vmapped call on one core; threads run chunks side by side)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _pytree_sha256(tree) -> str:
    """Fingerprint of a controller or vehicle: its structure (classes, static fields) and array values."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    h = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        a = np.asarray(leaf)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _simulate_chunk(controller, plant, x, v, R, w, vcfg: VerifyConfig, bounds, perturbations=None, seeds=None) -> dict:
    """Summaries of one chunk of samples, padded to ``vcfg.chunk`` (one compiled shape for all chunks).

    A pure function of its arguments (NumPy arrays and pytrees), so it can run in a thread or on a
    Dask worker alike.
    """
    n = len(x)
    pad = vcfg.chunk - n
    if pad > 0:
        idx = np.concatenate([np.arange(n), np.zeros(pad, int)])
        x, v, R, w = x[idx], v[idx], R[idx], w[idx]
        seeds = None if seeds is None else seeds[idx]
    report: dict = {}
    s = batch_summaries(
        controller,
        plant,
        x,
        v,
        R,
        w,
        vcfg.simulation(),
        eps_x=vcfg.eps_x,
        eps_R_deg=vcfg.eps_R_deg,
        bounds=bounds,
        precision=vcfg.precision,
        seeds=seeds,
        attitude=vcfg.attitude,
        engine=vcfg.engine,
        report=report,
        **(perturbations or {}),
    )
    out = {k: val[:n] for k, val in s.items()}
    out["engine"] = np.asarray(report["engine"])  # which engine ran the chunk (reported in summary.json)
    out["engine_note"] = np.asarray(report.get("engine_note", ""))
    return out


def _per_sample(s: dict, cfg, vcfg: VerifyConfig) -> dict:
    """Turn raw step indices into the reported per-sample quantities."""
    n, dt = cfg.n_steps, cfg.dt
    hold = int(round(vcfg.t_hold / dt))
    diverged = s["bad_step"] >= 0
    converged = ~diverged & (s["last_violation"] < n - hold)
    # settle at t_{k+1} after the last sample k outside; None when still outside at t_final or diverged
    settle = np.where(diverged | (s["last_out_x"] >= n), np.nan, (s["last_out_x"] + 1) * dt)
    final_angle = np.degrees(np.arccos(np.clip(s["final_cos"], -1.0, 1.0)))
    diverge_time = np.where(diverged, s["bad_step"] * dt, np.nan)
    ends_outside = s["last_violation"] >= n
    reason = np.where(converged, REASONS[0], np.where(ends_outside, REASONS[3], REASONS[2])).astype(object)
    reason[diverged] = [f"{REASONS[1]} at {t:.6g} s" for t in diverge_time[diverged]]
    hybrid = {"switches": s["switches"]} if "switches" in s else {}  # a hybrid controller's jumps
    return {
        **hybrid,
        "converged": converged,
        "diverged": diverged,
        "diverge_time": diverge_time,
        "settle_time": settle,
        "max_tilt_deg": np.where(  # inf: no healthy sample observed (bad initial state)
            np.isfinite(s["min_b3z"]), np.degrees(np.arccos(np.clip(s["min_b3z"], -1.0, 1.0))), np.nan
        ),
        "max_z": s["max_z"],
        "max_thrust": s["max_thrust"],
        "min_thrust": s["min_thrust"],
        "max_torque": s["max_torque"],
        "final_error": s["final_error"],
        "final_attitude_error_deg": final_angle,
        "reason": reason,
    }


_METRIC_COLUMNS = (
    "converged",
    "diverged",
    "diverge_time",
    "settle_time",
    "max_tilt_deg",
    "max_z",
    "max_thrust",
    "min_thrust",
    "max_torque",
    "final_error",
    "final_attitude_error_deg",
)


_TEXT_COLUMNS = ("reason",)  # after the metrics in samples.csv


def _switch_counts(switches) -> dict:
    """A hybrid controller's jumps per sample: the largest, the mean and how many samples jumped."""
    n = np.asarray(switches, float)
    return {"max": int(n.max()), "mean": float(n.mean()), "samples_with_switches": int(np.sum(n > 0))}


def _reason_counts(reasons) -> dict:
    """``{reason: count}`` over :data:`REASONS` (a ``diverged at T s`` cell counts as ``diverged``)."""
    kinds = [REASONS[1] if r.startswith(REASONS[1]) else r for r in reasons]
    return {r: kinds.count(r) for r in REASONS}


def suggested_horizon(counts: Mapping, t_final: float, t_hold: float) -> float | None:
    """A ``t_final`` under which the samples that were still settling would be judged, or ``None``.

    Only when every failure is ``not settled within the horizon`` (``counts`` as ``summary.json``'s
    ``reasons``, with at least one): each entered both tolerances after ``t_final - t_hold`` and by
    ``t_final``, so ``t_final + t_hold`` gives each a whole ``t_hold`` inside; the suggestion adds a
    margin of 10 % and rounds up to a multiple of 5 s.
    """
    if not t_final > 0 or not counts.get(REASONS[2]) or any(counts.get(r) for r in REASONS[1:] if r != REASONS[2]):
        return None
    return 5.0 * math.ceil(1.1 * (t_final + t_hold) / 5.0)


def _num(v):
    v = float(v)
    return None if not math.isfinite(v) else v


def _extreme(a, f):
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(f(a)) if a.size else None


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    v = float(v)
    return "" if not math.isfinite(v) else repr(v)


def _write_report(
    out_dir: Path, manifest: dict, ic: InitialConditions, m: dict, worst: int, extra=None, seeds=None
) -> dict:
    n = len(ic)
    k = int(np.sum(m["converged"]))
    st = m["settle_time"][m["converged"]]
    st = st[np.isfinite(st)]
    q = (0.5, 0.9, 0.95, 0.99)
    quant: dict[str, float | None] = {
        f"p{int(round(p * 100))}": float(np.quantile(st, p)) if st.size else None for p in q
    }
    quant["max"] = float(st.max()) if st.size else None
    table = ic.table()

    def case(i):
        d = {"index": int(i)}
        if ic.labels[i]:
            d["label"] = ic.labels[i]
        d["initial"] = {c: _num(table[i, j]) for j, c in enumerate(INITIAL_COLUMNS)}
        if seeds is not None:
            d["seed"] = int(seeds[i])  # re-run: vtolpc simulate SCENARIO --initial samples.csv --row i --seed S
        for c in _METRIC_COLUMNS:
            v = m[c][i]
            d[c] = bool(v) if c in ("converged", "diverged") else _num(v)
        d["reason"] = str(m["reason"][i])
        if "switches" in m:
            d["switches"] = int(m["switches"][i])
        return d

    # worst first: diverged (earliest first), then not converged (largest final error), then slowest settling
    order = sorted(
        range(n),
        key=lambda i: (
            0 if m["diverged"][i] else (1 if not m["converged"][i] else 2),
            m["diverge_time"][i] if m["diverged"][i] else 0.0,
            -m["final_error"][i]
            if not m["converged"][i]
            else -(m["settle_time"][i] if np.isfinite(m["settle_time"][i]) else np.inf),
            i,
        ),
    )
    failing = [i for i in range(n) if not m["converged"][i]]
    reasons = _reason_counts([str(r) for r in m["reason"]])
    summary = {
        "version": _SUMMARY_VERSION,
        "settings": manifest,
        "samples": n,
        "converged": k,
        "not_converged": n - k,
        "diverged": int(np.sum(m["diverged"])),
        "fraction_converged": k / n,
        "ci95": wilson_interval(k, n),
        "settle_time_quantiles": quant,
        "special": [case(i) for i in range(n) if ic.labels[i]],
        "failing_indices": failing,
        "reasons": reasons,
        "suggested_t_final": suggested_horizon(
            reasons, float(manifest.get("t_final", 0.0)), float(manifest.get("t_hold", 0.0))
        ),
        "worst_cases": [case(i) for i in order[:worst]],
        "extremes": {  # over the samples' healthy parts (None when no sample has one)
            "max_tilt_deg": _extreme(m["max_tilt_deg"], np.max),
            "max_z": _extreme(m["max_z"], np.max),
            "max_thrust": _extreme(m["max_thrust"], np.max),
            "min_thrust": _extreme(m["min_thrust"], np.min),
            "max_torque": _extreme(m["max_torque"], np.max),
        },
        **({"switches": _switch_counts(m["switches"])} if "switches" in m else {}),
        **(extra or {}),
    }
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    write_atomic(out_dir / "summary.json", lambda p: p.write_text(text))
    lines = [",".join(("index", "label") + _METRIC_COLUMNS + _TEXT_COLUMNS + INITIAL_COLUMNS)]
    for i in range(n):
        lines.append(
            ",".join(
                [str(i), ic.labels[i]]
                + [_fmt(m[c][i]) for c in _METRIC_COLUMNS]
                + [str(m[c][i]) for c in _TEXT_COLUMNS]
                + [repr(float(a)) for a in table[i]]
            )
        )
    csv_text = "\n".join(lines) + "\n"
    write_atomic(out_dir / "samples.csv", lambda p: p.write_text(csv_text))
    return summary


_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def _controller_map(controller) -> dict:
    """``{name: controller}``: a mapping as given (names become directory names), or one controller."""
    if not isinstance(controller, Mapping):
        return {"controller": controller}
    if not controller:
        raise ValueError("give at least one controller to verify.")
    for name in controller:
        if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS or name.startswith("."):
            raise ValueError(
                f"controller name {name!r} must be a non-empty string of letters, digits, '.', '_' or '-' "
                "(it names a directory)."
            )
        if name in ("chunks",):
            raise ValueError(f"controller name {name!r} is reserved (it is a directory of the run).")
    return dict(controller)


def _mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value for the discordant pairs (binomial test of only_a vs only_b)."""
    m = only_a + only_b
    if m == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(m, i) for i in range(k + 1)) / 2.0**m
    return min(1.0, 2.0 * tail)


def _comparison(names, metrics, summaries, ic) -> dict:
    """Side-by-side rows (one per controller) and paired counts against the first controller."""
    z0 = ic.x[:, 2]
    rows = []
    for name in names:
        m, sm = metrics[name], summaries[name]
        fall = np.asarray(m["max_z"], float) - z0
        rows.append(
            {
                "controller": name,
                "samples": sm["samples"],
                "converged": sm["converged"],
                "fraction_converged": sm["fraction_converged"],
                "ci95": sm["ci95"],
                "diverged": sm["diverged"],
                "settle_p50": sm["settle_time_quantiles"]["p50"],
                "settle_p90": sm["settle_time_quantiles"]["p90"],
                "settle_max": sm["settle_time_quantiles"]["max"],
                "max_tilt_deg": sm["extremes"]["max_tilt_deg"],
                "max_fall": _extreme(fall, np.max),
                "max_thrust": sm["extremes"]["max_thrust"],
                "max_torque": sm["extremes"]["max_torque"],
            }
        )
    ref = names[0]
    a = np.asarray(metrics[ref]["converged"], bool)
    paired = []
    for name in names[1:]:
        b = np.asarray(metrics[name]["converged"], bool)
        only_a, only_b = int(np.sum(a & ~b)), int(np.sum(~a & b))
        paired.append(
            {
                "reference": ref,
                "other": name,
                "both": int(np.sum(a & b)),
                "only_reference": only_a,
                "only_other": only_b,
                "neither": int(np.sum(~a & ~b)),
                "mcnemar_p": _mcnemar_p(only_a, only_b),
                "only_reference_indices": [int(i) for i in np.flatnonzero(a & ~b)][:100],
                "only_other_indices": [int(i) for i in np.flatnonzero(~a & b)][:100],
            }
        )
    return {"rows": rows, "paired": paired}


_COMPARISON_COLUMNS = (
    ("controller", "controller"),
    ("converged", "converged"),
    ("samples", "samples"),
    ("fraction_converged", "fraction"),
    ("ci95", "95% CI"),
    ("diverged", "diverged"),
    ("settle_p50", "settle p50 s"),
    ("settle_p90", "settle p90 s"),
    ("settle_max", "settle max s"),
    ("max_tilt_deg", "max tilt deg"),
    ("max_fall", "max fall m"),
    ("max_thrust", "max u N"),
    ("max_torque", "max torque N m"),
)


def comparison_cells(row: dict) -> list:
    """The row of a side-by-side table as strings (``-`` for None)."""
    out = []
    for key, _ in _COMPARISON_COLUMNS:
        v = row[key]
        if v is None:
            out.append("-")
        elif key == "ci95":
            out.append(f"[{v[0]:.4f}, {v[1]:.4f}]")
        elif key == "fraction_converged":
            out.append(f"{v:.4f}")
        elif isinstance(v, float):
            out.append(f"{v:.4g}")
        else:
            out.append(str(v))
    return out


def _write_comparison(out_dir: Path, comparison: dict) -> None:
    heads = [h for _, h in _COMPARISON_COLUMNS]
    md = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    md += ["| " + " | ".join(comparison_cells(r)) + " |" for r in comparison["rows"]]
    if comparison["paired"]:
        md += [
            "",
            "Paired against the first controller (same samples): converged by both / only the first /",
            "only the other / neither, and the exact McNemar p-value.",
            "",
            "| reference | other | both | only reference | only other | neither | McNemar p |",
            "|---|---|---|---|---|---|---|",
        ]
        md += [
            f"| {p['reference']} | {p['other']} | {p['both']} | {p['only_reference']} | {p['only_other']} | {p['neither']} | {p['mcnemar_p']:.3g} |"
            for p in comparison["paired"]
        ]
    text = "\n".join(md) + "\n"
    write_atomic(out_dir / "comparison.md", lambda p: p.write_text(text))
    keys = [k for k, _ in _COMPARISON_COLUMNS if k != "ci95"] + ["ci95_low", "ci95_high"]
    lines = [",".join(keys)]
    for r in comparison["rows"]:
        vals = [r[k] for k in keys[:-2]] + list(r["ci95"])
        lines.append(",".join("" if v is None else (repr(v) if isinstance(v, float) else str(v)) for v in vals))
    csv_text = "\n".join(lines) + "\n"
    write_atomic(out_dir / "comparison.csv", lambda p: p.write_text(csv_text))


def run_verify(
    controller,
    plant,
    ic: InitialConditions,
    vcfg: VerifyConfig,
    out_dir,
    *,
    resume: bool = False,
    overwrite: bool = False,
    max_chunks: int | None = None,
    describe: dict | None = None,
    worst: int = 10,
    progress: Callable[[int, int], None] | None = None,
    bounds=None,
    threads: int | None = None,
    backend=None,
    perturbations: dict | None = None,
    seed: int = 0,
) -> dict | None:
    """Verify by Monte Carlo; write the chunk files and, once all exist, the report.

    The stability claim checked is that of Theorem 4.6 for the composed feedback, eq. (6).
    The run holds ``out_dir/.lock`` while it writes (a second run into the same folder is refused)
    and writes every file atomically; it draws no figures (see
    :func:`vtolpc.plots.verify.write_verify_report`).

    Parameters
    ----------
    controller : AbstractController, or a mapping ``{name: AbstractController}``
        The feedback(s). With several, every one flies the same samples (a paired comparison):
        each gets ``out_dir/<name>/summary.json`` and ``samples.csv``; ``out_dir/summary.json`` and
        ``samples.csv`` are those of the first (the reference) plus a ``comparison`` block, and
        ``out_dir/comparison.md`` / ``comparison.csv`` put them side by side.
    plant : Vehicle, the simulated vehicle.
    ic : InitialConditions
    vcfg : VerifyConfig
    out_dir : directory (created).
    resume : bool
        Continue the run in ``out_dir``: its manifest must exist and match this run's (settings,
        initial conditions, fingerprints of the controllers and plant); the chunk files that pass
        their checksum are kept, the others (missing, truncated, corrupted: a warning names each)
        are run.
    overwrite : bool
        Replace the run in ``out_dir``: its manifest, chunk files and report are removed first.
        Without ``resume`` or ``overwrite`` a folder that holds a run's results is refused
        (:class:`vtolpc.verify.store.OutputDirectoryError`) and left untouched.
    max_chunks : run at most this many chunks now (the report is written only when all are done).
    describe : extra JSON settings stored in the manifest (scenario, sampling).
    progress : called as ``progress(samples_done, samples_total)`` after each chunk (the total
        counts every controller's samples).
    threads : chunks simulated at once in threads of this process (default
        :func:`default_workers`, the usable CPU cores); ignored when ``backend`` is given.
    backend : :class:`vtolpc.verify.backends.ThreadBackend` or :class:`~vtolpc.verify.backends.DaskBackend`.
        Every chunk is one call of the same compiled shape, so the result does not depend on it.
    perturbations : dict, optional
        ``disturbance, measurement, actuator, delay`` as in :func:`vtolpc.simulate` (a scenario's
        wind, sensor noise, mixer); sample ``i`` then draws its random streams as
        ``simulate(..., seed=(seed + i) mod 2**32)`` does, so every sample re-runs exactly alone.
    seed : int
        Base of the per-sample seeds (with ``perturbations`` only).

    Returns
    -------
    dict or None
        The summary, or ``None`` when chunks remain.

    Raises
    ------
    ValueError
        Bad settings, or a resume onto a run with other settings (naming them); its subclass
        :class:`~vtolpc.verify.store.OutputDirectoryError` when ``out_dir`` is in use by another
        run, holds another run's results, or (``resume``) holds no run. Nothing is deleted then.
    """
    controllers = _controller_map(controller)
    names = list(controllers)
    multi = len(names) > 1
    bounds = DivergenceBounds() if bounds is None else bounds
    cfg = vcfg.simulation()
    out_dir = Path(out_dir)
    perturbations, seeds = _check_perturbations(perturbations, seed, len(ic))
    manifest = _manifest(controllers, plant, ic, vcfg, cfg, bounds, describe, perturbations, seed)
    check_destination(out_dir, resume=resume, overwrite=overwrite)  # before the folder is created
    chunk_dirs = {name: out_dir / "chunks" / name if multi else out_dir / "chunks" for name in names}
    with RunLock(out_dir):
        _open_directory(out_dir, manifest, chunk_dirs.values(), resume=resume, overwrite=overwrite)
        n = len(ic)
        n_chunks = -(-n // vcfg.chunk)
        span = lambda i: (i * vcfg.chunk, min(n, (i + 1) * vcfg.chunk))  # noqa: E731
        path = lambda name, i: chunk_dirs[name] / f"chunk_{i:05d}.npz"  # noqa: E731
        missing = [(name, i) for name in names for i in range(n_chunks) if load_chunk(path(name, i), *span(i)) is None]
        total = n * len(names)
        done = total - sum(span(i)[1] - span(i)[0] for _, i in missing)
        if progress:
            progress(done, total)
        todo = missing if max_chunks is None else missing[: max(0, int(max_chunks))]
        R = ic.rotations()
        tasks = []
        for name, i in todo:
            lo, hi = span(i)
            args = (
                ic.x[lo:hi],
                ic.v[lo:hi],
                R[lo:hi],
                ic.w[lo:hi],
                vcfg,
                bounds,
                perturbations or None,
                None if seeds is None else seeds[lo:hi],
            )
            tasks.append(Task((name, i), _simulate_chunk, (f"controller:{name}", "plant"), args))
        shared = {f"controller:{name}": c for name, c in controllers.items()}
        shared["plant"] = plant
        if backend is None:
            backend = ThreadBackend(default_workers() if threads is None else max(1, int(threads)))
        for (name, i), s in run_tasks(tasks, shared, backend):
            lo, hi = span(i)
            save_chunk(path(name, i), {"lo": np.asarray(lo), "hi": np.asarray(hi), **s})
            done += hi - lo
            if progress:
                progress(done, total)
        if len(todo) < len(missing):
            return None
        metrics = {}
        engines, notes = set(), set()
        for name in names:
            raw = {}
            for i in range(n_chunks):
                arrays = load_chunk(path(name, i), *span(i))
                if arrays is None:
                    raise ValueError(
                        f"{path(name, i)} changed while the run held {out_dir / '.lock'}; run again with --resume."
                    )
                for k, a in arrays.items():
                    if k in ("engine", "engine_note"):
                        (engines if k == "engine" else notes).add(str(a))
                    elif k not in ("lo", "hi"):
                        raw.setdefault(k, []).append(a)
            raw = {k: np.concatenate(v) for k, v in raw.items()}
            if len(raw["bad_step"]) != n:
                raise ValueError(
                    f"{out_dir}: the chunk files of {name} hold {len(raw['bad_step'])} samples, expected {n}."
                )
            metrics[name] = _per_sample(raw, cfg, vcfg)
        ran = {"engine_used": "+".join(sorted(engines)) or None}
        if notes - {""}:
            ran["engine_note"] = "; ".join(sorted(notes - {""}))
        return _write_reports(out_dir, manifest, ic, metrics, worst, ran, seeds)


def _check_perturbations(perturbations, seed, n: int):
    """``(perturbations, seeds)``: the perturbations given (``None``/``False`` dropped), checked, and
    the per-sample seeds ``(seed + i) mod 2**32`` (``None`` without perturbations)."""
    perturbations = {k: v for k, v in (perturbations or {}).items() if v is not None and v is not False}
    if not perturbations:
        return {}, None
    bad = sorted(set(perturbations) - {"disturbance", "measurement", "actuator", "delay"})
    if bad:
        raise ValueError(f"unknown perturbation(s) {', '.join(bad)}; use disturbance, measurement, actuator, delay.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}.")
    return perturbations, (int(seed) + np.arange(n, dtype=np.int64)) % 2**32


def _manifest(controllers, plant, ic, vcfg, cfg, bounds, describe, perturbations, seed) -> dict:
    """The run's settings as stored in ``manifest.json`` (what a resume must match)."""
    manifest = {
        "version": _SUMMARY_VERSION,
        **(describe or {}),
        "t_final": cfg.t_final,
        "dt": cfg.dt,
        "control": cfg.control,
        "control_rate": cfg.control_rate,
        "eps_x": float(vcfg.eps_x),
        "eps_R_deg": float(vcfg.eps_R_deg),
        "t_hold": float(vcfg.t_hold),
        "chunk": int(vcfg.chunk),
        "precision": vcfg.precision,
        "attitude": vcfg.attitude,
        "engine": vcfg.engine,
        "samples": len(ic),
        "initial_sha256": ic.sha256(),
        "controllers": list(controllers),
        "controller_sha256": {name: _pytree_sha256(c) for name, c in controllers.items()},
        "plant_sha256": _pytree_sha256(plant),
        "bounds": dataclasses.asdict(bounds),
    }
    if perturbations:
        manifest["perturbations"] = {
            k: (bool(v) if k == "delay" else describe_perturbation(v)) for k, v in sorted(perturbations.items())
        }
        manifest["perturbation_seed"] = int(seed)
        manifest["perturbations_sha256"] = _pytree_sha256(
            [perturbations.get(k) for k in ("disturbance", "measurement", "actuator")]
        )
    return manifest


def _open_directory(out_dir: Path, manifest: dict, chunk_dirs, *, resume: bool, overwrite: bool) -> None:
    """Make ``out_dir`` ready for this run (its lock held): on ``resume`` check that its manifest
    is this run's; otherwise (re)check that it holds no results, or clear them with ``overwrite``,
    and write the manifest. Temporary files of a killed run are removed."""
    check_contents(out_dir, resume=resume, overwrite=overwrite)  # again, now that the lock is held
    mpath = out_dir / MANIFEST
    if resume:
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot resume: {mpath} is unreadable ({exc}).") from None
        canonical = json.loads(json.dumps(manifest))
        if old != canonical:
            diff = sorted(k for k in set(old) | set(canonical) if old.get(k) != canonical.get(k))
            raise ValueError(f"cannot resume: {out_dir} holds a run with other settings ({', '.join(diff)}).")
    remove_stale_temporaries(out_dir)
    if overwrite:
        clear_results(out_dir)
    for d in chunk_dirs:
        d.mkdir(parents=True, exist_ok=True)
    if not resume:
        text = json.dumps(manifest, indent=2) + "\n"
        write_atomic(mpath, lambda p: p.write_text(text))


def _write_reports(out_dir: Path, manifest: dict, ic, metrics: dict, worst: int, ran: dict, seeds) -> dict:
    """``summary.json`` and ``samples.csv`` (per controller and, with several, the comparison files);
    the top-level summary."""
    names = list(metrics)
    if len(names) == 1:
        return _write_report(out_dir, manifest, ic, metrics[names[0]], worst, extra=ran, seeds=seeds)
    summaries = {}
    for name, d in report_dirs(out_dir, names).items():
        d.mkdir(exist_ok=True)
        summaries[name] = _write_report(
            d, {**manifest, "controller": name}, ic, metrics[name], worst, extra=ran, seeds=seeds
        )
    comparison = _comparison(names, metrics, summaries, ic)
    summary = _write_report(
        out_dir,
        {**manifest, "controller": names[0]},
        ic,
        metrics[names[0]],
        worst,
        extra={**ran, "comparison": comparison},
        seeds=seeds,
    )
    _write_comparison(out_dir, comparison)
    return summary

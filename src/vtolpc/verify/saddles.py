r"""Near-saddle Monte Carlo: how fast attitude laws leave the half-turn equilibria under noise.

Every smooth AC law has equilibria besides ``I`` (Bhat & Bernstein 2000); for eq. (13) they are
the attitude errors ``Rt = R_i``, the rotations by pi about ``e_1, e_2, e_3``. Hovering at the set
point the reference is ``Rr = R*``, so the vehicle attitudes ``R* R_i`` are equilibria of the
composition. Near them a smooth law leaves slowly (exponentially, from a small start), and a small
measurement noise can hold it back (Mayhew, Sanfelice & Teel, IEEE TAC 56(11), 2011); a hybrid
law (:mod:`vtolpc.control.attitude.hybrid`) turns away at once.

:func:`saddle_escape` starts ``n`` vehicles at rest at ``x*`` with attitudes drawn uniformly in the
geodesic ball of ``radius_deg`` about each ``R* R_i`` (``R* R_i exp(phi)``, ``phi`` uniform in the
ball), flies each controller for ``t_escape`` seconds under a scenario's measurement noise, and
counts a sample as *left* when its attitude error ``angle(R*^T R)`` at ``t_escape`` is below
``180 - leave_deg`` degrees: out of ``leave_deg`` of the set of half-turns, which holds every
saddle.
"""

from __future__ import annotations

import numpy as np

from vtolpc.geometry.rotations import exp_so3
from vtolpc.model.vehicle import State
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.validation import positive_scalar

__all__ = ["SADDLES", "near_saddle_attitudes", "saddle_escape", "saddle_table"]

#: The saddles of eq. (13): attitude errors ``Rt`` of a rotation by pi about a principal axis.
SADDLES = {
    "pi about e1": np.diag([1.0, -1.0, -1.0]),
    "pi about e2": np.diag([-1.0, 1.0, -1.0]),
    "pi about e3": np.diag([-1.0, -1.0, 1.0]),
}


def near_saddle_attitudes(center, n: int, radius_deg: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations ``center exp(phi)``, ``phi`` uniform in the ball of radius ``radius_deg``."""
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = np.radians(radius_deg) * rng.uniform(size=(n, 1)) ** (1.0 / 3.0)
    return np.asarray(center) @ np.asarray(exp_so3(direction * radius))


def saddle_escape(
    controllers: dict,
    plant,
    measurement,
    *,
    samples: int = 100,
    radius_deg: float = 1.0,
    t_escape: float = 2.0,
    leave_deg: float = 10.0,
    dt: float = 1e-3,
    seed: int = 0,
    engine: str = "auto",
) -> list[dict]:
    """The near-saddle Monte Carlo of the module docstring.

    Parameters
    ----------
    controllers : dict
        ``{name: controller}``, all with the same target (``x*``, ``R*``).
    plant : Vehicle
    measurement : MeasurementNoise or None
        The sensor noise (e.g. ``paper-case1-disturbed``'s); sample ``i`` is seeded ``seed + i``.
    samples : int
        Vehicles per saddle (the same attitudes and noise for every controller).
    radius_deg, t_escape, leave_deg, dt : float
        The neighbourhood's radius, the horizon (s), the margin that counts as left, the step.

    Returns
    -------
    list of dict
        One row per saddle and controller: ``saddle``, ``controller``, ``samples``, ``left`` (how
        many), ``fraction_left``, ``median_error_deg`` (at ``t_escape``) and, for a hybrid
        controller, ``mean_switches``.
    """
    if int(samples) < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}.")
    for name, value in (("radius_deg", radius_deg), ("t_escape", t_escape), ("leave_deg", leave_deg)):
        positive_scalar(value, name)
    first = next(iter(controllers.values()))
    Rs, xs = np.asarray(first.target.attitude, float), np.asarray(first.target.position, float)
    timing = Timing(t_escape, dt)
    perturbations = Perturbations(measurement=measurement)
    rng = np.random.default_rng(seed)
    n = int(samples)
    rows = []
    for saddle, Ri in SADDLES.items():
        R0 = near_saddle_attitudes(Rs @ Ri, n, radius_deg, rng)
        zeros = np.zeros((n, 3))
        x0 = np.broadcast_to(xs, (n, 3)).copy()
        for name, ctl in controllers.items():
            seeds = (seed + np.arange(n)) % 2**32 if perturbations.perturbed else None
            start = BatchStart(State(x0, zeros, R0, zeros), seeds=seeds)
            s, _ = batch_summaries(ctl, plant, start, timing, perturbations, engine=engine)
            error = np.degrees(np.arccos(np.clip(s["final_cos"], -1.0, 1.0)))
            left = error < 180.0 - leave_deg
            row = {
                "saddle": saddle,
                "controller": name,
                "samples": n,
                "left": int(left.sum()),
                "fraction_left": float(left.mean()),
                "median_error_deg": float(np.median(error)),
            }
            if "switches" in s:
                row["mean_switches"] = float(np.mean(s["switches"]))
            rows.append(row)
    return rows


def saddle_table(rows: list[dict]) -> str:
    """The rows of :func:`saddle_escape` as a Markdown table."""
    head = "| saddle | controller | samples | left | fraction left | median error deg | mean switches |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        switches = f"{r['mean_switches']:.2f}" if "mean_switches" in r else "-"
        lines.append(
            f"| {r['saddle']} | {r['controller']} | {r['samples']} | {r['left']} | {r['fraction_left']:.3f} | "
            f"{r['median_error_deg']:.1f} | {switches} |"
        )
    return "\n".join(lines) + "\n"

r"""Monte Carlo of the closed loop flown on an estimate that starts wrong.

The almost-global claim of the paper (Theorem 4.6) is about the vehicle; with an estimator in the
loop (:mod:`vtolpc.estimation`) the controller flies on the estimate from ``t = 0``, and the
filter's own convergence (Mahony, Hamel & Pflimlin 2008, Thm. 5.1: almost global for the
attitude) must carry the vehicle with it. :func:`estimator_monte_carlo` starts every sample from
the scenario's true initial state and a wrong estimate: the attitude drawn uniformly on SO(3)
(the Haar measure), the position and velocity estimates off by given distances in uniform
directions, the bias estimate zero. A sample **converges** when, at the end, the vehicle is at
the target (``|x - x*| < eps_x`` and the attitude within ``eps_R_deg``) *and* the estimate is
at the truth (``|xh - x| < eps_estimate_x`` and ``angle(Rh^T R) < eps_estimate_deg``); the
fraction converged comes with its 95 % Wilson interval.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from vtolpc.geometry.rotations import random_rotation
from vtolpc.model.vehicle import State
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.spec import Timing
from vtolpc.validation import check_seed
from vtolpc.verify.statistics import wilson_interval

__all__ = ["sample_wrong_estimates", "estimator_monte_carlo"]


def _nonnegative(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
    return float(value)


def _count(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"samples must be an integer >= 1, got {n!r}.")
    return int(n)


def _directions(key, n):
    d = jax.random.normal(key, (n, 3), dtype=float)
    return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True))


def sample_wrong_estimates(
    initial: State, n: int, *, position_offset: float = 0.5, velocity_offset: float = 0.5, seed: int = 0
) -> State:
    """``n`` initial estimates of the true state ``initial``: the attitude uniform on SO(3), the
    position and velocity off by ``position_offset`` (m) and ``velocity_offset`` (m/s) in uniform
    directions, the rate the true one (a batched :class:`State`)."""
    n = _count(n)
    dx = _nonnegative(position_offset, "position_offset")
    dv = _nonnegative(velocity_offset, "velocity_offset")
    k_R, k_x, k_v = jax.random.split(jax.random.PRNGKey(check_seed(seed)), 3)
    x, v, _, w = (np.asarray(a, float) for a in initial)
    return State(
        x + dx * _directions(k_x, n),
        v + dv * _directions(k_v, n),
        np.asarray(random_rotation(k_R, (n,))),
        np.tile(w, (n, 1)),
    )


def estimator_monte_carlo(
    scenario,
    n: int,
    *,
    t_final: float,
    estimator=None,
    position_offset: float = 0.5,
    velocity_offset: float = 0.5,
    eps_x: float = 0.1,
    eps_R_deg: float = 5.0,
    eps_estimate_x: float = 0.01,
    eps_estimate_deg: float = 1.0,
    seed: int = 0,
    engine: str = "auto",
) -> dict:
    """Fly ``n`` samples of ``scenario`` from wrong initial estimates (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        One that flies on an estimator (``sensors`` and ``estimator``, e.g. ``observer-mocap``).
    n : int >= 1
    t_final : float
        Horizon (s); the plant step is 1 ms, the control digital at the IMU's rate.
    estimator : AbstractEstimator, optional
        Instead of the scenario's (e.g. with the position-aided reference).
    position_offset, velocity_offset : the estimate's initial errors (m, m/s).
    eps_x, eps_R_deg : the vehicle's tolerances at the end.
    eps_estimate_x, eps_estimate_deg : the estimate's tolerances at the end.
    seed : int
        Draws the initial estimates; sample ``i``'s sensor streams are those of seed ``seed + i``.
    engine : ``"auto"``, ``"native"`` or ``"xla"``

    Returns
    -------
    dict
        ``samples``, ``vehicle`` (samples at the target), ``estimate`` (estimates at the truth),
        ``converged`` (both), ``fraction``, ``interval`` (95 % Wilson), ``diverged``, and per
        sample ``final_error`` (m) and ``estimate_angle_deg``.
    """
    estimator = scenario.perturbations.estimator if estimator is None else estimator
    sensors = scenario.perturbations.sensors
    if estimator is None or sensors is None:
        raise ValueError(
            f"scenario {scenario.name!r} flies on no estimator: choose one with sensors and an estimator "
            "(paper-case1-observer, observer-mocap, observer-gps)."
        )
    n = _count(n)
    for name, value in (("eps_x", eps_x), ("eps_R_deg", eps_R_deg), ("eps_estimate_x", eps_estimate_x)):
        _nonnegative(value, name)
    _nonnegative(eps_estimate_deg, "eps_estimate_deg")
    seed = check_seed(seed)
    truth = State(*scenario.initial)
    est0 = sample_wrong_estimates(truth, n, position_offset=position_offset, velocity_offset=velocity_offset, seed=seed)
    x0, v0, R0, w0 = (np.stack([np.asarray(a, float)] * n) for a in truth)
    timing = Timing(t_final, 1e-3, "digital", sensors.imu_rate)
    perturbations = scenario.perturbations.replace(estimator=estimator)
    start = BatchStart(State(x0, v0, R0, w0), estimate0=est0, seeds=(seed + np.arange(n)) % 2**32)
    out, _ = batch_summaries(
        scenario.build_controller(),
        scenario.vehicle,
        start,
        timing,
        perturbations,
        engine=engine,
    )  # the verdicts below read the final error and cosine, not the summaries' tolerances
    ok = out["bad_step"] < 0
    vehicle = ok & (out["final_error"] < eps_x) & (out["final_cos"] > math.cos(math.radians(eps_R_deg)))
    angle = np.degrees(np.arccos(np.clip(out["estimate_cos"], -1.0, 1.0)))
    estimate = ok & (out["estimate_error"] < eps_estimate_x) & (angle < eps_estimate_deg)
    k = int(np.sum(vehicle & estimate))
    return {
        "samples": n,
        "vehicle": int(np.sum(vehicle)),
        "estimate": int(np.sum(estimate)),
        "converged": k,
        "fraction": k / n,
        "interval": wilson_interval(k, n),
        "diverged": int(np.sum(~ok)),
        "final_error": out["final_error"],
        "estimate_angle_deg": angle,
    }

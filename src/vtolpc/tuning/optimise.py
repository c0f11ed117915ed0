r"""Gain design by gradient descent through the simulator: optax Adam with a cosine schedule.

:func:`tune` minimises :func:`~vtolpc.tuning.problem.penalised_loss` over ``theta`` (the
unconstrained gains of :mod:`vtolpc.tuning.parametrisation`, so every iterate is a controller of
the paper's classes). Each Adam step takes the gradient (reverse mode, ``jax.value_and_grad``
through the checkpointed loop) on a minibatch of ``batch`` training samples, drawn afresh at each
step from the ``samples`` training initial conditions; every ``eval_every`` steps and at the end
the iterate is evaluated on all of them, and the best evaluated iterate is the result: the one
with the lowest loss among those that meet every limit, else the one closest to meeting them. Limits default to the starting controller's own peaks on the training samples: peak
thrust and torque (the largest over the samples) and peak tilt (per sample), so the result is no
worse than the start on any of them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from vtolpc.control.composition import PositionController
from vtolpc.model.vehicle import Vehicle
from vtolpc.tuning.objectives import soft_peaks, tilt_from_soft
from vtolpc.tuning.parametrisation import ControllerGains, controller_gains
from vtolpc.tuning.problem import Limits, TuningProblem, check_objective, penalised_loss
from vtolpc.validation import check_choice, check_seed
from vtolpc.verify.run import InitialConditions

__all__ = [
    "TuneSettings",
    "TuneResult",
    "tune",
    "training_problem",
    "reference_limits",
    "all_costs",
    "evaluate",
    "minibatches",
]


CLIP = 1.0
"""Gradients are clipped to this global norm before Adam: a step that crosses a limit meets a
steep penalty, whose gradient would otherwise dominate Adam's moment estimates for many steps."""


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer (a budget of at least 1), got {value!r}.")
    return int(value)


def _positive_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return float(value)


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """Settings of a tuning run (validated on construction).

    Attributes
    ----------
    objective : a key of :data:`~vtolpc.tuning.objectives.OBJECTIVES`.
    steps : Adam steps (> 0).
    batch : training samples per step (minibatch, > 0; at most the training samples).
    learning_rate : peak step of Adam in ``theta`` (cosine decay to a tenth of it).
    dt, t_final : the training simulation's step and horizon (s).
    control : ``"digital"`` (the feedback held over each step ``dt``) or ``"continuous"``.
    cvar : 0 for the mean over the samples, else the mean of the worst ``1 - cvar`` fraction.
    eval_every : steps between evaluations on all training samples.
    seed : the minibatch draws.
    max_thrust, max_torque, max_tilt_deg : explicit limits (N, N m, deg); ``None``: the starting
        controller's largest peak over the training samples.
    """

    objective: str = "settle"
    steps: int = 200
    batch: int = 16
    learning_rate: float = 0.05
    dt: float = 0.01
    t_final: float = 15.0
    control: str = "digital"
    cvar: float = 0.0
    eval_every: int = 20
    seed: int = 0
    max_thrust: float | None = None
    max_torque: float | None = None
    max_tilt_deg: float | None = None

    def __post_init__(self):
        check_objective(self.objective, self.cvar)
        _positive_int("steps", self.steps)
        _positive_int("batch", self.batch)
        _positive_int("eval_every", self.eval_every)
        _positive_float("learning_rate", self.learning_rate)
        _positive_float("dt", self.dt)
        _positive_float("t_final", self.t_final)
        check_seed(self.seed)
        check_choice("control", self.control, ("digital", "continuous"))
        if round(self.t_final / self.dt) < 1 or abs(round(self.t_final / self.dt) * self.dt - self.t_final) > 1e-9:
            raise ValueError(f"t_final = {self.t_final:g} s must be a whole number of steps dt = {self.dt:g} s.")
        for name in ("max_thrust", "max_torque"):
            if getattr(self, name) is not None:
                _positive_float(name, getattr(self, name))
        if self.max_tilt_deg is not None and not 0 < _positive_float("max_tilt_deg", self.max_tilt_deg) <= 180:
            raise ValueError(f"max_tilt_deg must be in (0, 180] degrees, got {self.max_tilt_deg!r}.")

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    controller : PositionController, the best evaluated gains, built by the modules' constructors.
    theta, theta0 : its unconstrained vector and the start's.
    gains : the gains by name (:meth:`ControllerGains.table`).
    history : one dict per step: ``step, loss, objective, penalty, wall_s`` and each constraint's
        margin on the minibatch; steps evaluated on all samples also have ``full_loss``.
    margins : each constraint's margin on all training samples at the result (limit minus peak,
        in N, N m, deg; negative: violated), ``feasible`` whether all are >= 0.
    best_margins : the largest margin of each constraint over the evaluated iterates.
    wall_s : seconds of the whole run; ``grad_s`` and ``forward_s`` one gradient and one forward
        evaluation of a minibatch (after compilation).
    """

    controller: PositionController
    theta: np.ndarray
    theta0: np.ndarray
    gains: dict
    history: list
    margins: dict
    best_margins: dict
    feasible: bool
    wall_s: float
    grad_s: float
    forward_s: float


def training_problem(controller, plant: Vehicle, ic: InitialConditions, settings: TuneSettings, gains=None):
    """The :class:`TuningProblem` of ``controller`` on the initial conditions ``ic``."""
    gains = controller_gains(controller) if gains is None else gains
    arrays = [jnp.asarray(a, jnp.float64) for a in (ic.x, ic.v, ic.rotations(), ic.w)]
    return TuningProblem(controller, gains, plant, *arrays, settings.dt, settings.n_steps, settings.control)


def _subset(problem: TuningProblem, idx) -> TuningProblem:
    arrays = (problem.x0, problem.v0, problem.R0, problem.w0)
    return eqx.tree_at(lambda p: (p.x0, p.v0, p.R0, p.w0), problem, tuple(a[idx] for a in arrays))


@eqx.filter_jit
def _costs(problem: TuningProblem, theta):
    return problem.costs(theta)


def all_costs(problem: TuningProblem, theta, batch: int) -> dict:
    """:meth:`TuningProblem.costs` on every sample, in chunks of ``batch`` (the minibatch's
    compiled shape, so evaluating all samples compiles nothing new; the last chunk is padded)."""
    n = problem.x0.shape[0]
    b = min(batch, n)
    idx = np.arange(-(-n // b) * b) % n
    chunks = [_costs(_subset(problem, jnp.asarray(idx[i : i + b])), jnp.asarray(theta)) for i in range(0, len(idx), b)]
    return {k: jnp.concatenate([c[k] for c in chunks])[:n] for k in chunks[0]}


def reference_limits(costs: dict, settings: TuneSettings) -> Limits:
    """The :class:`Limits` of ``settings``; the free ones are the largest peaks in ``costs`` (the
    starting controller's, over all training samples)."""
    peaks = soft_peaks(costs)

    def limit(name, given):
        return jnp.max(peaks[name]) if given is None else jnp.asarray(given, jnp.float64)

    tilt = None if settings.max_tilt_deg is None else 1.0 - np.cos(np.radians(settings.max_tilt_deg))
    return Limits(
        limit("thrust", settings.max_thrust),
        limit("torque", settings.max_torque),
        limit("tilt", tilt),
        jnp.maximum(jnp.mean(costs[settings.objective]), 1e-12),
    )


def evaluate(costs: dict, limits: Limits, settings: TuneSettings) -> tuple[float, dict]:
    """``(loss, margins)`` on all samples: the penalised loss, and each constraint's margin in N,
    N m and degrees (the worst sample; negative: violated)."""
    loss, _ = penalised_loss(costs, limits, settings.objective, settings.cvar)
    peaks = soft_peaks(costs)
    margins = {name: float(jnp.min(getattr(limits, name) - peaks[name])) for name in ("thrust", "torque")}
    margins["tilt"] = float(tilt_from_soft(limits.tilt) - jnp.max(tilt_from_soft(peaks["tilt"])))
    return float(loss), margins


def _rank(loss: float, margins: dict) -> tuple:
    """Order of iterates: feasible ones first (by loss), then by their worst margin."""
    worst = min(margins.values())
    return (0, loss) if worst >= 0 else (1, -worst)


@eqx.filter_jit
def _value_and_grad(problem, theta, limits, objective, cvar):
    return jax.value_and_grad(lambda t: penalised_loss(problem.costs(t), limits, objective, cvar), has_aux=True)(theta)


def minibatches(n: int, batch: int, steps: int, seed: int) -> np.ndarray:
    """``(steps, batch)`` sample indices: each row a draw without replacement of ``min(batch, n)``."""
    rng = np.random.default_rng(seed)
    b = min(batch, n)
    return np.stack([rng.choice(n, b, replace=False) for _ in range(steps)])


def tune(
    controller,
    plant: Vehicle,
    ic: InitialConditions,
    settings: TuneSettings,
    *,
    progress: Callable[[int, int, dict], None] | None = None,
) -> TuneResult:
    """Tune ``controller``'s gains on the training initial conditions ``ic`` (see the module docstring).

    Raises
    ------
    NoTunableGains
        ``controller`` has no gains this tuner can move (a ``ValueError``).
    """
    t_start = time.perf_counter()
    gains: ControllerGains = controller_gains(controller)
    problem = training_problem(controller, plant, ic, settings, gains)
    theta0 = gains.encode(controller)
    limits = reference_limits(all_costs(problem, theta0, settings.batch), settings)
    schedule = optax.cosine_decay_schedule(settings.learning_rate, settings.steps, alpha=0.1)
    opt = optax.chain(optax.clip_by_global_norm(CLIP), optax.adam(schedule))
    theta = jnp.asarray(theta0)
    state = opt.init(theta)
    draws = minibatches(len(ic), settings.batch, settings.steps, settings.seed)
    history: list = []
    loss0, margins0 = evaluate(all_costs(problem, theta0, settings.batch), limits, settings)
    best = (_rank(loss0, margins0), np.asarray(theta0), margins0)
    best_margins = dict(margins0)
    grad_s = forward_s = math.nan
    for step in range(settings.steps):
        idx = jnp.asarray(draws[step])
        sub = _subset(problem, idx)
        t0 = time.perf_counter()
        (loss, aux), grad = _value_and_grad(sub, theta, limits, settings.objective, settings.cvar)
        grad = jax.block_until_ready(grad)
        if step == 1:  # compiled by now: time one gradient and one forward pass of a minibatch
            grad_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            jax.block_until_ready(_costs(sub, theta))
            forward_s = time.perf_counter() - t1
        updates, state = opt.update(jnp.nan_to_num(grad), state, theta)
        theta = optax.apply_updates(theta, updates)
        row = {"step": step + 1, "loss": float(loss), **{k: float(v) for k, v in aux.items()}}
        if (step + 1) % settings.eval_every == 0 or step + 1 == settings.steps:
            full, margins = evaluate(all_costs(problem, theta, settings.batch), limits, settings)
            row["full_loss"] = full
            best_margins = {k: max(best_margins[k], v) for k, v in margins.items()}
            if _rank(full, margins) < best[0]:
                best = (_rank(full, margins), np.asarray(theta), margins)
        row["wall_s"] = time.perf_counter() - t_start
        history.append(row)
        if progress is not None:
            progress(step + 1, settings.steps, row)
    _, theta_best, margins = best
    return TuneResult(
        controller=gains.build(controller, theta_best),
        theta=theta_best,
        theta0=np.asarray(theta0),
        gains=gains.table(theta_best),
        history=history,
        margins=margins,
        best_margins=best_margins,
        feasible=all(v >= 0 for v in margins.values()),
        wall_s=time.perf_counter() - t_start,
        grad_s=grad_s,
        forward_s=forward_s,
    )

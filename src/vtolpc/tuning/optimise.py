r"""Gain design by gradient descent through the simulator: optax Adam with a cosine schedule.

:func:`tune` minimises :func:`~vtolpc.tuning.problem.penalised_loss` over ``theta`` (the
unconstrained gains of :mod:`vtolpc.tuning.parametrisation`, so every iterate is a controller of
the paper's classes). Each Adam step takes the gradient (reverse mode, ``jax.value_and_grad``
through the checkpointed loop) on a minibatch of ``batch`` training samples, drawn afresh at each
step from the ``samples`` training initial conditions; every ``eval_every`` steps and at the end
the iterate is evaluated on all of them, and the best evaluated iterate is the result: the one
with the lowest loss among those that meet every limit, else the one closest to meeting them.

The limits default to the starting controller's own peaks, the largest over the samples: so the
result is no worse than the start on any of them.

* **Peak thrust** (and the tilt of ``Td``) are caps of the parametrisation
  (:mod:`vtolpc.tuning.caps`): they hold on every state, so on samples never seen in training.
  The default thrust cap is the start's true peak on the training samples; the default tilt cap of
  ``Td`` is the start's own bound ``arctan(sqrt(2) M_h / (g - M_3))``.
* **Peak torque and peak tilt** of the vehicle are penalised soft peaks (log-sum-exp). A peak over
  samples is an extreme: 256 training samples do not hold the worst attitudes of 1000 fresh ones.
  So the limits are also checked on a *pool* of further initial conditions drawn like the
  training ones, flown for a short horizon ``pool_horizon`` (the peak torque of eq. (6) comes in
  the first second, at the start or during a flip); at every evaluation the ``pool_slots`` pool
  samples nearest to (or furthest past) a limit join every minibatch of the next steps, for the
  penalty only (the objective is the training samples'): an exchange method for a constraint on
  the worst case over a set of initial conditions (Hettich & Kortanek, SIAM Review 35(3), 1993).
  A pool run counts in the margins and in the choice of the result.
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
from vtolpc.tuning.caps import LevelCaps, check_thrust_cap, tilt_bound_deg
from vtolpc.tuning.objectives import soft_peaks, tilt_from_soft
from vtolpc.tuning.parametrisation import ControllerGains, controller_gains
from vtolpc.tuning.problem import PENALISED, Limits, TuningProblem, check_objective, margins_of, penalised_loss
from vtolpc.validation import check_choice, check_seed
from vtolpc.verify.run import InitialConditions

__all__ = [
    "TuneSettings",
    "TuneResult",
    "Prepared",
    "prepare",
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
        controller's largest peak over the training samples (and the pool). ``max_thrust`` is a cap
        of the levels of eq. (9); ``max_tilt_deg`` below 90 also caps the tilt of ``Td``.
    pool_horizon : the pool's horizon (s), a whole number of steps ``dt``, at most ``t_final``.
    pool_slots : minibatch places for the pool samples nearest their limits (0: none).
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
    pool_horizon: float = 1.0
    pool_slots: int = 4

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
        for name in ("t_final", "pool_horizon"):
            value = _positive_float(name, getattr(self, name))
            if round(value / self.dt) < 1 or abs(round(value / self.dt) * self.dt - value) > 1e-9:
                raise ValueError(f"{name} = {value:g} s must be a whole number of steps dt = {self.dt:g} s.")
        if self.pool_horizon > self.t_final:
            raise ValueError(f"pool_horizon = {self.pool_horizon:g} s must not exceed t_final = {self.t_final:g} s.")
        if (
            isinstance(self.pool_slots, bool)
            or not isinstance(self.pool_slots, (int, np.integer))
            or self.pool_slots < 0
        ):
            raise ValueError(
                f"pool_slots must be an integer >= 0 (0: no pool samples in the minibatches), got {self.pool_slots!r}."
            )
        for name in ("max_thrust", "max_torque"):
            if getattr(self, name) is not None:
                _positive_float(name, getattr(self, name))
        if self.max_tilt_deg is not None and not 0 < _positive_float("max_tilt_deg", self.max_tilt_deg) <= 180:
            raise ValueError(f"max_tilt_deg must be in (0, 180] degrees, got {self.max_tilt_deg!r}.")

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))

    @property
    def pool_steps(self) -> int:
        return int(round(self.pool_horizon / self.dt))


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
    margins : each constraint's margin on all training and pool samples at the result (limit
        minus peak, in N, N m, deg; negative: violated), ``feasible`` whether all are >= 0.
    best_margins : the largest margin of each constraint over the evaluated iterates.
    limits : the limits (N, N m, deg) and ``caps`` (the tilt cap of ``Td``, deg, or ``None``);
        ``theta0`` is the start projected into the caps (:attr:`start_gains` its gains).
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
    limits: dict = dataclasses.field(default_factory=dict)
    start_gains: dict = dataclasses.field(default_factory=dict)


def training_problem(
    controller, plant: Vehicle, ic: InitialConditions, settings: TuneSettings, gains=None, n_steps: int | None = None
):
    """The :class:`TuningProblem` of ``controller`` on the initial conditions ``ic`` (``n_steps``:
    the settings' horizon by default)."""
    gains = controller_gains(controller) if gains is None else gains
    arrays = [jnp.asarray(a, jnp.float64) for a in (ic.x, ic.v, ic.rotations(), ic.w)]
    steps = settings.n_steps if n_steps is None else n_steps
    return TuningProblem(controller, gains, plant, *arrays, settings.dt, steps, settings.control)


def _join(a: InitialConditions, b: InitialConditions | None) -> InitialConditions:
    if b is None:
        return a
    x, v, q, w = (np.concatenate([getattr(a, k), getattr(b, k)]) for k in "xvqw")
    return InitialConditions(x, v, q, w, a.labels + b.labels)


def _subset(problem: TuningProblem, idx) -> TuningProblem:
    arrays = (problem.x0, problem.v0, problem.R0, problem.w0)
    return eqx.tree_at(lambda p: (p.x0, p.v0, p.R0, p.w0), problem, tuple(a[idx] for a in arrays))


@eqx.filter_jit
def _costs(problem: TuningProblem, theta):
    return problem.costs(theta)


def all_costs(problem: TuningProblem, theta, batch: int, idx=None) -> dict:
    """:meth:`TuningProblem.costs` on the samples ``idx`` (all by default), in chunks of ``batch``
    (the minibatch's compiled shape, so evaluating all samples compiles nothing new; the last
    chunk is padded)."""
    idx = np.arange(problem.x0.shape[0]) if idx is None else np.asarray(idx)
    n = len(idx)
    b = min(batch, problem.x0.shape[0])
    padded = idx[np.arange(-(-n // b) * b) % n]
    chunks = [
        _costs(_subset(problem, jnp.asarray(padded[i : i + b])), jnp.asarray(theta)) for i in range(0, len(padded), b)
    ]
    return {k: jnp.concatenate([c[k] for c in chunks])[:n] for k in chunks[0]}


def _concat(*costs: dict | None) -> dict:
    parts = [c for c in costs if c is not None]
    return {k: jnp.concatenate([c[k] for c in parts]) for k in parts[0]}


def reference_limits(costs: dict, settings: TuneSettings, n_objective: int | None = None) -> Limits:
    """The :class:`Limits` of ``settings``; the free ones are the largest peaks in ``costs`` (the
    starting controller's, over all training and pool samples: the true peak thrust, the soft peaks
    of the others). The objective's scale is its mean over the first ``n_objective`` samples (the
    training samples, which ``costs`` starts with; all by default), so the start scores 1."""
    peaks = soft_peaks(costs)

    def limit(name, given, peak):
        return jnp.max(peak) if given is None else jnp.asarray(given, jnp.float64)

    tilt = None if settings.max_tilt_deg is None else 1.0 - np.cos(np.radians(settings.max_tilt_deg))
    return Limits(
        limit("thrust", settings.max_thrust, costs["thrust_max"]),
        limit("torque", settings.max_torque, peaks["torque"]),
        limit("tilt", tilt, peaks["tilt"]),
        jnp.maximum(jnp.mean(costs[settings.objective][:n_objective]), 1e-12),
    )


def level_caps(controller, limits: Limits, settings: TuneSettings) -> LevelCaps:
    """The caps of eq. (9)'s levels: the thrust limit, and the tilt of ``Td``: ``max_tilt_deg``
    when below 90 deg, else (``None``) the start's own bound (no worse than the start's)."""
    vehicle = controller.vehicle
    mass, g = float(vehicle.mass), float(vehicle.gravity)
    tilt = settings.max_tilt_deg
    if tilt is None and hasattr(controller.pmpc, "saturation"):
        bound = np.asarray(controller.pmpc.saturation.bound, float)
        tilt = float(tilt_bound_deg(bound[0], bound[2], g))
    return LevelCaps(mass, g, float(limits.thrust), tilt if tilt is not None and tilt < 90.0 else None)


def evaluate(costs: dict, limits: Limits, settings: TuneSettings, n_objective: int | None = None) -> tuple[float, dict]:
    """``(loss, margins)`` on all samples of ``costs`` (the objective on the first ``n_objective``):
    the penalised loss, and each constraint's margin in N, N m and degrees (the worst sample;
    negative: violated)."""
    loss, _ = penalised_loss(costs, limits, settings.objective, settings.cvar, n_objective)
    margins = {k: float(v) for k, v in margins_of(costs, limits).items()}
    margins["tilt"] = float(tilt_from_soft(limits.tilt) - jnp.max(tilt_from_soft(soft_peaks(costs)["tilt"])))
    return float(loss), margins


def _worst(costs: dict, limits: Limits, count: int) -> np.ndarray:
    """Indices of the ``count`` samples of ``costs`` whose soft peaks come nearest to (or go
    furthest past) a :data:`PENALISED` limit, relative to it."""
    peaks = soft_peaks(costs)
    ratio = np.max([np.asarray(peaks[n] / getattr(limits, n)) for n in PENALISED], axis=0)
    return np.argsort(-ratio, kind="stable")[:count]


@dataclasses.dataclass(frozen=True)
class Prepared:
    """What :func:`tune` and :func:`~vtolpc.tuning.baseline.cma_es` share: the capped ``gains``, the
    ``problem`` on the training then pool samples (``n_train`` of them first), the ``pool``
    problem (short horizon; ``None`` without a pool), the start ``theta0`` (projected into the
    caps), the ``limits``, the ``caps``, the evaluation ``chunk`` (the minibatch's size), the
    ``settings`` and the pool samples ``worst`` for the start (indices into ``problem``)."""

    gains: ControllerGains
    problem: TuningProblem
    pool: TuningProblem | None
    theta0: np.ndarray
    limits: Limits
    caps: LevelCaps
    n_train: int
    chunk: int
    settings: TuneSettings
    worst: np.ndarray

    def costs(self, theta) -> dict:
        """Costs of ``theta`` on the training samples (full horizon), then the pool (short)."""
        train = all_costs(self.problem, theta, self.chunk, np.arange(self.n_train))
        return _concat(train, None if self.pool is None else all_costs(self.pool, theta, self.chunk))

    def evaluate(self, theta) -> tuple[float, dict, np.ndarray]:
        """``(loss, margins, worst)``: :func:`evaluate` on every training and pool sample, and the
        pool samples nearest their limits (indices into :attr:`problem`)."""
        costs = self.costs(theta)
        loss, margins = evaluate(costs, self.limits, self.settings, self.n_train)
        return loss, margins, self._worst_of(costs)

    def _worst_of(self, costs: dict) -> np.ndarray:
        slots = self.settings.pool_slots if self.pool is not None else 0
        if slots == 0:
            return np.zeros(0, int)
        pool_costs = {k: v[self.n_train :] for k, v in costs.items()}
        return self.n_train + _worst(pool_costs, self.limits, slots)


def prepare(
    controller, plant: Vehicle, ic: InitialConditions, settings: TuneSettings, pool: InitialConditions | None = None
) -> Prepared:
    """The limits from the start's peaks on ``ic`` and ``pool``, the caps, and the problems."""
    free = controller_gains(controller)
    if settings.max_thrust is not None:
        check_thrust_cap(settings.max_thrust, float(controller.vehicle.mass), float(controller.vehicle.gravity))
    chunk = min(settings.batch, len(ic)) + (settings.pool_slots if pool is not None else 0)
    both = _join(ic, pool)
    problem = training_problem(controller, plant, both, settings, free)
    short = None if pool is None else training_problem(controller, plant, pool, settings, free, settings.pool_steps)
    theta_free = free.encode(controller)
    costs0 = _concat(
        all_costs(problem, theta_free, chunk, np.arange(len(ic))),
        None if short is None else all_costs(short, theta_free, chunk),
    )
    limits = reference_limits(costs0, settings, len(ic))
    caps = level_caps(controller, limits, settings)
    gains = controller_gains(controller, caps=caps)
    problem = training_problem(controller, plant, both, settings, gains)
    short = None if pool is None else training_problem(controller, plant, pool, settings, gains, settings.pool_steps)
    prepared = Prepared(
        gains, problem, short, gains.encode(controller), limits, caps, len(ic), chunk, settings, np.zeros(0, int)
    )
    return dataclasses.replace(prepared, worst=prepared._worst_of(costs0))


def _rank(loss: float, margins: dict) -> tuple:
    """Order of iterates: feasible ones first (by loss), then by their worst margin."""
    worst = min(margins.values())
    return (0, loss) if worst >= 0 else (1, -worst)


@eqx.filter_jit
def _value_and_grad(problem, theta, limits, objective, cvar, n_objective=None):
    def loss(t):
        return penalised_loss(problem.costs(t), limits, objective, cvar, n_objective)

    return jax.value_and_grad(loss, has_aux=True)(theta)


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
    pool: InitialConditions | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> TuneResult:
    """Tune ``controller``'s gains on the training initial conditions ``ic``, the limits also
    checked on ``pool`` (see the module docstring).

    Raises
    ------
    NoTunableGains
        ``controller`` has no gains this tuner can move (a ``ValueError``).
    ValueError
        ``settings.max_thrust`` is not above the hover thrust (no gains can meet it).
    """
    t_start = time.perf_counter()
    prep = prepare(controller, plant, ic, settings, pool)
    gains, problem, limits = prep.gains, prep.problem, prep.limits
    schedule = optax.cosine_decay_schedule(settings.learning_rate, settings.steps, alpha=0.1)
    opt = optax.chain(optax.clip_by_global_norm(CLIP), optax.adam(schedule))
    theta = jnp.asarray(prep.theta0)
    state = opt.init(theta)
    draws = minibatches(len(ic), settings.batch, settings.steps, settings.seed)
    n_obj = draws.shape[1]
    history: list = []
    loss0, margins0, worst = prep.evaluate(prep.theta0)
    best = (_rank(loss0, margins0), np.asarray(prep.theta0), margins0)
    best_margins = dict(margins0)
    grad_s = forward_s = math.nan
    for step in range(settings.steps):
        sub = _subset(problem, jnp.asarray(np.concatenate([draws[step], worst])))
        t0 = time.perf_counter()
        (loss, aux), grad = _value_and_grad(sub, theta, limits, settings.objective, settings.cvar, n_obj)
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
            full, margins, worst = prep.evaluate(theta)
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
        theta0=np.asarray(prep.theta0),
        gains=gains.table(theta_best),
        history=history,
        margins=margins,
        best_margins=best_margins,
        feasible=all(v >= 0 for v in margins.values()),
        wall_s=time.perf_counter() - t_start,
        grad_s=grad_s,
        forward_s=forward_s,
        limits={
            "thrust": float(limits.thrust),
            "torque": float(limits.torque),
            "tilt": float(tilt_from_soft(limits.tilt)),
            "tilt_of_Td_cap": prep.caps.max_tilt_deg,
        },
        start_gains=gains.table(prep.theta0),
    )

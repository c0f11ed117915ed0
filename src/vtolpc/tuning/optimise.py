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
  The default thrust cap is the start's true peak on the training and pool samples; the default tilt cap of
  ``Td`` is the start's own bound ``arctan(sqrt(2) M_h / (g - M_3))``.
* **Peak torque and peak tilt** of the vehicle are penalised soft peaks (log-sum-exp). A peak over
  samples is an extreme: 256 training samples do not hold the worst attitudes of 1000 fresh ones;
  and the peak torque depends on the control rate (on paper-case2 the paper's gains' soft peak is
  473.6 N m in the 100 Hz training loop, their true peak 447.9 N m at 500 Hz on fresh samples), so
  a limit met in the coarse training loop is not met at the rate flown.
  So the limits are also kept on a *pool* of further initial conditions drawn like the training
  ones, flown for a short horizon ``pool_horizon`` (the peak torque of eq. (6) comes in the first
  second, at the start or during a flip) at the step ``pool_dt`` of the rate the result will fly
  at. At every evaluation the ``pool_slots`` pool samples nearest to (or furthest past) a limit
  are chosen, and each gradient step until the next evaluation includes their penalty: an
  exchange method for a constraint on the worst case over a set of initial conditions (Hettich &
  Kortanek, SIAM Review 35(3), 1993). Each set has its own limits (the start's peaks on it), and
  the margins and the choice of the result count both.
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
from vtolpc.sim.spec import SpecError, Timing
from vtolpc.tuning.caps import LevelCaps, check_thrust_cap, tilt_bound_deg
from vtolpc.tuning.objectives import soft_peaks, tilt_from_soft
from vtolpc.tuning.parametrisation import ControllerGains, controller_gains
from vtolpc.tuning.problem import PENALISED, Limits, TuningProblem, check_objective, penalised_loss
from vtolpc.validation import check_seed
from vtolpc.verify.sampling import InitialConditions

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
        raise SpecError(f"{name} must be a positive integer (a budget of at least 1), got {value!r}.", name)
    return int(value)


def _positive_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise SpecError(f"{name} must be a finite number > 0, got {value!r}.", name)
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
    timing : Timing
        The training runs (default 15 s, digital control at 100 Hz with one plant step of 10 ms
        per sample: the feedback held over each step).
    cvar : 0 for the mean over the samples, else the mean of the worst ``1 - cvar`` fraction.
    eval_every : steps between evaluations on all training samples.
    seed : the minibatch draws.
    max_thrust, max_torque, max_tilt_deg : explicit limits (N, N m, deg); ``None``: the starting
        controller's largest peak over the training samples (and, separately, the pool). ``max_thrust`` is a cap
        of the levels of eq. (9); ``max_tilt_deg`` below 90 also caps the tilt of ``Td``.
    pool_timing : Timing, optional
        The pool's runs (digital control, one plant step per control period; at most the
        training horizon). ``None``: 1 s (at most the training horizon) at the training step for
        :func:`tune`, at the evaluation's control rate for :func:`~vtolpc.tuning.study.plan_tuning`
        (as ``vtolpc tune`` does). The peak torque depends on the control rate: give the rate the
        result will fly at.
    pool_slots : pool samples nearest their limits in each step's gradient (0: none).

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    objective: str = "settle"
    steps: int = 200
    batch: int = 16
    learning_rate: float = 0.05
    timing: Timing = Timing(15.0, 0.01, "digital", 100.0)
    cvar: float = 0.0
    eval_every: int = 20
    seed: int = 0
    max_thrust: float | None = None
    max_torque: float | None = None
    max_tilt_deg: float | None = None
    pool_timing: Timing | None = None
    pool_slots: int = 4

    def __post_init__(self):
        check_objective(self.objective, self.cvar)
        _positive_int("steps", self.steps)
        _positive_int("batch", self.batch)
        _positive_int("eval_every", self.eval_every)
        _positive_float("learning_rate", self.learning_rate)
        check_seed(self.seed)
        if not isinstance(self.timing, Timing):
            raise SpecError(f"timing must be a Timing, got {type(self.timing).__name__}.", "timing")
        pool = self.pool
        if not isinstance(pool, Timing) or pool.control != "digital" or pool.substeps != 1:
            raise SpecError(
                f"pool_timing must be a digital Timing with one plant step per control period, got {pool!r}.",
                "pool_timing",
            )
        if pool.t_final > self.timing.t_final:
            raise SpecError(
                f"the pool's horizon {pool.t_final:g} s must not exceed the training horizon {self.timing.t_final:g} s.",
                "pool_timing",
            )
        if (
            isinstance(self.pool_slots, bool)
            or not isinstance(self.pool_slots, (int, np.integer))
            or self.pool_slots < 0
        ):
            raise SpecError(
                f"pool_slots must be an integer >= 0 (0: the pool only checks the result), got {self.pool_slots!r}.",
                "pool_slots",
            )
        for name in ("max_thrust", "max_torque"):
            if getattr(self, name) is not None:
                _positive_float(name, getattr(self, name))
        if self.max_tilt_deg is not None and not 0 < _positive_float("max_tilt_deg", self.max_tilt_deg) <= 180:
            raise SpecError(f"max_tilt_deg must be in (0, 180] degrees, got {self.max_tilt_deg!r}.", "max_tilt_deg")

    @property
    def n_steps(self) -> int:
        """Plant steps of a training run."""
        return self.timing.n_steps

    @property
    def pool(self) -> Timing:
        """The pool's timing: ``pool_timing``, else 1 s (at most the training horizon) at the
        training step."""
        if self.pool_timing is not None:
            return self.pool_timing
        return self.pool_at(1.0 / self.timing.dt)

    def pool_at(self, rate: float) -> Timing:
        """The default pool timing at the control rate ``rate`` (Hz): 1 s, at most the training horizon."""
        return Timing(min(1.0, self.timing.t_final), 1.0 / rate, "digital", rate)

    @property
    def pool_steps(self) -> int:
        """Plant steps of a pool run."""
        return self.pool.n_steps

    def to_dict(self) -> dict:
        """The settings as ``tuning.json`` records them (timings as their fields)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["timing"] = self.timing.to_dict()
        out["pool_timing"] = self.pool.to_dict()
        return out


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
    limits : the limits (N, N m, deg) of the training runs, the pool's (``pool_torque``,
        ``pool_tilt``) and the tilt cap of ``Td`` (deg, or ``None``); ``theta0`` is the start
        projected into the caps (:attr:`start_gains` its gains).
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
    controller, plant: Vehicle, ic: InitialConditions, settings: TuneSettings, gains=None, *, pool: bool = False
):
    """The :class:`TuningProblem` of ``controller`` on the initial conditions ``ic``: the training
    runs, or with ``pool`` the pool's (``pool_horizon`` at ``pool_dt``, digital control)."""
    gains = controller_gains(controller) if gains is None else gains
    arrays = [jnp.asarray(a, jnp.float64) for a in (ic.x, ic.v, ic.rotations(), ic.w)]
    if pool:
        return TuningProblem(controller, gains, plant, *arrays, settings.pool)
    return TuningProblem(controller, gains, plant, *arrays, settings.timing)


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


def reference_limits(costs: dict, settings: TuneSettings, thrust=None) -> Limits:
    """The :class:`Limits` of ``settings``; the free ones are the largest peaks in ``costs`` (the
    starting controller's, over its samples: the soft peaks of torque and tilt; ``thrust``, else the
    true peak thrust in ``costs``). The objective's scale is its mean, so the start scores 1."""
    peaks = soft_peaks(costs)

    def limit(given, peak):
        return jnp.max(peak) if given is None else jnp.asarray(given, jnp.float64)

    tilt = None if settings.max_tilt_deg is None else 1.0 - np.cos(np.radians(settings.max_tilt_deg))
    return Limits(
        limit(settings.max_thrust, costs["thrust_max"] if thrust is None else thrust),
        limit(settings.max_torque, peaks["torque"]),
        limit(tilt, peaks["tilt"]),
        jnp.maximum(jnp.mean(costs[settings.objective]), 1e-12),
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


def _tilt_margin(costs: dict, limits: Limits) -> float:
    return float(tilt_from_soft(limits.tilt) - jnp.max(tilt_from_soft(soft_peaks(costs)["tilt"])))


def evaluate(
    costs: dict, limits: Limits, settings: TuneSettings, pool_costs: dict | None = None, pool_limits=None
) -> tuple[float, dict]:
    """``(loss, margins)``: the penalised loss, and each constraint's margin in N, N m and degrees
    (the worst sample of the training runs ``costs`` and of the pool's; negative: violated)."""
    loss, aux = penalised_loss(costs, limits, settings.objective, settings.cvar, pool_costs, pool_limits)
    margins = {k: float(aux[k]) for k in ("thrust", *PENALISED)}
    margins["tilt"] = _tilt_margin(costs, limits)
    if pool_costs is not None:
        margins["tilt"] = min(margins["tilt"], _tilt_margin(pool_costs, pool_limits))
    return float(loss), margins


def _rank(loss: float, margins: dict) -> tuple:
    """Order of iterates: feasible ones first (by loss), then by their worst margin."""
    worst = min(margins.values())
    return (0, loss) if worst >= 0 else (1, -worst)


def _worst(costs: dict, limits: Limits, count: int) -> np.ndarray:
    """Indices of the ``count`` samples of ``costs`` whose soft peaks come nearest to (or go
    furthest past) a :data:`PENALISED` limit, relative to it."""
    peaks = soft_peaks(costs)
    ratio = np.max([np.asarray(peaks[n] / getattr(limits, n)) for n in PENALISED], axis=0)
    return np.argsort(-ratio, kind="stable")[:count]


POOL_CHUNK = 32
"""Pool samples per compiled call when no gradient shape is to be reused (``pool_slots = 0``)."""


@dataclasses.dataclass(frozen=True)
class Prepared:
    """What :func:`tune` and :func:`~vtolpc.tuning.baseline.cma_es` share: the capped ``gains``, the
    training ``problem`` and its ``limits``; the ``pool`` problem (short runs at the pool's step;
    ``None`` without a pool) and its ``pool_limits``; the start ``theta0`` (projected into the
    ``caps``), the ``settings`` and the pool samples ``worst`` nearest their limits at the start."""

    gains: ControllerGains
    problem: TuningProblem
    limits: Limits
    pool: TuningProblem | None
    pool_limits: Limits | None
    theta0: np.ndarray
    caps: LevelCaps
    settings: TuneSettings
    worst: np.ndarray

    @property
    def chunk(self) -> int:
        return min(self.settings.batch, self.problem.x0.shape[0])

    @property
    def pool_chunk(self) -> int:
        return self.settings.pool_slots or POOL_CHUNK

    def costs(self, theta) -> tuple[dict, dict | None]:
        """Costs of ``theta`` on every training sample and every pool sample (``None``: no pool)."""
        pool = None if self.pool is None else all_costs(self.pool, theta, self.pool_chunk)
        return all_costs(self.problem, theta, self.chunk), pool

    def evaluate(self, theta) -> tuple[float, dict, np.ndarray]:
        """``(loss, margins, worst)``: :func:`evaluate` on every training and pool sample, and the
        ``pool_slots`` pool samples nearest their limits."""
        costs, pool = self.costs(theta)
        loss, margins = evaluate(costs, self.limits, self.settings, pool, self.pool_limits)
        return loss, margins, self._worst_of(pool)

    def _worst_of(self, pool: dict | None) -> np.ndarray:
        if pool is None or self.pool_limits is None or self.settings.pool_slots == 0:
            return np.zeros(0, int)
        return _worst(pool, self.pool_limits, self.settings.pool_slots)

    def minibatch(self, idx, worst) -> tuple[TuningProblem, TuningProblem | None]:
        """The training samples ``idx`` and the pool samples ``worst`` (``None``: none)."""
        pool = None if self.pool is None or len(worst) == 0 else _subset(self.pool, jnp.asarray(worst))
        return _subset(self.problem, jnp.asarray(idx)), pool


def prepare(
    controller, plant: Vehicle, ic: InitialConditions, settings: TuneSettings, pool: InitialConditions | None = None
) -> Prepared:
    """The limits from the start's peaks on ``ic`` and ``pool`` (each set its own), the caps
    (the thrust cap: the start's true peak over both), and the problems."""
    free = controller_gains(controller)
    if settings.max_thrust is not None:
        check_thrust_cap(settings.max_thrust, float(controller.vehicle.mass), float(controller.vehicle.gravity))
    theta_free = free.encode(controller)
    problem = training_problem(controller, plant, ic, settings, free)
    short = None if pool is None else training_problem(controller, plant, pool, settings, free, pool=True)
    free_prep = Prepared(free, problem, None, short, None, theta_free, None, settings, np.zeros(0, int))  # type: ignore[arg-type]
    costs0, pool0 = free_prep.costs(theta_free)
    thrust = (
        jnp.max(costs0["thrust_max"])
        if pool0 is None
        else jnp.maximum(jnp.max(costs0["thrust_max"]), jnp.max(pool0["thrust_max"]))
    )
    limits = reference_limits(costs0, settings, thrust)
    pool_limits = None if pool0 is None else reference_limits(pool0, settings, thrust)
    caps = level_caps(controller, limits, settings)
    gains = controller_gains(controller, caps=caps)
    problem = training_problem(controller, plant, ic, settings, gains)
    short = None if pool is None else training_problem(controller, plant, pool, settings, gains, pool=True)
    prepared = Prepared(
        gains, problem, limits, short, pool_limits, gains.encode(controller), caps, settings, np.zeros(0, int)
    )
    return dataclasses.replace(prepared, worst=prepared._worst_of(pool0))


@eqx.filter_jit
def _value_and_grad(problem, pool, theta, limits, pool_limits, objective, cvar):
    def loss(t):
        pool_costs = None if pool is None else pool.costs(t)
        return penalised_loss(problem.costs(t), limits, objective, cvar, pool_costs, pool_limits)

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
    gains, limits = prep.gains, prep.limits
    schedule = optax.cosine_decay_schedule(settings.learning_rate, settings.steps, alpha=0.1)
    opt = optax.chain(optax.clip_by_global_norm(CLIP), optax.adam(schedule))
    theta = jnp.asarray(prep.theta0)
    state = opt.init(theta)
    draws = minibatches(len(ic), settings.batch, settings.steps, settings.seed)
    history: list = []
    loss0, margins0, worst = prep.evaluate(prep.theta0)
    best = (_rank(loss0, margins0), np.asarray(prep.theta0), margins0)
    best_margins = dict(margins0)
    grad_s = forward_s = math.nan
    for step in range(settings.steps):
        sub, pool_sub = prep.minibatch(draws[step], worst)
        t0 = time.perf_counter()
        (loss, aux), grad = _value_and_grad(
            sub, pool_sub, theta, limits, prep.pool_limits, settings.objective, settings.cvar
        )
        grad = jax.block_until_ready(grad)
        if step == 1:  # compiled by now: time one gradient and one forward pass of a minibatch
            grad_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            jax.block_until_ready([_costs(p, theta) for p in (sub, pool_sub) if p is not None])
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
            **(
                {}
                if prep.pool_limits is None
                else {
                    "pool_torque": float(prep.pool_limits.torque),
                    "pool_tilt": float(tilt_from_soft(prep.pool_limits.tilt)),
                }
            ),
        },
        start_gains=gains.table(prep.theta0),
    )

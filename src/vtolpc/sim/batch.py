"""Batched closed-loop simulation with per-sample running summaries.

:func:`batch_summaries` flies many initial states at once and keeps **no trajectory**: each
sample runs the one closed loop of :mod:`vtolpc.sim.loop` (the dynamics, integrator, zero-order
hold and perturbations of :func:`vtolpc.simulate`) with the running-summary recorder
(:class:`vtolpc.sim.recorders.Summaries`, whose docstring defines the summaries), so they equal
those computed from ``simulate``'s trajectory. Divergence follows the one rule of
:mod:`vtolpc.sim.divergence`: a sample that goes bad is frozen at its last good state (a NaN never
reaches the other samples) and reports ``bad_step``. The same loop ``body`` runs vmapped in XLA
(:func:`_batch`) or compiled to SIMD C++ by :mod:`vtolpc.engines` (:func:`_run_native`;
``engine``, see :func:`batch_summaries`), perturbed or not: the native engine draws the same
random streams, bit for bit (:mod:`vtolpc.engines.random`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, DTypeLike, PyTree

from vtolpc.control.base import AbstractController
from vtolpc.control.state import ControllerState
from vtolpc.engines import EngineReport, NativeLoop, cached_loop, check_engine, run_engine, structure_key
from vtolpc.geometry.types import Matrix3, ScalarLike
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.sim.divergence import DivergenceBounds
from vtolpc.sim.loop import Carry, LoopParams, LoopShape, Program, closed_loop
from vtolpc.sim.recorders import SUMMARY_FIELDS, Summaries, Tolerance
from vtolpc.sim.simulate import initial_rotors
from vtolpc.sim.spec import Perturbations, SpecError, Timing
from vtolpc.validation import check_choice

__all__ = ["BatchStart", "batch_summaries", "cast_floats", "SUMMARY_FIELDS", "PRECISIONS"]

PRECISIONS = ("float64", "float32")


class BatchStart(NamedTuple):
    """How each sample of a batch starts.

    Attributes
    ----------
    state : State of (B, ...) arrays
        The initial states (not validated: a non-finite one is simply flagged at ``k = 0``).
    z0 : ControllerState of (B, ...) arrays, optional
        The controller states (default: ``controller.initial_state`` of each initial state, as
        :func:`vtolpc.simulate` does).
    estimate0 : State of (B, ...) arrays, optional
        Each sample's initial estimate, with an estimator (default: its true initial state).
    seeds : (B,) ints, optional
        Sample ``i``'s random streams are those of ``simulate(..., seed=seeds[i])``, so a sample
        re-runs exactly on its own (default: 0 for all).
    """

    state: State
    z0: ControllerState | None = None
    estimate0: State | None = None
    seeds: np.ndarray | None = None


def cast_floats(tree: PyTree, dtype: DTypeLike) -> PyTree:
    """``tree`` (a controller, a vehicle) with its floating-point array leaves cast to ``dtype``.

    Python-float constants in the code are weakly typed and the module constants (``E3``, the
    identity) are exact float32 arrays, so a float32 tree keeps the whole loop in float32.
    """

    def cast(a: Any) -> Any:
        if isinstance(a, (jax.Array, np.ndarray)) and jnp.issubdtype(a.dtype, jnp.floating):
            return jnp.asarray(a, dtype)
        return a

    return jax.tree_util.tree_map(cast, tree)


def _recorder(
    controller: AbstractController,
    eps_x: ScalarLike,
    cos_eps: ScalarLike,
    crit: tuple[Matrix3, float, float],
    dt: ScalarLike,
) -> Summaries:
    """The summaries' recorder: against the set point, or the moving point of a controller whose
    goal moves (:mod:`vtolpc.sim.recorders`)."""
    W, a, b = crit
    moving = controller if controller.follows_reference else None
    return Summaries(
        controller.target.position,
        W,
        a,
        b,
        eps_x,
        cos_eps,
        moving,
        dt if moving is not None else None,
        switches=controller.hybrid,
    )


class _Batch(NamedTuple):
    """The traced arguments of one batch: the loop's parameters, the recorder and the per-sample starts."""

    params: LoopParams
    recorder: Summaries
    state: State
    z0: ControllerState
    keys: jax.Array | None
    rotor0: object
    estimate0: State | None


def _init(program: Program, batch: _Batch) -> Carry:
    axes = (0, 0, None if batch.keys is None else 0, None if batch.estimate0 is None else 0)
    return jax.vmap(lambda s, z, key, est0: program.init(s, z, batch.rotor0, key, est0), in_axes=axes)(
        batch.state, batch.z0, batch.keys, batch.estimate0
    )


@functools.partial(jax.jit, static_argnames=("shape",))
def _batch(batch: _Batch, *, shape: LoopShape) -> dict[str, Array]:
    """The summaries of a batch on XLA: ``vmap`` over the samples of the loop in a ``lax.scan``."""
    program = closed_loop(batch.params, batch.recorder, shape)

    def run(carry: Carry) -> dict[str, Array]:
        carry, _ = jax.lax.scan(lambda c, _: program.body(c), carry, None, length=program.n_iter)
        return program.finish(carry)

    return jax.vmap(run)(_init(program, batch))


@functools.partial(jax.jit, static_argnames=("shape",))
def _init_batch(batch: _Batch, *, shape: LoopShape) -> Carry:
    return _init(closed_loop(batch.params, batch.recorder, shape), batch)


@functools.partial(jax.jit, static_argnames=("shape",))
def _finish_batch(params: LoopParams, recorder: Summaries, carry: Carry, *, shape: LoopShape) -> dict[str, Array]:
    return jax.vmap(closed_loop(params, recorder, shape).finish)(carry)


def _run_native(batch: _Batch, *, shape: LoopShape, threads: int) -> dict[str, Array]:
    """:func:`_batch` on the native engine: ``init`` and ``finish`` in JAX, the loop ``body`` in
    C++ (the random keys in the carry, the perturbation modules among the run-time parameters,
    every float an array of the loop's type: new gains, tolerances, perturbation sizes or a new
    ``dt`` do not recompile)."""
    dtype = np.asarray(batch.recorder.W).dtype
    f = lambda v: np.asarray(v, dtype)  # noqa: E731
    rec = batch.recorder
    rec = dataclasses.replace(
        rec,
        a=f(rec.a),
        b=f(rec.b),
        eps_x=f(rec.eps_x),
        cos_eps=f(rec.cos_eps),
        dt=None if rec.dt is None else f(rec.dt),
    )
    runtime = (batch.params._replace(dt=f(batch.params.dt), bounds=f(batch.params.bounds)), rec)
    carry0 = jax.device_get(_init_batch(batch._replace(params=runtime[0], recorder=runtime[1]), shape=shape))
    leaf_shapes = tuple((np.shape(x)[1:], np.asarray(x).dtype.str) for x in jax.tree_util.tree_leaves(carry0))
    key = ("batch", structure_key(runtime, dtype), shape.body_key, leaf_shapes)

    def body(p: tuple[LoopParams, Summaries], carry: Carry) -> Carry:
        return closed_loop(p[0], p[1], shape).body(carry)[0]

    def build() -> NativeLoop:
        return NativeLoop(body, jax.tree_util.tree_map(lambda x: x[0], carry0), dtype, params=runtime)

    loop = cached_loop(key, None, build)
    carry = loop(carry0, shape.n_iter, threads=threads, params=runtime)
    return _finish_batch(*runtime, carry, shape=shape)


@eqx.filter_jit
def _initial_states(controller: AbstractController, state: State) -> ControllerState:
    """The controller state each sample starts from (compiled once per controller structure:
    evaluated op by op, a hybrid law's initial logic over its potentials took longer than a
    second of simulated flight of the whole batch)."""
    return jax.vmap(controller.initial_state)(state)


def _criterion(controller: AbstractController, tolerance: Tolerance, dtype: DTypeLike) -> tuple[Matrix3, float, float]:
    """``(W, a, b)`` of the attitude criterion: against ``R*``, or against eq. (8)'s ``Rt = Rr^T R``
    (``R* = I``) for a moving goal."""
    Rs = np.eye(3) if controller.follows_reference else np.asarray(controller.target.attitude, float)
    if tolerance.attitude == "full":
        return jnp.asarray(Rs, dtype), 0.5, -0.5
    return jnp.asarray(Rs * np.array([0.0, 0.0, 1.0]), dtype), 1.0, 0.0


def batch_summaries(
    controller: AbstractController,
    plant: Vehicle,
    start: BatchStart | State,
    timing: Timing,
    perturbations: Perturbations | None = None,
    *,
    tolerance: Tolerance = Tolerance(),
    bounds: DivergenceBounds = DivergenceBounds(),
    precision: str = "float64",
    engine: str = "auto",
    threads: int = 1,
) -> tuple[dict, EngineReport]:
    """Running summaries of a batch of closed-loop runs (see the module docstring).

    Parameters
    ----------
    controller : AbstractController
    plant : Vehicle
    start : BatchStart or State
        The samples' initial states (a :class:`State` of (B, ...) arrays), and optionally their
        controller states, initial estimates and seeds (:class:`BatchStart`).
    timing : Timing
        Horizon, plant step and control mode.
    perturbations : Perturbations, optional
        As in :func:`vtolpc.simulate` (the same loop; thrust and torque summaries are then the
        applied ones), on either engine.
    tolerance : Tolerance
        When a sample counts as converged: position and attitude tolerances and the attitude
        criterion (``"full"`` or ``"tilt"``). A controller whose goal moves is judged against it:
        ``|x - x*(t)|`` and the attitude error ``Rt = Rr^T R`` of eq. (8) (:mod:`vtolpc.sim.recorders`).
    bounds : DivergenceBounds
    precision : ``"float64"`` (default) or ``"float32"``
        The floating-point type of the whole loop: with ``"float32"`` the controller's and the
        plant's parameters and the states are cast to float32 (faster per vehicle-step; the
        verdicts of ``vtolpc verify`` agree with float64, which a test checks). Summaries come
        back as float64 either way.
    engine : ``"auto"`` (default), ``"native"`` or ``"xla"``
    threads : int
        Threads of the native engine.

    Returns
    -------
    summaries : dict of NumPy arrays of shape (B,)
        Keys :data:`SUMMARY_FIELDS`, and ``switches`` (the number of jumps of each sample) for a
        hybrid controller, ``estimate_error`` and ``estimate_cos`` (the final estimate against the
        truth, :mod:`vtolpc.sim.recorders`) with an estimator.
    report : EngineReport
        Which engine ran, and why ``"auto"`` fell back.
    """
    check_choice("precision", precision, PRECISIONS)
    check_engine(engine)
    perturbations = Perturbations() if perturbations is None else perturbations
    start = start if isinstance(start, BatchStart) else BatchStart(start)
    shape = LoopShape.of(timing, perturbations)
    dtype = jnp.dtype(precision)
    state = State(*(jnp.asarray(a, jnp.float64) for a in start.state))
    B = state.x.shape[0]
    z0 = _initial_states(controller, state) if start.z0 is None else start.z0
    keys, rotor0, est0 = None, (), None
    if start.estimate0 is not None:
        if perturbations.estimator is None:
            raise SpecError("estimate0 applies only with an estimator other than the pass-through one.", "estimate0")
        est0 = State(*(jnp.asarray(a, dtype) for a in start.estimate0))
    if perturbations.perturbed:
        seeds = np.zeros(B, np.uint32) if start.seeds is None else np.asarray(start.seeds)
        if seeds.shape != (B,) or not np.all((seeds >= 0) & (seeds < 2**32)):
            raise SpecError(f"seeds must be {B} integers in [0, 2**32).", "seeds")
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds.astype(np.uint32)))
        rotor0 = cast_floats(initial_rotors(perturbations, plant, None), dtype)
    params = LoopParams.of(controller, plant, timing.dt, bounds.as_tuple(), perturbations)
    params = cast_floats(params, dtype)._replace(dt=timing.dt, bounds=bounds.as_tuple())
    crit = _criterion(controller, tolerance, dtype)
    eps = (tolerance.eps_x, float(np.cos(np.radians(tolerance.eps_R_deg))))
    recorder = _recorder(params.controller, *eps, crit, timing.dt)
    batch = _Batch(
        params,
        recorder,
        State(*(jnp.asarray(a, dtype) for a in state)),
        cast_floats(jax.tree_util.tree_map(jnp.asarray, z0), dtype),
        keys,
        rotor0,
        est0,
    )
    out, ran = run_engine(
        engine,
        lambda: _run_native(batch, shape=shape, threads=threads),
        lambda: _batch(batch, shape=shape),
    )
    out = jax.device_get(out)
    fields = (
        SUMMARY_FIELDS
        + (("switches",) if controller.hybrid else ())
        + (("estimate_error", "estimate_cos") if perturbations.estimator is not None else ())
    )
    summaries = {
        k: np.asarray(out[k], np.float64 if np.issubdtype(out[k].dtype, np.floating) else out[k].dtype) for k in fields
    }
    return summaries, ran

"""Batched closed-loop simulation with per-sample running summaries.

:func:`batch_summaries` flies many initial states at once and keeps **no trajectory**: each
sample runs the one closed loop of :mod:`vtolpc.sim.loop` (the dynamics, integrator, zero-order
hold and perturbations of :func:`vtolpc.simulate`) with the running-summary observer
(:class:`vtolpc.sim.observers.Summaries`, whose docstring defines the summaries), so they equal
those computed from ``simulate``'s trajectory. Divergence follows the one rule of
:mod:`vtolpc.sim.divergence`: a sample that goes bad is frozen at its last good state (a NaN never
reaches the other samples) and reports ``bad_step``. The same loop ``body`` runs vmapped in XLA
(:func:`_batch`) or compiled to SIMD C++ by :mod:`vtolpc.engines` (:func:`_run_native`;
``engine``, see :func:`batch_summaries`), perturbed or not: the native engine draws the same
random streams, bit for bit (:mod:`vtolpc.engines.random`).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.engines import NativeLoop, cached_loop, run_engine, structure_key
from vtolpc.model.vehicle import State
from vtolpc.sim.divergence import DivergenceBounds
from vtolpc.sim.estimators import check_estimation
from vtolpc.sim.loop import LoopParams, LoopShape, closed_loop
from vtolpc.sim.observers import SUMMARY_FIELDS, Summaries
from vtolpc.sim.perturbations import DEFAULT_NOISE_RATE, active_measurement, check_perturbations, is_perturbed

__all__ = ["batch_summaries", "cast_floats", "SUMMARY_FIELDS", "PRECISIONS", "ENGINES"]

PRECISIONS = ("float64", "float32")
ENGINES = ("auto", "native", "xla")
ATTITUDE_CRITERIA = ("full", "tilt")


def cast_floats(tree, dtype):
    """``tree`` (a controller, a vehicle) with its floating-point array leaves cast to ``dtype``.

    Python-float constants in the code are weakly typed and the module constants (``E3``, the
    identity) are exact float32 arrays, so a float32 tree keeps the whole loop in float32.
    """

    def cast(a):
        if isinstance(a, (jax.Array, np.ndarray)) and jnp.issubdtype(a.dtype, jnp.floating):
            return jnp.asarray(a, dtype)
        return a

    return jax.tree_util.tree_map(cast, tree)


def _observer(controller, eps_x, cos_eps, crit, dt):
    """The summaries' observer: against the set point, or the moving reference of a controller
    that follows one (:mod:`vtolpc.sim.observers`)."""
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


@functools.partial(jax.jit, static_argnames=("n_steps", "substeps", "control", "delay", "noise_rate", "sensor_periods"))
def _batch(
    controller,
    plant,
    x0,
    v0,
    R0,
    w0,
    z0,
    dt,
    eps_x,
    cos_eps,
    bounds,
    crit,
    keys=None,
    rotor0=(),
    disturbance=None,
    measurement=None,
    actuator=None,
    sensors=None,
    estimator=None,
    estimate0=None,
    *,
    n_steps,
    substeps,
    control,
    delay=False,
    noise_rate=DEFAULT_NOISE_RATE,
    sensor_periods=None,
):
    """The summaries of a batch on XLA: ``vmap`` over the samples (and their ``keys``, when
    perturbed, and initial estimates ``estimate0``, a batched State or ``None``) of the loop in a
    ``lax.scan``."""
    params = LoopParams(controller, plant, dt, bounds, disturbance, measurement, actuator, sensors, estimator)
    shape = LoopShape(control, substeps, n_steps, delay, noise_rate, sensor_periods)
    program = closed_loop(params, _observer(controller, eps_x, cos_eps, crit, dt), shape)

    def one(x, v, R, w, z, key, est0):
        carry = program.init(State(x, v, R, w), z, rotor0, key, est0)
        carry, _ = jax.lax.scan(lambda c, _: program.body(c), carry, None, length=program.n_iter)
        return program.finish(carry)

    axes = (0, 0, 0, 0, 0, None if keys is None else 0, None if estimate0 is None else 0)
    return jax.vmap(one, in_axes=axes)(x0, v0, R0, w0, z0, keys, estimate0)


def _native_params(controller, plant, dt, eps_x, cos_eps, bounds, crit, perturbations, dtype):
    """The loop's parameters and the observer with every float an array of the loop's type: the
    native kernel reads them at run time, so new gains, tolerances, perturbation sizes or a new
    ``dt`` do not recompile."""
    f = lambda v: np.asarray(v, dtype)  # noqa: E731
    params = LoopParams(controller, plant, f(dt), f(bounds), *perturbations)
    return params, _observer(controller, f(eps_x), f(cos_eps), (crit[0], f(crit[1]), f(crit[2])), f(dt))


@functools.partial(jax.jit, static_argnames=("shape",))
def _init_batch(params, observer, x0, v0, R0, w0, z0, keys, rotor0, estimate0=None, *, shape):
    program = closed_loop(params, observer, shape)
    return jax.vmap(
        lambda x, v, R, w, z, key, est0: program.init(State(x, v, R, w), z, rotor0, key, est0),
        in_axes=(0, 0, 0, 0, 0, None if keys is None else 0, None if estimate0 is None else 0),
    )(x0, v0, R0, w0, z0, keys, estimate0)


@functools.partial(jax.jit, static_argnames=("shape",))
def _finish_batch(params, observer, carry, *, shape):
    return jax.vmap(closed_loop(params, observer, shape).finish)(carry)


def _run_native(
    controller,
    plant,
    x0,
    v0,
    R0,
    w0,
    z0,
    dt,
    eps_x,
    cos_eps,
    bounds,
    crit,
    keys=None,
    rotor0=(),
    disturbance=None,
    measurement=None,
    actuator=None,
    sensors=None,
    estimator=None,
    estimate0=None,
    *,
    n_steps,
    substeps,
    control,
    delay=False,
    noise_rate=DEFAULT_NOISE_RATE,
    sensor_periods=None,
    threads,
):
    """:func:`_batch` on the native engine: ``init`` and ``finish`` in JAX, the loop ``body`` in
    C++ (the random keys in the carry, the perturbation modules among the run-time parameters)."""
    dtype = np.asarray(crit[0]).dtype
    runtime = _native_params(
        controller,
        plant,
        dt,
        eps_x,
        cos_eps,
        bounds,
        crit,
        (disturbance, measurement, actuator, sensors, estimator),
        dtype,
    )
    shape = LoopShape(control, substeps, n_steps, delay, noise_rate, sensor_periods)
    carry0 = jax.device_get(_init_batch(*runtime, x0, v0, R0, w0, z0, keys, rotor0, estimate0, shape=shape))
    leaf_shapes = tuple((np.shape(x)[1:], np.asarray(x).dtype.str) for x in jax.tree_util.tree_leaves(carry0))
    key = ("batch", structure_key(runtime, dtype), shape.body_key, leaf_shapes)

    def body(p, carry):
        return closed_loop(p[0], p[1], shape).body(carry)[0]

    def build():
        return NativeLoop(body, jax.tree_util.tree_map(lambda x: x[0], carry0), dtype, params=runtime)

    loop = cached_loop(key, None, build)
    carry = loop(carry0, shape.n_iter, threads=threads, params=runtime)
    return _finish_batch(*runtime, carry, shape=shape)


@eqx.filter_jit
def _initial_integral_states(controller, x, v, R, w):
    """The controller state each sample starts from (compiled once per controller structure:
    evaluated op by op, a hybrid law's initial logic over its potentials took longer than a
    second of simulated flight of the whole batch)."""
    return jax.vmap(lambda x, v, R, w: controller.initial_integral_state_at(State(x, v, R, w)))(x, v, R, w)


def batch_summaries(
    controller,
    plant,
    x0,
    v0,
    R0,
    w0,
    cfg,
    *,
    eps_x: float,
    eps_R_deg: float,
    bounds: DivergenceBounds = DivergenceBounds(),
    z0=None,
    precision: str = "float64",
    disturbance=None,
    measurement=None,
    actuator=None,
    delay: bool = False,
    seeds=None,
    attitude: str = "full",
    engine: str = "auto",
    threads: int = 1,
    report: dict | None = None,
    sensors=None,
    estimator=None,
    estimate0=None,
) -> dict:
    """Running summaries of a batch of closed-loop runs (see the module docstring).

    Parameters
    ----------
    controller : AbstractController
    plant : Vehicle
    x0, v0, w0 : (B, 3) and R0 : (B, 3, 3)
        Initial states (not validated here: a non-finite one is simply flagged at ``k = 0``).
    cfg : SimulationConfig
        ``t_final, dt, control, control_rate`` (:meth:`SimulationConfig.make`).
    eps_x, eps_R_deg : position (m) and attitude (deg) tolerances.
    bounds : DivergenceBounds
    z0 : (B, p), optional; default ``controller.initial_integral_state_at`` of each initial state
        (as :func:`vtolpc.simulate` does).
    precision : ``"float64"`` (default) or ``"float32"``
        The floating-point type of the whole loop: with ``"float32"`` the controller's and the
        plant's parameters and the states are cast to float32 (faster per vehicle-step; the
        verdicts of ``vtolpc verify`` agree with float64, which a test checks). Summaries come
        back as float64 either way.
    disturbance, measurement, actuator, delay
        Perturbations as in :func:`vtolpc.simulate` (the same loop; thrust and torque summaries
        are then the applied ones), on either engine.
    seeds : (B,) ints, optional
        Sample ``i``'s random streams are those of ``simulate(..., seed=seeds[i])``, so a sample
        re-runs exactly on its own (default: ``0`` for all).
    attitude : ``"full"`` (default) or ``"tilt"``
        The attitude error measured against ``eps_R_deg`` (and in ``final_cos``): the geodesic
        angle of ``R*^T R``, or only the angle between the thrust axes ``R e3`` and ``R* e3`` (any
        heading; for laws that do not enforce ``R*``'s yaw, such as heading hold). A controller
        that follows a moving reference is judged against it: ``|x - x*(t)|`` and the attitude
        error ``Rt = Rr^T R`` of eq. (8) (:mod:`vtolpc.sim.observers`).
    sensors, estimator
        The controller flies on the estimator's estimate (as in :func:`vtolpc.simulate`).
    estimate0 : State of (B, ...) arrays, optional
        Each sample's initial estimate (default: its true initial state).

    Returns
    -------
    dict of NumPy arrays of shape (B,), keys :data:`SUMMARY_FIELDS`, and ``switches`` (the number
    of jumps of each sample) for a hybrid controller, ``estimate_error`` and ``estimate_cos`` (the
    final estimate against the truth, :mod:`vtolpc.sim.observers`) with an estimator.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}.")
    if attitude not in ATTITUDE_CRITERIA:
        raise ValueError(f"attitude must be one of {', '.join(ATTITUDE_CRITERIA)}, got {attitude!r}.")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}.")
    report = {} if report is None else report
    dtype = jnp.dtype(precision)
    f64 = [jnp.asarray(a, jnp.float64) for a in (x0, v0, R0, w0)]
    B = f64[0].shape[0]
    if z0 is None:  # per sample: a controller may start its filters or held heading from the state
        z0 = _initial_integral_states(controller, *f64)
    # a moving reference: the criterion applies to eq. (8)'s Rt = Rr^T R, so its R* is I
    Rs = np.eye(3) if controller.follows_reference else np.asarray(controller.target.attitude, float)
    if attitude == "full":
        crit = (jnp.asarray(Rs, dtype), 0.5, -0.5)
    else:
        crit = (jnp.asarray(Rs * np.array([0.0, 0.0, 1.0]), dtype), 1.0, 0.0)
    eps = (float(eps_x), float(np.cos(np.radians(eps_R_deg))))
    loop = (cast_floats(controller, dtype), cast_floats(plant, dtype)) + tuple(
        jnp.asarray(a, dtype) for a in (*f64, z0)
    )
    args = (*loop, cfg.dt, *eps, bounds.as_tuple(), crit)
    steps = dict(n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control)
    measurement = active_measurement(measurement)
    sensors, estimator, periods, _ = check_estimation(cfg, sensors, estimator, measurement, None)
    if estimator is None and estimate0 is not None:
        raise ValueError("estimate0 applies only with an estimator other than the pass-through one.")
    if estimator is not None or is_perturbed(disturbance, measurement, actuator, delay):
        _, rotor0, noise_rate = check_perturbations(cfg, plant, disturbance, measurement, actuator, delay, 0, None)
        seeds = np.zeros(B, np.uint32) if seeds is None else np.asarray(seeds)
        if seeds.shape != (B,) or not np.all((seeds >= 0) & (seeds < 2**32)):
            raise ValueError(f"seeds must be {B} integers in [0, 2**32).")
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds.astype(np.uint32)))
        args += (keys, *(cast_floats(m, dtype) for m in (rotor0, disturbance, measurement, actuator)))
        steps.update(delay=bool(delay), noise_rate=noise_rate)
        if estimator is not None:
            est0 = None if estimate0 is None else State(*(jnp.asarray(a, dtype) for a in estimate0))
            args += (cast_floats(sensors, dtype), cast_floats(estimator, dtype), est0)
            steps.update(sensor_periods=periods)
    out, ran = run_engine(
        engine,
        lambda: _run_native(*args, threads=threads, **steps),
        lambda: _batch(*args, **steps),
    )
    report.update(ran.as_dict())
    out = jax.device_get(out)
    return {
        k: np.asarray(out[k], np.float64 if np.issubdtype(out[k].dtype, np.floating) else out[k].dtype)
        for k in SUMMARY_FIELDS
        + (("switches",) if controller.hybrid else ())
        + (("estimate_error", "estimate_cos") if estimator is not None else ())
    }

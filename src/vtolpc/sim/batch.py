"""Batched closed-loop simulation with per-sample running summaries (GitHub issue 5).

:func:`batch_summaries` flies many initial states at once, ``jax.vmap`` of a per-sample loop, and
keeps **no trajectory**: each sample carries a handful of scalars that are updated at every plant
step inside the compiled loop (running reductions). The loop is written here with ``lax.scan``
over :func:`vtolpc.sim.integrate.rkmk4_step` and the vector fields of :mod:`vtolpc.sim.simulate`
(:func:`_closed_loop_field` for ``continuous`` control, :func:`_held_input_field` for ``digital``),
so the dynamics, the integrator and the zero-order hold are exactly those of
:func:`vtolpc.simulate`; the summaries equal those computed from its trajectory. The same loop
body (:func:`_sample_program`) runs either vmapped in XLA or compiled to SIMD C++ by
:mod:`vtolpc.engines.native` (``engine``, see :func:`batch_summaries`).

The summaries are taken over the same ``N = n_steps + 1`` samples ``t_k = k dt`` that
:func:`vtolpc.simulate` logs (the last one with the controller re-evaluated at the final state):

``last_out_x``
    Largest ``k`` with ``|x_k - x*| >= eps_x`` (``-1`` if none): the settling time is ``t_{k+1}``.
``last_violation``
    Largest ``k`` with ``|x_k - x*| >= eps_x`` or ``angle(R*^T R_k) >= eps_R`` (``-1`` if none).
``min_b3z``
    ``min_k e3 . R_k e3`` (the peak tilt is its arccos).
``max_thrust, min_thrust, max_torque, max_z``
    Extremes of ``u``, ``|tau|`` and ``e3 . x`` (e3 points down: the largest fall).
``bad_step``
    First ``k`` at which the state is not finite or leaves the :class:`DivergenceBounds`
    (``-1`` if never). From then on the sample's state is **frozen** (``jnp.where``), so a NaN
    or a blow-up never reaches the other samples of the batch, and its reductions stop.
``final_error, final_cos``
    ``|x_N - x*|`` and ``(tr(R*^T R_N) - 1) / 2`` at the end (or at the frozen state); with
    ``attitude="tilt"`` the cosine is ``(R* e3) . (R_N e3)`` (and so for ``last_violation``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.sim.integrate import rkmk4_step
from vtolpc.model.disturbances import MeasurementNoise
from vtolpc.sim.simulate import (
    DivergenceBounds, _check_perturbations, _closed_loop_field, _held_input_field, _iterations, perturbed_program,
)
from vtolpc.model.vehicle import State

__all__ = ["batch_summaries", "cast_floats", "SUMMARY_FIELDS", "PRECISIONS", "ENGINES"]

PRECISIONS = ("float64", "float32")
ENGINES = ("auto", "native", "xla")
ATTITUDE_CRITERIA = ("full", "tilt")

SUMMARY_FIELDS = (
    "last_out_x",
    "last_violation",
    "min_b3z",
    "max_thrust",
    "min_thrust",
    "max_torque",
    "max_z",
    "bad_step",
    "final_error",
    "final_cos",
)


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


def _init_acc(dtype):
    i = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return dict(
        last_out_x=i(-1),
        last_violation=i(-1),
        min_b3z=f(jnp.inf),
        max_thrust=f(-jnp.inf),
        min_thrust=f(jnp.inf),
        max_torque=f(-jnp.inf),
        max_z=f(-jnp.inf),
    )


def _attitude_cos(crit, R):
    """Cosine of the attitude error of ``R`` under the criterion ``crit = (W, a, b)``: ``a tr(W^T R) + b``.

    ``(R*, 1/2, -1/2)`` gives the geodesic angle of ``R*^T R`` (the full attitude); ``W`` = ``R*``
    with only its third column, ``a = 1, b = 0`` gives the angle between ``R e3`` and ``R* e3`` (the
    tilt, any heading).
    """
    W, a, b = crit
    return a * jnp.sum(W * R) + b


def _observe(acc, k, R, x, out, active, xs, crit, eps_x, cos_eps, applied=None):
    """Fold sample ``k`` (state ``R, x`` and the controller output applied there) into ``acc``;
    ``applied = (u, tau)`` when the actuator's output differs from the command ``out``."""
    e = jnp.sqrt(jnp.sum((x - xs) ** 2))
    c = _attitude_cos(crit, R)
    out_x = e >= eps_x
    viol = out_x | (c <= cos_eps)
    thrust, torque = (out.thrust, out.torque) if applied is None else applied
    tau = jnp.sqrt(jnp.sum(torque**2))
    w = lambda cond, new, old: jnp.where(active & cond, new, old)  # noqa: E731
    return dict(
        last_out_x=w(out_x, k, acc["last_out_x"]),
        last_violation=w(viol, k, acc["last_violation"]),
        min_b3z=w(True, jnp.minimum(acc["min_b3z"], R[2, 2]), acc["min_b3z"]),
        max_thrust=w(True, jnp.maximum(acc["max_thrust"], thrust), acc["max_thrust"]),
        min_thrust=w(True, jnp.minimum(acc["min_thrust"], thrust), acc["min_thrust"]),
        max_torque=w(True, jnp.maximum(acc["max_torque"], tau), acc["max_torque"]),
        max_z=w(True, jnp.maximum(acc["max_z"], x[2]), acc["max_z"]),
    )


def _healthy(R, y, bounds):
    x, v, w, z = y
    finite = jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v))
    finite = finite & jnp.all(jnp.isfinite(w)) & jnp.all(jnp.isfinite(z))
    bp, bv, bw = bounds
    inside = (jnp.sum(x * x) <= bp * bp) & (jnp.sum(v * v) <= bv * bv) & (jnp.sum(w * w) <= bw * bw)
    return finite & inside


def _freeze(active, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, old)


def _sample_program(controller, plant, dt, eps_x, cos_eps, bounds, crit, *, substeps, control):
    """The loop of one sample as ``(init, body, finish)``.

    ``init(x0, v0, R0, w0, z0)`` gives the carry, ``body(carry)`` advances it by one control
    period (one plant step in continuous control), and ``finish(carry)`` folds the final sample
    and returns the summaries. :func:`_one_sample` runs ``body`` in a ``lax.scan``; the native
    engine (:mod:`vtolpc.engines.native`) compiles the same ``body`` to SIMD C++.
    """
    xs = controller.target.position

    def init(x0, v0, R0, w0, z0):
        y0 = (x0, v0, w0, z0)
        active0 = _healthy(R0, y0, bounds)
        return (R0, y0, jnp.zeros((), jnp.int32), active0, jnp.where(active0, -1, 0).astype(jnp.int32), _init_acc(x0.dtype))

    def advance(carry, R1, y1, out, R, y):
        """Observe step start ``(R, y)`` under ``out``, then move to ``(R1, y1)`` unless it is bad."""
        _, _, k, active, bad, acc = carry
        acc = _observe(acc, k, R, y[0], out, active, xs, crit, eps_x, cos_eps)
        ok = _healthy(R1, y1, bounds)
        bad = jnp.where(active & ~ok, k + 1, bad)
        new_active = active & ok
        R, y = _freeze(new_active, (R1, y1), (R, y))
        return (R, y, k + 1, new_active, bad, acc)

    if control == "continuous":
        field = _closed_loop_field(controller, plant)

        def body(carry):
            R, y = carry[0], carry[1]
            R1, y1, out = rkmk4_step(field, R, y, dt)
            return advance(carry, R1, y1, out, R, y)

    else:
        period = dt * substeps

        def body(carry):
            R, y = carry[0], carry[1]
            x, v, w, z = y
            out = controller(State(x, v, R, w), z)
            field = _held_input_field(plant, out.thrust, out.torque)

            def sub(c, _):
                Rs_, ys_ = c[0], c[1]
                R1, y1, _ = rkmk4_step(field, Rs_, ys_, dt)
                return advance(c, R1, y1, out, Rs_, ys_), None

            c, _ = jax.lax.scan(sub, carry, None, length=substeps)
            R1, y1, k, active, bad, acc = c
            x1, v1, w1, z1 = y1
            z_new = jnp.where(active, z + period * out.z_dot, z1)
            ok = jnp.all(jnp.isfinite(z_new))
            bad = jnp.where(active & ~ok, k, bad)
            active = active & ok
            z_new = jnp.where(active, z_new, z1)
            return (R1, (x1, v1, w1, z_new), k, active, bad, acc)

    def finish(carry):
        R, y, k, active, bad, acc = carry
        x, v, w, z = y
        out = controller(State(x, v, R, w), z)
        acc = _observe(acc, k, R, x, out, active, xs, crit, eps_x, cos_eps)
        acc["bad_step"] = bad
        acc["final_error"] = jnp.sqrt(jnp.sum((x - xs) ** 2))
        acc["final_cos"] = _attitude_cos(crit, R)
        return acc

    return init, body, finish


def _one_sample(controller, plant, x0, v0, R0, w0, z0, dt, eps_x, cos_eps, bounds, crit, *, n_steps, substeps, control):
    init, body, finish = _sample_program(controller, plant, dt, eps_x, cos_eps, bounds, crit, substeps=substeps, control=control)
    carry, _ = jax.lax.scan(lambda c, _: (body(c), None), init(x0, v0, R0, w0, z0), None, length=_iterations(n_steps, substeps, control))
    return finish(carry)


def _one_perturbed_sample(
    controller, plant, x0, v0, R0, w0, z0, key, rotor0, dt, eps_x, cos_eps, bounds, crit, disturbance, measurement,
    actuator, *, n_steps, substeps, control, delay, noise_rate,
):
    """:func:`_one_sample` for a perturbed plant (:func:`vtolpc.sim.simulate.perturbed_program`, the
    loop of :func:`vtolpc.simulate` with disturbances, noise, actuator and delay).

    The reductions fold the logged samples of that loop: the state at each plant step's start and
    the *applied* thrust and torque. A sample is not frozen when it goes bad (the vmapped lanes are
    independent, so it cannot affect the others); its reductions stop at ``bad_step`` and its final
    error is NaN.
    """
    xs = controller.target.position
    init, step, n_iter, final = perturbed_program(
        controller, plant, dt, disturbance, measurement, actuator, key,
        n_steps=n_steps, substeps=substeps, control=control, delay=delay, noise_rate=noise_rate,
    )

    def fold(state, log):
        k, active, bad, acc = state
        ok = _healthy(log["R"], (log["x"], log["v"], log["w"], log["z"]), bounds)
        bad = jnp.where(active & ~ok, k, bad)
        active = active & ok
        acc = _observe(acc, k, log["R"], log["x"], log["out"], active, xs, crit, eps_x, cos_eps, (log["u"], log["tau"]))
        return (k + 1, active, bad, acc)

    def body(c, _):
        inner, summary = c
        inner, logs = step(inner, None)
        if control == "continuous":
            summary = fold(summary, logs)
        else:
            for i in range(substeps):
                summary = fold(summary, jax.tree_util.tree_map(lambda a: a[i], logs))
        return (inner, summary), None

    summary0 = (jnp.zeros((), jnp.int32), jnp.asarray(True), jnp.asarray(-1, jnp.int32), _init_acc(x0.dtype))
    carry0 = init(State(x0, v0, R0, w0), z0, rotor0)
    (carry, summary), _ = jax.lax.scan(body, (carry0, summary0), None, length=n_iter)
    last = final(carry)
    _, active, bad, acc = fold(summary, last)
    acc["bad_step"] = bad
    nan = jnp.asarray(jnp.nan, x0.dtype)
    acc["final_error"] = jnp.where(active, jnp.sqrt(jnp.sum((last["x"] - xs) ** 2)), nan)
    acc["final_cos"] = jnp.where(active, _attitude_cos(crit, last["R"]), nan)
    return acc


@functools.partial(jax.jit, static_argnames=("n_steps", "substeps", "control", "delay", "noise_rate"))
def _batch_perturbed(
    controller, plant, x0, v0, R0, w0, z0, keys, rotor0, dt, eps_x, cos_eps, bounds, crit, disturbance, measurement,
    actuator, *, n_steps, substeps, control, delay, noise_rate,
):
    f = functools.partial(
        _one_perturbed_sample, n_steps=n_steps, substeps=substeps, control=control, delay=delay, noise_rate=noise_rate
    )
    return jax.vmap(f, in_axes=(None, None, 0, 0, 0, 0, 0, 0, None, None, None, None, None, None, None, None, None))(
        controller, plant, x0, v0, R0, w0, z0, keys, rotor0, dt, eps_x, cos_eps, bounds, crit, disturbance, measurement, actuator
    )


@functools.partial(jax.jit, static_argnames=("n_steps", "substeps", "control"))
def _batch(controller, plant, x0, v0, R0, w0, z0, dt, eps_x, cos_eps, bounds, crit, *, n_steps, substeps, control):
    f = functools.partial(_one_sample, n_steps=n_steps, substeps=substeps, control=control)
    return jax.vmap(f, in_axes=(None, None, 0, 0, 0, 0, 0, None, None, None, None, None))(
        controller, plant, x0, v0, R0, w0, z0, dt, eps_x, cos_eps, bounds, crit
    )


@functools.partial(jax.jit, static_argnames=("substeps", "control"))
def _init_batch(controller, plant, x0, v0, R0, w0, z0, dt, eps_x, cos_eps, bounds, crit, *, substeps, control):
    init, _, _ = _sample_program(controller, plant, dt, eps_x, cos_eps, bounds, crit, substeps=substeps, control=control)
    return jax.vmap(init)(x0, v0, R0, w0, z0)


@functools.partial(jax.jit, static_argnames=("substeps", "control"))
def _finish_batch(controller, plant, carry, dt, eps_x, cos_eps, bounds, crit, *, substeps, control):
    _, _, finish = _sample_program(controller, plant, dt, eps_x, cos_eps, bounds, crit, substeps=substeps, control=control)
    return jax.vmap(finish)(carry)


def _run_native(controller, plant, x0, v0, R0, w0, z0, dt, eps_x, cos_eps, bounds, crit, *, n_steps, substeps, control, threads):
    """:func:`_batch` on the native engine: ``init`` and ``finish`` in JAX, the loop in C++."""
    from vtolpc.engines.native import NativeLoop, cached_loop, structure_key

    args = (dt, eps_x, cos_eps, bounds, crit)
    carry0 = _init_batch(controller, plant, x0, v0, R0, w0, z0, *args, substeps=substeps, control=control)
    carry0 = jax.device_get(carry0)
    W, a, b = crit
    dtype = np.asarray(W).dtype
    # read by the kernel at run time, so new gains, tolerances or a new dt do not recompile
    settings = np.asarray([a, b, dt, eps_x, cos_eps, *bounds], dtype)
    params = (controller, plant, W, settings)
    shapes = tuple((np.shape(x)[1:], np.asarray(x).dtype.str) for x in jax.tree_util.tree_leaves(carry0))
    key = ("batch", structure_key(params, dtype), substeps, control, shapes)

    def body(p, carry):
        ctl, veh, W_, s_ = p
        _, step, _ = _sample_program(
            ctl, veh, s_[2], s_[3], s_[4], (s_[5], s_[6], s_[7]), (W_, s_[0], s_[1]), substeps=substeps, control=control
        )
        return step(carry)

    def build():
        return NativeLoop(body, jax.tree_util.tree_map(lambda x: x[0], carry0), dtype, params=params)

    loop = cached_loop(key, None, build)
    carry = loop(carry0, _iterations(n_steps, substeps, control), threads=threads, params=params)
    return _finish_batch(controller, plant, carry, *args, substeps=substeps, control=control)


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
        Perturbations as in :func:`vtolpc.simulate`; with any of them the loop of ``simulate``'s
        perturbed path runs (thrust and torque summaries are then the applied ones).
    seeds : (B,) ints, optional
        Sample ``i``'s random streams are those of ``simulate(..., seed=seeds[i])``, so a sample
        re-runs exactly on its own (default: ``0`` for all).
    attitude : ``"full"`` (default) or ``"tilt"``
        The attitude error measured against ``eps_R_deg`` (and in ``final_cos``): the geodesic
        angle of ``R*^T R``, or only the angle between the thrust axes ``R e3`` and ``R* e3`` (any
        heading; for laws that do not enforce ``R*``'s yaw, such as heading hold).

    Returns
    -------
    dict of NumPy arrays of shape (B,), keys :data:`SUMMARY_FIELDS`.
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
        z0 = jax.vmap(lambda x, v, R, w: controller.initial_integral_state_at(State(x, v, R, w)))(*f64)
    Rs = np.asarray(controller.target.attitude, float)
    if attitude == "full":
        crit = (jnp.asarray(Rs, dtype), 0.5, -0.5)
    else:
        crit = (jnp.asarray(Rs * np.array([0.0, 0.0, 1.0]), dtype), 1.0, 0.0)
    eps = (float(eps_x), float(np.cos(np.radians(eps_R_deg))))
    box = (float(bounds.position), float(bounds.velocity), float(bounds.angular_velocity))
    loop = (cast_floats(controller, dtype), cast_floats(plant, dtype)) + tuple(
        jnp.asarray(a, dtype) for a in (*f64, z0)
    )
    if isinstance(measurement, MeasurementNoise) and measurement.is_zero:
        measurement = None
    if not (disturbance is None and measurement is None and actuator is None and not delay):
        from vtolpc.engines import perturbed_engine

        ran = perturbed_engine(engine)
        _, rotor0, noise_rate = _check_perturbations(cfg, plant, disturbance, measurement, actuator, delay, 0, None)
        seeds = np.zeros(B, np.uint32) if seeds is None else np.asarray(seeds)
        if seeds.shape != (B,) or not np.all((seeds >= 0) & (seeds < 2**32)):
            raise ValueError(f"seeds must be {B} integers in [0, 2**32).")
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds.astype(np.uint32)))
        out = _batch_perturbed(
            *loop, keys, cast_floats(rotor0, dtype), cfg.dt, *eps, box, crit,
            cast_floats(disturbance, dtype), cast_floats(measurement, dtype), cast_floats(actuator, dtype),
            n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control, delay=bool(delay), noise_rate=noise_rate,
        )
        report.update(ran.as_dict())
    else:
        from vtolpc.engines import run_engine

        steps = dict(n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control)
        out, ran = run_engine(
            engine,
            lambda: _run_native(*loop, cfg.dt, *eps, box, crit, threads=threads, **steps),
            lambda: _batch(*loop, cfg.dt, *eps, box, crit, **steps),
        )
        report.update(ran.as_dict())
    out = jax.device_get(out)
    return {k: np.asarray(v, np.float64 if np.issubdtype(v.dtype, np.floating) else v.dtype) for k, v in out.items()}

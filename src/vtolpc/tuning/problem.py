r"""The tuning problem: a batch of closed-loop runs as a differentiable function of ``theta``.

:class:`TuningProblem` holds what stays fixed while the gains move: the controller whose gains are
tuned (its other modules, its nominal vehicle and set point), the :class:`ControllerGains` that
map ``theta`` to gains, the plant, the training initial conditions and the simulation step. Its
:meth:`~TuningProblem.costs` flies the batch with the one closed loop of :mod:`vtolpc.sim.loop`,
observed by :class:`~vtolpc.tuning.objectives.Costs`, ``vmap`` over the samples. By default the
control is digital with one plant step per control period (the feedback evaluated once per step
and held, as ``vtolpc verify`` flies it at its own rate): the loop body then holds one evaluation
of eq. (6) instead of four (one per Runge-Kutta stage in continuous control), which makes the
forward pass, its gradient and their compilation about three times cheaper.

Gradients are taken in reverse mode (``jax.grad``) through the ``lax.scan`` of the loop, with
:func:`jax.checkpoint` over its body: the backward pass stores one carry per step (a few dozen
numbers per sample) and recomputes each step's internals, instead of storing them (thousands of
intermediates per step, for the nested JVPs of eq. (6)), at the price of one more forward pass.
Forward mode (``jax.jacfwd``) would need one tangent per gain (14 for the paper's controller), each
costing more than a forward pass; see ``docs/how-to/tune.md`` for the measured ratio.

:func:`penalised_loss` turns the per-sample costs into the scalar that is minimised.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.composition import PositionController
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.sim.divergence import DivergenceBounds
from vtolpc.sim.loop import LoopParams, LoopShape, closed_loop
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.tuning.objectives import OBJECTIVES, Costs, soft_peaks
from vtolpc.tuning.parametrisation import ControllerGains
from vtolpc.validation import SpecError, check_choice

__all__ = [
    "TuningProblem",
    "Limits",
    "penalised_loss",
    "penalty",
    "margins_of",
    "PENALISED",
    "PENALTY_WEIGHT",
    "BACKOFF",
]

PENALTY_WEIGHT = 1000.0
"""Weight of a squared relative violation of a limit, against an objective normalised to 1."""

BACKOFF = 0.01
"""The penalty starts at ``(1 - BACKOFF)`` times each limit: a penalty balances the objective's
pull at a small excess over where it starts, so starting it 1 % inside puts that balance inside
the limit itself, and the iterates that end there meet the limit (checked against the limit)."""


class TuningProblem(eqx.Module):
    """A batch of runs of ``controller`` with the gains of ``theta`` (see the module docstring).

    Parameters
    ----------
    controller : PositionController
        The controller to tune (its gains are the starting point, ``gains.encode(controller)``).
    gains : ControllerGains
    plant : Vehicle
    x0, v0, R0, w0 : (B, 3), (B, 3), (B, 3, 3), (B, 3) training initial states.
    timing : Timing
        The runs: horizon, plant step and control mode (digital: the feedback sampled and held,
        as an embedded controller and ``vtolpc verify`` fly it; continuous: at every Runge-Kutta stage).
    """

    controller: PositionController
    gains: ControllerGains
    plant: Vehicle
    x0: Any
    v0: Any
    R0: Any
    w0: Any
    timing: Timing = eqx.field(static=True)

    def costs(self, theta) -> dict:
        """Per-sample :class:`Costs` results (each of shape (B,)) for the gains ``theta``."""
        ctl = self.gains.apply(self.controller, theta)
        timing = self.timing
        recorder = Costs(ctl.target.position, timing.dt, ctl.vehicle.mass * ctl.vehicle.gravity)
        params = LoopParams(ctl, self.plant, timing.dt, DivergenceBounds().as_tuple())
        program = closed_loop(params, recorder, LoopShape.of(timing, Perturbations()))
        body = jax.checkpoint(lambda c, _: (program.body(c)[0], None))

        def one(x, v, R, w):
            state = State(x, v, R, w)
            carry = program.init(state, ctl.initial_state(state))
            carry, _ = jax.lax.scan(body, carry, None, length=program.n_iter)
            return program.finish(carry)

        return jax.vmap(one)(self.x0, self.v0, self.R0, self.w0)


class Limits(eqx.Module):
    """Upper limits over every sample: ``thrust`` (N, the cap of the parametrisation), and of the
    soft peaks ``torque`` (N m) and ``tilt`` (``1 - cos``); ``objective_scale`` normalises the objective."""

    thrust: Any
    torque: Any
    tilt: Any
    objective_scale: Any


def _aggregate(values, cvar: float):
    """The mean (``cvar = 0``) or the mean of the worst ``1 - cvar`` fraction (conditional value at risk)."""
    if cvar <= 0:
        return jnp.mean(values)
    n = values.shape[0]
    worst = max(1, int(np.ceil((1.0 - cvar) * n)))
    return jnp.mean(jnp.sort(values)[n - worst :])


PENALISED = ("torque", "tilt")
"""The limits kept by a penalty. The peak thrust is not among them: it is a cap of the
parametrisation (:mod:`vtolpc.tuning.caps`), met by every iterate on every state."""


def margins_of(costs: dict, limits: Limits) -> dict:
    """Each limit minus the largest peak over the samples of ``costs`` (negative: violated): the
    true peak thrust (N), the soft peaks of the torque (N m) and of ``1 - cos`` of the tilt."""
    peaks = soft_peaks(costs)
    out = {"thrust": limits.thrust - jnp.max(costs["thrust_max"])}
    out.update({name: getattr(limits, name) - jnp.max(peaks[name]) for name in PENALISED})
    return out


def penalty(costs: dict, limits: Limits):
    """:data:`PENALTY_WEIGHT` times the mean over the samples of ``costs`` of the squared relative
    excess of each :data:`PENALISED` soft peak over ``1 - BACKOFF`` times its limit."""
    peaks = soft_peaks(costs)
    total = jnp.zeros(())
    for name in PENALISED:
        limit = getattr(limits, name)
        excess = jax.nn.relu(peaks[name] - (1.0 - BACKOFF) * limit) / jnp.maximum(limit, 1e-3)
        total = total + PENALTY_WEIGHT * jnp.mean(excess**2)
    return total


def penalised_loss(
    costs: dict,
    limits: Limits,
    objective: str,
    cvar: float = 0.0,
    pool_costs: dict | None = None,
    pool_limits: Limits | None = None,
):
    """``(loss, aux)`` of the per-sample ``costs`` (:meth:`TuningProblem.costs`): the aggregated
    objective divided by ``limits.objective_scale``, plus the :func:`penalty` of ``costs`` under
    ``limits`` and, given a pool, of ``pool_costs`` (short runs, for the limits only; see
    :func:`~vtolpc.tuning.optimise.tune`) under ``pool_limits``.

    ``aux`` holds the objective, the penalty and each limit's margin (:func:`margins_of`, the
    smaller of the two sets').
    """
    objective_value = _aggregate(costs[objective], cvar) / limits.objective_scale
    total = penalty(costs, limits)
    margins = margins_of(costs, limits)
    if pool_costs is not None and pool_limits is not None:
        total = total + penalty(pool_costs, pool_limits)
        margins = {
            k: jnp.minimum(v, w) for (k, v), w in zip(margins.items(), margins_of(pool_costs, pool_limits).values())
        }
    return objective_value + total, dict(objective=objective_value, penalty=total, **margins)


def check_objective(objective: str, cvar: float) -> None:
    """``ValueError`` for an unknown objective or a ``cvar`` outside ``[0, 1)``."""
    check_choice("objective", objective, OBJECTIVES)
    if not (isinstance(cvar, (int, float)) and 0.0 <= cvar < 1.0):
        raise SpecError(f"cvar must be a fraction in [0, 1) (0: the mean over the samples), got {cvar!r}.", "cvar")

r"""Replay: a controller evaluated open loop on a logged flight.

At each sample ``k`` of the log the controller is evaluated on the logged state
``(x_k, v_k, R_k, w_k)`` (the log is not changed) and its own state ``z`` is propagated along the
log by the step the firmware takes, explicit Euler over the logged interval:

.. math:: u_k, \tau_k, \dot z_k = \text{controller}(\chi_k, z_k), \qquad
          z_{k+1} = z_k + (t_{k+1} - t_k)\, \dot z_k. \tag{R1}

A controller that tracks a reference carries the time in ``z.goal`` (``t' = 1``), so (R1) advances
it to ``t_k`` exactly; the flowing parts of ``z`` are advanced, a hybrid law's logic jumps first at
each sample, as the digital loop does. The whole replay is one ``lax.scan``: the same log and controller give the same
numbers, bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.control.state import ControllerState
from vtolpc.flightlogs.log import FlightLog
from vtolpc.model.vehicle import State
from vtolpc.sim.simulate import check_controller_state

__all__ = ["ReplayResult", "replay"]


class ReplayResult(NamedTuple):
    """What a controller commands along a log (``N`` samples).

    Attributes
    ----------
    t : (N,) s.
    thrust : (N,) N, along ``-b3``.
    torque : (N, 3) N m, body frame.
    Rr : (N, 3, 3) the controller's desired attitude.
    wr : (N, 3) its desired angular velocity.
    z : ControllerState of (N, ...) arrays, its state at each sample (before the sample's update).
    """

    t: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    Rr: np.ndarray
    wr: np.ndarray
    z: ControllerState


@jax.jit
def _scan(controller, states, steps, z0):
    def body(z, inputs):
        state, h = inputs
        if controller.hybrid:
            z = controller.jump(state, z)
        out = controller(state, z)
        return z.advanced(h, out.z_dot), (out.thrust, out.torque, out.Rr, out.wr, z)

    _, logs = jax.lax.scan(body, z0, (states, steps))
    return logs


def replay(log: FlightLog, controller: AbstractController, z0=None) -> ReplayResult:
    """Eq. (R1) along ``log``.

    Parameters
    ----------
    log : FlightLog
    controller : AbstractController
        Built for the log's vehicle and set point (:func:`vtolpc.flightlogs.controllers.log_controller`).
    z0 : ControllerState, optional
        The controller's state at the first sample (default ``controller.initial_state(first state)``).
    """
    log.require("state", command="replay")
    states = State(*(jnp.asarray(a) for a in (log.x, log.v, log.R, log.w)))
    first = State(*(a[0] for a in states))
    z0 = controller.initial_state(first) if z0 is None else check_controller_state(controller, z0, first)
    steps = jnp.asarray(np.append(np.diff(log.t), 0.0))
    thrust, torque, Rr, wr, z = jax.device_get(_scan(controller, states, steps, z0))
    return ReplayResult(
        np.asarray(log.t),
        np.asarray(thrust),
        np.asarray(torque),
        np.asarray(Rr),
        np.asarray(wr),
        jax.tree_util.tree_map(np.asarray, z),
    )

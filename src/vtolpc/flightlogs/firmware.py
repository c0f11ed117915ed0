r"""The firmware Lee controller replayed against its own commands: what a log does not say, estimated.

A log starts in flight: the firmware's integrals ``i_p``, ``i_R`` already hold what they gathered
since take-off, and the mass the firmware used (its ``ctrlLee.mass`` parameter) is not logged and
is not always the info file's. The firmware logged its thrust ``f`` and its desired attitude,
whose thrust axis ``b_{3d}`` is along ``-A`` of (L1), with ``f = m |A| (b_{3d} \cdot b_3)``; so at
every sample

.. math:: A^0_k + K_I \circ i_{p,0} = -\frac{f_k}{m\, (b_{3d,k} \cdot b_{3,k})}\, b_{3d,k}, \tag{C1}

with ``A^0_k`` the acceleration of (L1) replayed from ``i_p = 0``: three equations a sample, linear
in ``K_I \circ i_{p,0}`` (on the axes with ``K_I > 0``) and ``1/m``, solved by least squares. The
tilt of the logged ``b_{3d}`` separates the mass from the vertical integral, which the thrust alone
cannot (both scale a thrust close to ``m g``). The torque of (L4) is
then offset by ``-K_{IR} \circ i_{R,0}`` at every sample: ``i_{R,0}`` is the mean of the residual
over ``-K_{IR}`` (C2). :func:`calibrate_lee` fits (C1), (C2) and replays again; a report gives the
RMS differences before (the info file's mass, integrals from zero) and after, relative to the
hover thrust ``m g``. These are 1 + 3 + 3 numbers fitted to thousands of samples: what remains is
what the model of the firmware does not explain (the set point's acceleration and jerk estimated
from quantised samples, the 500 Hz loop sampled at 250 Hz, the int16 state).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.control.lee_firmware import CrazyflieLee
from vtolpc.control.state import ControllerState
from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.flightlogs.log import FlightLog
from vtolpc.flightlogs.replay import ReplayResult, replay
from vtolpc.model.vehicle import Vehicle

__all__ = ["Calibration", "LeeReproduction", "calibrate_lee", "reproduction"]


class Calibration(NamedTuple):
    """The estimates of (C1), (C2): ``mass`` (kg), ``i_p0`` (m s), ``i_R0`` (rad s)."""

    mass: float
    i_p0: np.ndarray
    i_R0: np.ndarray


class LeeReproduction(NamedTuple):
    """How well the replayed firmware controller reproduces the logged commands.

    Attributes
    ----------
    thrust_rms, thrust_rms_info : float
        RMS of the thrust difference over the hover thrust ``m g`` (the fitted ``m``; the info
        file's mass for ``_info``), calibrated and not.
    torque_rms, torque_rms_info : (3,)
        RMS of the torque difference (N m), calibrated and not.
    torque_scale : (3,)
        RMS of the logged torque (N m), for scale.
    calibration : Calibration
    info_mass : float
    """

    thrust_rms: float
    thrust_rms_info: float
    torque_rms: np.ndarray
    torque_rms_info: np.ndarray
    torque_scale: np.ndarray
    calibration: Calibration
    info_mass: float


def _with_mass(ctl: CrazyflieLee, mass: float) -> CrazyflieLee:
    veh = ctl.vehicle
    return eqx.tree_at(lambda c: c.vehicle, ctl, Vehicle(mass, np.asarray(veh.inertia), float(veh.gravity)))


def _integrals(controller: CrazyflieLee, i_p, i_R) -> ControllerState:
    """The firmware controller's state with the position and attitude integrals ``i_p``, ``i_R`` at ``t = 0``."""
    z = controller.initial_state()
    return z.replace(
        feedback={"position_integral": jnp.asarray(i_p, float), "attitude_integral": jnp.asarray(i_R, float)}
    )


def calibrate_lee(
    log: FlightLog, controller: CrazyflieLee
) -> tuple[CrazyflieLee, ControllerState, Calibration, ReplayResult]:
    """Fit (C1) and (C2), then replay: ``(controller with the fitted mass, z0, Calibration, result)``."""
    log.require("state", "setpoint", "commands", command="the firmware calibration")
    if log.R_cmd is None or log.thrust is None or log.torque is None:
        raise FlightLogError(f"{log.name}: the firmware calibration needs the logged desired attitude (ctrlLee.rpyd*).")
    m0 = float(controller.vehicle.mass)
    first = replay(log, controller, controller.initial_state())
    b3 = log.R[:, :, 2]
    ki = np.asarray(controller.Kpos_I)
    # (C1): A^0_k + K_I o i_p0 = -(f_k / (m c_k)) b3d_k on every axis, linear in (K_I o i_p0, 1/m)
    b3d = log.R_cmd[:, :, 2]
    g = (log.thrust / np.einsum("ni,ni->n", b3d, b3))[:, None] * b3d
    rd0 = first.Rr[:, :, 2]
    A0 = -(first.thrust / (m0 * np.einsum("ni,ni->n", rd0, b3)))[:, None] * rd0
    axes = np.nonzero(ki > 0)[0]
    n = len(log)
    design = np.zeros((3 * n, 1 + axes.size))
    design[:, 0] = -g.reshape(-1)
    for j, axis in enumerate(axes):
        design[axis::3, 1 + j] = -1.0
    sol = np.linalg.lstsq(design, A0.reshape(-1), rcond=None)[0]
    mass = 1.0 / float(sol[0])
    i_p0 = np.zeros(3)
    i_p0[axes] = sol[1:] / ki[axes]
    ctl = _with_mass(controller, mass)
    second = replay(log, ctl, _integrals(ctl, i_p0, np.zeros(3)))
    kir = np.asarray(controller.KI)
    offset = np.mean(log.torque - second.torque, axis=0)
    i_R0 = np.where(kir > 0, -offset / np.where(kir > 0, kir, 1.0), 0.0)
    z0 = _integrals(ctl, i_p0, i_R0)
    return ctl, z0, Calibration(mass, i_p0, i_R0), replay(log, ctl, z0)


def _rms(a, axis=0):
    return np.sqrt(np.mean(np.square(a), axis=axis))


def reproduction(log: FlightLog, controller: CrazyflieLee) -> tuple[LeeReproduction, ReplayResult]:
    """Replay ``controller`` on ``log`` as given and calibrated; compare both with the logged commands."""
    g = float(controller.vehicle.gravity)
    m0 = float(controller.vehicle.mass)
    raw = replay(log, controller, controller.initial_state())
    _, _, cal, fitted = calibrate_lee(log, controller)
    rep = LeeReproduction(
        thrust_rms=float(_rms(fitted.thrust - log.thrust)) / (cal.mass * g),
        thrust_rms_info=float(_rms(raw.thrust - log.thrust)) / (m0 * g),
        torque_rms=_rms(fitted.torque - log.torque),
        torque_rms_info=_rms(raw.torque - log.torque),
        torque_scale=_rms(log.torque),
        calibration=cal,
        info_mass=m0,
    )
    return rep, fitted

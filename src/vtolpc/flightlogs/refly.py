r"""Re-fly: the logged set-point trajectory flown again in simulation, compared with the real flight.

From the log's first state ``(x_0, v_0, R_0, w_0)`` the closed loop of :func:`vtolpc.simulate`
flies the set point of the log (:func:`~vtolpc.flightlogs.setpoints.setpoint_reference`) with a
model of the vehicle (:func:`vtolpc.model.presets.crazyflie_vehicle`, its rotors
:func:`~vtolpc.model.presets.crazyflie_mixer`), the controller digital at the firmware's rate
(500 Hz, plant step 1 ms). The simulated position is compared, at the logged times, with the
motion-capture position where the log has one, else with the on-board estimate:

.. math:: e_{\mathrm{RMS}} = \Big(\frac1N \sum_k |x_{\mathrm{sim}}(t_k) - x_k|^2\Big)^{1/2}, \qquad
          e_{\max} = \max_k |x_{\mathrm{sim}}(t_k) - x_k|. \tag{RF1}
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.flightlogs.log import FlightLog
from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.sim.simulate import simulate
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.sim.trajectory import Trajectory

__all__ = ["ReflyResult", "refly", "FIRMWARE_RATE", "PLANT_STEP"]

FIRMWARE_RATE = 500.0  # Hz: the Crazyflie's attitude and position loop (ATTITUDE_RATE)
PLANT_STEP = 1e-3  # s


class ReflyResult(NamedTuple):
    """A re-flown log.

    Attributes
    ----------
    trajectory : Trajectory
        The simulated flight.
    t : (N,) the logged times (s) within the simulated span.
    x_sim, x_real : (N, 3)
        The simulated position at those times and the real one (m).
    real_source : str
        ``"motion capture"`` or ``"on-board estimate"``.
    rms, max : float
        Eq. (RF1) (m).
    """

    trajectory: Trajectory
    t: np.ndarray
    x_sim: np.ndarray
    x_real: np.ndarray
    real_source: str
    rms: float
    max: float


def refly(
    log: FlightLog,
    controller: AbstractController,
    plant: Vehicle,
    actuator: QuadrotorMixer | None,
    *,
    z0=None,
    t_final: float | None = None,
    engine: str = "auto",
) -> ReflyResult:
    """Fly ``controller`` (tracking the log's set point) from the log's first state; eq. (RF1).

    Parameters
    ----------
    log : FlightLog
    controller : AbstractController
        Built on the log's set-point reference.
    plant : Vehicle
        The simulated vehicle (its real mass).
    actuator : QuadrotorMixer or None
        Rotor limits and lag.
    z0 : ControllerState, optional
        The controller's initial state (the firmware's integrals at the first sample, if known).
    t_final : float, optional
        Duration (s): the log's, rounded down to the control period, by default.
    engine : str
        As :func:`vtolpc.simulate`.
    """
    log.require("state", "setpoint", command="refly")
    period = 1.0 / FIRMWARE_RATE
    horizon = log.duration if t_final is None else min(float(t_final), log.duration)
    horizon = np.floor(horizon / period + 1e-9) * period
    if horizon < period:
        raise ValueError(f"refly needs at least one control period ({period:g} s) of log, got {horizon:g} s.")
    initial = State(log.x[0], log.v[0], log.R[0], log.w[0])
    timing = Timing(float(horizon), PLANT_STEP, "digital", FIRMWARE_RATE)
    traj = simulate(controller, initial, timing, Perturbations(actuator=actuator), plant=plant, z0=z0, engine=engine)
    keep = log.t <= traj.t[-1] + 1e-12
    t = log.t[keep]
    x_sim = np.stack([np.interp(t, traj.t, traj.x[:, i]) for i in range(3)], axis=-1)
    if log.mocap_x is not None and np.all(np.isfinite(log.mocap_x[keep])):
        real, source = log.mocap_x[keep], "motion capture"
    else:
        real, source = log.x[keep], "on-board estimate"
    err = np.linalg.norm(x_sim - real, axis=-1)
    return ReflyResult(traj, t, x_sim, real, source, float(np.sqrt(np.mean(err**2))), float(np.max(err)))

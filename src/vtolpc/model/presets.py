r"""Vehicle presets: the Crazyflie 2.1 nano quadrotor.

Parameters and where they come from:

* **inertia** ``J = diag(16.571710, 16.655602, 29.261652) 1e-6 kg m^2``: J. Förster, "System
  identification of the Crazyflie 2.0 nano quadrocopter", BSc thesis, ETH Zurich (IDSC), 2015,
  the values the Crazyflie firmware's Lee controller uses (``controller_lee.c``).
* **thrust and torque coefficients** ``C_T = 3.1582e-10 N/rpm^2``, ``C_D = 7.9379e-12 N m/rpm^2``,
  **arm length** (motor to centre) ``L = 39.73 mm`` and **maximum rotor speed** 21702 rpm:
  C. Luis and J. Le Ny, "Design of a trajectory tracking controller for a nanoquadcopter",
  arXiv:1608.05786, 2016 (from Förster's identification). So each rotor gives at most
  ``C_T 21702^2 = 0.1487 N`` (0.595 N in all, 1.8 times the weight of a 34 g vehicle) and a
  reaction torque ``C_D / C_T = 25.13 mm`` times its thrust.
* **mass** 34 g by default (a Crazyflie 2.1 with motion-capture markers and a deck; 27 g bare);
  a flight's info file gives its own.
* **rotor lag**: a first-order time constant of 30 ms. This one is *assumed*, not identified: the
  sources above give the motors' static maps, and this value is only the order of magnitude of
  small brushed motors (change it with ``rotor_time_constant``).

The mixer is vtolpc's ``+`` quadrotor mixer (:class:`~vtolpc.QuadrotorMixer`; thrust per unit
reaction torque ``c = C_T / C_D``). The Crazyflie flies as an ``X``: each motor acts on roll and on
pitch with the lever ``L / sqrt(2)``. A ``+`` mixer with ``d = sqrt(2) L`` gives the same largest
torque about one axis at a given thrust (two motors up by ``delta``, two down: ``2 sqrt(2) L delta``
against ``2 d delta``); the polytope of combined roll and pitch differs (a square turned by 45 deg).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.model.vehicle import Vehicle

__all__ = ["CrazyflieParameters", "CRAZYFLIE_21", "crazyflie_vehicle", "crazyflie_mixer", "crazyflie_hover_thrust"]


class CrazyflieParameters(NamedTuple):
    """The Crazyflie 2.1 parameters of this module's docstring, with their sources there."""

    mass: float = 0.034  # kg
    inertia: tuple = (16.571710e-6, 16.655602e-6, 29.261652e-6)  # kg m^2
    thrust_coefficient: float = 3.1582e-10  # N/rpm^2
    torque_coefficient: float = 7.9379e-12  # N m/rpm^2
    arm_length: float = 0.03973  # m, motor to centre
    max_rotor_speed: float = 21702.0  # rpm
    rotor_time_constant: float = 0.03  # s, assumed (see the module docstring)

    @property
    def max_rotor_thrust(self) -> float:
        """``C_T w_max^2`` (N)."""
        return self.thrust_coefficient * self.max_rotor_speed**2


CRAZYFLIE_21 = CrazyflieParameters()


def crazyflie_vehicle(mass: float | None = None, gravity: float = 9.81) -> Vehicle:
    """The Crazyflie 2.1 rigid body: ``mass`` (kg; default 0.034) and Förster's inertia."""
    return Vehicle(CRAZYFLIE_21.mass if mass is None else mass, np.asarray(CRAZYFLIE_21.inertia), gravity)


def crazyflie_mixer(rotor_time_constant: float | None = CRAZYFLIE_21.rotor_time_constant) -> QuadrotorMixer:
    """The Crazyflie's rotors as a :class:`QuadrotorMixer`: ``c = C_T / C_D``, ``d = sqrt(2) L``,
    each rotor's thrust in ``[0, C_T w_max^2]`` and a first-order lag (``None``: none)."""
    p = CRAZYFLIE_21
    c = p.thrust_coefficient / p.torque_coefficient
    return QuadrotorMixer(
        c=c,
        d=math.sqrt(2.0) * p.arm_length,
        rotor_min=0.0,
        rotor_max=p.max_rotor_thrust / c,
        time_constant=rotor_time_constant,
    )


def crazyflie_hover_thrust(mass: float | None = None, gravity: float = 9.81) -> float:
    """``m g`` (N) of the preset (or of ``mass``)."""
    return (CRAZYFLIE_21.mass if mass is None else mass) * gravity

r"""Trajectory tracking through the eq. (6) composition (the paper's Remark V.5).

A saturated position law of the paper's Sec. VI has the form ``Td = -m_hat g e3 - m_hat sigma(.)``
of the position error (eqs. 9-11). Fed the tracking error ``xt = x - x*(t)``, ``vt = v - x*'(t)``
and the reference acceleration as feedforward,

.. math::
    T_d = \hat m(\ddot x^*(t) - g e_3) - \hat m\,\sigma\big(K_1 \tilde v
          + \lambda\,\sigma((K_2 \tilde x + K_3 \tilde v)/\lambda)\big) \tag{T1}

for eq. (9) (and likewise for eqs. 10 and 11, whose integral state then integrates ``xt``), the
exact model ``v' = g e3 + Td / m`` gives the error system ``vt' = -sigma(.)``: the set-point law's
own point-mass closed loop, globally asymptotically stable. (T1) is therefore of class PMPC for the
error system (Def. 4.1) when its thrust always points up, ``sup_t e3 . x*''(t) + M3 < g`` (T2),
and, for robustness to a mass error, when the reference's acceleration leaves the outer saturation
a margin, ``|x*''_i(t)| < M_i`` (eq. A2 of :mod:`vtolpc.control.pmpc.tracking_authority`, the check
:class:`TrackingController` makes before flying).

Time is part of the controller's state: ``z = (PMPC state, extraction state, t)`` with ``t' = 1``.
The flow along which :func:`~vtolpc.reference_jet` differentiates then carries the explicit time
dependence of ``x*(t)`` and ``psi*(t)``, so ``wr`` and ``wr'`` are exact with no derivative code:
the reference's own derivatives (up to snap, inside ``wr'``) are nested forward-mode AD too.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.attitude.paper import AbstractAC
from vtolpc.control.composition import AbstractController, ControlOutput, compose, nominal_vehicle_and_target
from vtolpc.control.extraction.paper import AbstractExtraction
from vtolpc.control.pmpc.paper import AbstractPMPC
from vtolpc.control.pmpc.tracking_authority import check_tracking_authority, required_acceleration
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import AbstractReference, require_continuity, time_derivatives

__all__ = [
    "TrackingController",
    "InstantTarget",
    "check_modules",
    "clock_reference_description",
    "heading_attitude",
    "reference_initial_state",
    "reference_samples",
    "start_target",
    "tracking_thrust",
]

_AUTHORITY_SAMPLES = 2001


class InstantTarget(NamedTuple):
    """The set point of one instant of a reference, ``(x*(t), R*(psi*(t)))``, in the shape of a
    :class:`~vtolpc.Target` (which extraction maps read), built inside the traced loop.

    Attributes
    ----------
    position : (3,) ``x*(t)`` (m).
    attitude : (3, 3) ``Rz(psi*(t))``: ``b1 = (cos psi, sin psi, 0)``.
    """

    position: jnp.ndarray
    attitude: jnp.ndarray


def heading_attitude(psi):
    """``Rz(psi)``, the hover attitude of heading ``psi`` (rad): columns ``(c, s, 0), (-s, c, 0), e3``."""
    c, s = jnp.cos(psi), jnp.sin(psi)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, o]), jnp.stack([s, c, o]), jnp.stack([o, o, i])])


def start_target(reference: AbstractReference) -> Target:
    """The set point of the reference's start, ``(x*(0), Rz(psi*(0)))`` (``meta['target']`` of a run)."""
    start = reference.jet(0.0, order=0)
    return Target(np.asarray(start.position[0]), np.asarray(heading_attitude(start.heading[0])))


def clock_reference_description(reference: AbstractReference, target: Target) -> dict:
    """What ``meta['reference']`` records of a controller that tracks ``reference`` with its clock
    ``t`` as the last entry of ``z``: the reference's class, span and start, and ``timing_states``
    (how many trailing entries of ``z`` are timing, not integral states: 1)."""
    lo, hi = reference.span()
    return {
        "type": type(reference).__name__,
        "span": [float(lo), float(hi)],
        "start": np.asarray(target.position).tolist(),
        "timing_states": 1,
    }


def reference_samples(reference: AbstractReference, t) -> dict:
    """``x_ref`` (N, 3) and ``psi_ref`` (N,) at the times ``t`` (s), for a trajectory's diagnostics."""
    ts = jnp.asarray(t, dtype=float)
    return {
        "x_ref": np.asarray(jax.vmap(reference.position)(ts)),
        "psi_ref": np.asarray(jax.vmap(reference.heading)(ts)),
    }


def tracking_thrust(pmpc: AbstractPMPC, xt, vt, z, acceleration, vehicle: Vehicle):
    """Eq. (T1): the set-point law on the tracking error plus the feedforward ``m_hat x*''``.

    Parameters
    ----------
    pmpc : AbstractPMPC
        A law ``Td = -m_hat g e3 - m_hat sigma(.)`` (eqs. 9-11).
    xt, vt : (3,)
        ``x - x*(t)`` and ``v - x*'(t)``.
    z : (p,) the law's integral state.
    acceleration : (3,) ``x*''(t)``.
    vehicle : Vehicle
        The nominal vehicle.
    """
    return pmpc.thrust(xt, vt, z, vehicle) + vehicle.mass * acceleration


def check_modules(owner: str, pmpc, extraction, attitude, reference: tuple[str, object]) -> None:
    """``TypeError`` naming the field unless the three modules and the reference (``(field name,
    value)``) are of their interface classes."""
    for name, obj, cls in (
        ("pmpc", pmpc, AbstractPMPC),
        ("extraction", extraction, AbstractExtraction),
        ("attitude", attitude, AbstractAC),
        (*reference, AbstractReference),
    ):
        if not isinstance(obj, cls):
            raise TypeError(f"{owner} {name} must be an {cls.__name__}, got {type(obj).__name__}.")


def _vertical_margin(pmpc, reference: AbstractReference, vehicle: Vehicle, ts) -> None:
    """Eq. (T2): ``e3 . x*'' + M3 < g`` on ``ts``, or a ``ValueError`` naming the worst time."""
    a3 = required_acceleration(reference, ts, float(vehicle.gravity)).acceleration[:, 2]
    m3 = float(np.asarray(pmpc.saturation.bound)[2])
    k = int(np.argmax(a3))
    if not a3[k] + m3 < float(vehicle.gravity):
        raise ValueError(
            f"TrackingController: at t = {ts[k]:.6g} s the reference accelerates down at e3 . x*'' = {a3[k]:.4g} "
            f"m/s^2, so with M3 = {m3:g} the thrust could point down (need e3 . x*'' + M3 < g = "
            f"{float(vehicle.gravity):g}); slow the descent or lower M3."
        )


class TrackingController(AbstractController):
    """The eq. (6) composition tracking a reference ``(x*(t), psi*(t))``, with the law (T1).

    Parameters
    ----------
    pmpc : AbstractPMPC
        A saturated law of the form ``-m_hat g e3 - m_hat sigma(.)`` (eqs. 9-11), applied to the
        tracking error with the feedforward ``m_hat x*''``.
    extraction : AbstractExtraction
        Extraction map; it sees the instant's set point :class:`InstantTarget`, so
        :class:`~vtolpc.FixedHeadingExtraction` takes ``b1 ∝ (cos psi*, sin psi*, 0)`` at hover.
    attitude : AbstractAC
    reference : AbstractReference
    vehicle : Vehicle
        The nominal vehicle (default the paper's).
    check_authority : bool
        Check (T2) and eq. (A2) (:func:`~vtolpc.check_tracking_authority`, ``mass_ratio = 1``) on
        the reference's span before flying (default True).
    check_smoothness : bool
        Refuse a reference with fewer than four continuous derivatives (its ``continuity``;
        :func:`~vtolpc.references.base.require_continuity`), default True.

    Notes
    -----
    ``z = (PMPC state, extraction state, t)``: :attr:`integral_dim` is ``p + q + 1`` and the
    initial ``t`` is 0. ``target`` is the reference at ``t = 0`` (what ``meta['target']`` records).
    """

    pmpc: AbstractPMPC
    extraction: AbstractExtraction
    attitude: AbstractAC
    reference: AbstractReference
    vehicle: Vehicle
    target: Target

    @property
    def follows_reference(self) -> bool:
        """True: errors are measured against the reference ``x*(t)``."""
        return True

    def __init__(
        self, pmpc, extraction, attitude, reference, vehicle=None, check_authority=True, check_smoothness=True
    ):
        check_modules("TrackingController", pmpc, extraction, attitude, ("reference", reference))
        require_continuity("TrackingController", reference, allow=not check_smoothness)
        target = start_target(reference)
        vehicle, target = nominal_vehicle_and_target("TrackingController", vehicle, target)
        pmpc.check_vehicle(vehicle)
        if check_authority:
            lo, hi = reference.span()
            ts = np.linspace(lo, hi, _AUTHORITY_SAMPLES if hi > lo else 1)
            check_tracking_authority(pmpc, reference, vehicle, ts)
            _vertical_margin(pmpc, reference, vehicle, ts)
        self.pmpc = pmpc
        self.extraction = extraction
        self.attitude = attitude
        self.reference = reference
        self.vehicle = vehicle
        self.target = target

    @property
    def integral_dim(self) -> int:
        """``p + q + 1``: the PMPC's state, the extraction map's state, then the time ``t``."""
        return self.pmpc.integral_dim + self.extraction.state_dim + 1

    def initial_integral_state(self):
        return self._initial_state(None)

    def initial_integral_state_at(self, state: State):
        return self._initial_state(state.R)

    def _initial_state(self, R):
        parts = [self.pmpc.initial_integral_state()]
        if self.extraction.state_dim:
            parts.append(self.extraction.initial_state(self.target, R))
        return jnp.concatenate([*parts, jnp.zeros((1,))])

    def instant(self, t):
        """``(x*, x*', x*'')`` and the :class:`InstantTarget` at time ``t``, by AD."""
        x, v, a = time_derivatives(self.reference.position, t, 2)
        return (x, v, a), InstantTarget(x, heading_attitude(self.reference.heading(t)))

    def __call__(self, state: State, z) -> ControlOutput:
        veh, ex, p = self.vehicle, self.extraction, self.pmpc.integral_dim
        stateful = ex.state_dim > 0

        def reference(xx, vv, zz):
            (xr, vr, ar), tgt = self.instant(zz[-1])
            Td = tracking_thrust(self.pmpc, xx - xr, vv - vr, zz[:p], ar, veh)
            h = zz[p:-1]
            return Td, (ex.reference_attitude(Td, xx, tgt, h) if stateful else ex.reference_attitude(Td, xx, tgt))

        def rate(xx, vv, zz, RR):
            (xr, vr, _), tgt = self.instant(zz[-1])
            parts = [self.pmpc.integral_rate(xx - xr, vv - vr, zz[:p], veh)]
            if stateful:
                parts.append(ex.state_rate(zz[p:-1], RR, tgt))
            return jnp.concatenate([*parts, jnp.ones((1,), zz.dtype)])

        return compose(reference, rate, True, state, z, self.attitude, veh)

    def reference_point(self, t, z):
        """``x*(t)``: the reference's position at time ``t`` (s)."""
        return self.reference.position(t)

    def describe_reference(self) -> dict:
        """:func:`clock_reference_description`: the reference's class, span, start and ``timing_states``."""
        return clock_reference_description(self.reference, self.target)

    def reference_samples(self, t, z=None) -> dict:
        """``x_ref`` (N, 3) and ``psi_ref`` (N,) at the times ``t`` (s), for a trajectory's diagnostics."""
        return reference_samples(self.reference, t)


def reference_initial_state(controller: TrackingController) -> State:
    """The state on the reference at ``t = 0``: ``x*(0)``, ``x*'(0)``, ``R = Rr`` and ``w = wr``.

    There the tracking error and the attitude error of eq. (8) are zero. ``Rr`` is a function of
    ``(x, v, z)`` only; ``wr`` depends on the attitude only through ``v' = g e3 - (u/m) R e3``,
    which at ``R = Rr`` is ``x*''`` (so a second evaluation at ``Rr`` gives it exactly).
    """
    if not isinstance(controller, TrackingController):
        raise TypeError(f"reference_initial_state needs a TrackingController, got {type(controller).__name__}.")
    return State(*(np.asarray(a) for a in _on_reference(controller)))


@eqx.filter_jit
def _on_reference(controller: TrackingController):
    """``(x*(0), x*'(0), Rr, wr)`` of :func:`reference_initial_state`, compiled: evaluated op by op,
    the two nested-jet evaluations of the composition compiled some 140 one-operation programs
    and took 5-6 s (every tracking scenario is built so)."""
    (x0, v0, _), _ = controller.instant(jnp.zeros(()))
    z0 = controller.initial_integral_state()
    upright = controller(State(x0, v0, jnp.eye(3), jnp.zeros(3)), z0)
    on_ref = controller(State(x0, v0, upright.Rr, jnp.zeros(3)), z0)
    return x0, v0, upright.Rr, on_ref.wr

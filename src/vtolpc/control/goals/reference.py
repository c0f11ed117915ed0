r"""Tracking a reference ``(x*(t), psi*(t))`` in time (the paper's Remark V.5, law T1).

A saturated position law of the paper's Sec. VI has the form ``Td = -m_hat g e3 - m_hat sigma(.)``
of the position error (eqs. 9-11). Fed the tracking error ``xt = x - x*(t)``, ``vt = v - x*'(t)``
and the reference acceleration as feed-forward,

.. math::
    T_d = \hat m(\ddot x^*(t) - g e_3) - \hat m\,\sigma\big(K_1 \tilde v
          + \lambda\,\sigma((K_2 \tilde x + K_3 \tilde v)/\lambda)\big) \tag{T1}

for eq. (9) (and likewise for eqs. 10 and 11, whose integral state then integrates ``xt``), the
exact model ``v' = g e3 + Td / m`` gives the error system ``vt' = -sigma(.)``: the set-point law's
own point-mass closed loop, globally asymptotically stable. (T1) is therefore of class PMPC for the
error system (Def. 4.1) when its thrust always points up, ``sup_t e3 . x*''(t) + M3 < g`` (T2),
and, for robustness to a mass error, when the reference's acceleration leaves the outer saturation
a margin, ``|x*''_i(t)| < M_i`` (eq. A2 of :mod:`vtolpc.control.pmpc.tracking_authority`), the
checks :meth:`TrackReference.check_composition` makes before a composition flies it.

Time is the goal's state, ``z.goal = {"clock": t}`` with ``t' = 1``. The flow along which
:func:`~vtolpc.reference_jet` differentiates then carries the explicit time dependence of ``x*(t)``
and ``psi*(t)``, so ``wr`` and ``wr'`` are exact with no derivative code: the reference's own
derivatives (up to snap, inside ``wr'``) are nested forward-mode AD too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from vtolpc.control.goals.base import AbstractGoal, GoalInstant, InstantTarget
from vtolpc.control.pmpc.tracking_authority import check_tracking_authority, required_acceleration
from vtolpc.geometry.rotations import heading_rotation
from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import Vehicle
from vtolpc.references.base import AbstractReference, require_continuity, time_derivatives

if TYPE_CHECKING:
    from vtolpc.control.pmpc.base import AbstractPMPC

__all__ = ["TrackReference", "reference_samples", "start_target"]

_AUTHORITY_SAMPLES = 2001


def start_target(reference: AbstractReference) -> Target:
    """The set point of the reference's start, ``(x*(0), Rz(psi*(0)))``."""
    start = reference.jet(0.0, order=0)
    return Target(np.asarray(start.position[0]), np.asarray(heading_rotation(start.heading[0])))


def reference_samples(reference: AbstractReference, t: Float[ArrayLike, " N"]) -> dict:
    """``x_ref`` (N, 3) and ``psi_ref`` (N,) at the times ``t`` (s), for a trajectory's diagnostics."""
    ts = jnp.asarray(t, dtype=float)
    return {
        "x_ref": np.asarray(jax.vmap(reference.position)(ts)),
        "psi_ref": np.asarray(jax.vmap(reference.heading)(ts)),
    }


def _vertical_margin(
    owner: str, pmpc: AbstractPMPC, reference: AbstractReference, vehicle: Vehicle, ts: Float[np.ndarray, " N"]
) -> None:
    """Eq. (T2): ``e3 . x*'' + M3 < g`` on ``ts``, or a ``ValueError`` naming the worst time."""
    a3 = required_acceleration(reference, ts, float(vehicle.gravity)).acceleration[:, 2]
    m3 = float(np.asarray(pmpc.saturation.bound)[2])
    k = int(np.argmax(a3))
    if not a3[k] + m3 < float(vehicle.gravity):
        raise ValueError(
            f"{owner}: at t = {ts[k]:.6g} s the reference accelerates down at e3 . x*'' = {a3[k]:.4g} "
            f"m/s^2, so with M3 = {m3:g} the thrust could point down (need e3 . x*'' + M3 < g = "
            f"{float(vehicle.gravity):g}); slow the descent or lower M3."
        )


class TrackReference(AbstractGoal):
    """Track ``(x*(t), psi*(t))`` in time: the point ``x*(t)``, its velocity and acceleration by AD,
    the heading ``psi*(t)`` as ``R* = Rz(psi*)``; the goal's state is the clock ``t``.

    Parameters
    ----------
    reference : AbstractReference
    check_authority : bool
        A composition checks (T2) and eq. (A2) (:func:`~vtolpc.check_tracking_authority`,
        ``mass_ratio = 1``) on the reference's span before flying it (default True).
    check_smoothness : bool
        Refuse a reference with fewer than four continuous derivatives (its ``continuity``;
        :func:`~vtolpc.references.base.require_continuity`), default True: the eq. (6) feed-forward
        uses its jerk and snap.

    Notes
    -----
    ``z.goal = {"clock": t}``, ``t(0) = 0``; ``target`` is the reference at ``t = 0``.
    """

    reference: AbstractReference
    start: Target
    check_authority: bool = eqx.field(static=True)
    check_smoothness: bool = eqx.field(static=True)

    def __init__(self, reference: AbstractReference, *, check_authority: bool = True, check_smoothness: bool = True):
        if not isinstance(reference, AbstractReference):
            raise TypeError(f"TrackReference reference must be an AbstractReference, got {type(reference).__name__}.")
        require_continuity("TrackReference", reference, allow=not check_smoothness)
        self.reference = reference
        self.start = start_target(reference)
        self.check_authority = bool(check_authority)
        self.check_smoothness = bool(check_smoothness)

    @property
    def target(self) -> Target:
        return self.start

    @property
    def moving(self) -> bool:
        return True

    def initial_state(self, x: Vector3 | None = None) -> dict:
        return {"clock": jnp.zeros(())}

    def instant(self, x: Vector3, state: dict) -> GoalInstant:
        t = state["clock"]
        xr, vr, ar = time_derivatives(self.reference.position, t, 2)
        target = InstantTarget(xr, heading_rotation(self.reference.heading(t)))
        return GoalInstant(xr, vr, ar, target, {"clock": jnp.ones((), jnp.result_type(t))})

    def point(self, t: ScalarLike, state: dict) -> Vector3:
        """``x*(t)``: the reference's position at time ``t`` (s)."""
        return self.reference.position(t)

    def samples(self, t: Float[ArrayLike, " N"], states: dict) -> dict:
        return reference_samples(self.reference, t)

    def describe(self) -> dict:
        """The reference's class, span and start."""
        lo, hi = self.reference.span()
        return {
            "type": type(self.reference).__name__,
            "span": [float(lo), float(hi)],
            "start": np.asarray(self.start.position).tolist(),
        }

    def without_authority_check(self) -> TrackReference:
        return TrackReference(self.reference, check_authority=False, check_smoothness=self.check_smoothness)

    def check_composition(self, owner: str, pmpc: AbstractPMPC, vehicle: Vehicle) -> None:
        """(T2) and eq. (A2) on the reference's span, when ``check_authority``."""
        if not self.check_authority:
            return
        lo, hi = self.reference.span()
        ts = np.linspace(lo, hi, _AUTHORITY_SAMPLES if hi > lo else 1)
        check_tracking_authority(pmpc, self.reference, vehicle, ts)
        _vertical_margin(owner, pmpc, self.reference, vehicle, ts)

r"""Smooth surrogates of closed-loop performance, accumulated inside the loop by an observer.

A settling time is a step function of the gains (the last instant outside a band), so its gradient
is zero almost everywhere. The tuner minimises smooth integrals of the position error
``e_k = |x_k - x*|`` over the samples ``t_k = k dt`` of a run instead (a Riemann sum of each):

``settle`` (ITAE)
    ``int_0^T t |e| dt``: the time weight makes a late error cost more than an early one, so its
    minimiser settles early; the classical integral-of-time-weighted-absolute-error criterion
    (Graham & Lathrop, 1953). ``|e|`` is smoothed as ``sqrt(|e|^2 + eps^2) - eps``, ``eps = 1 mm``.
``ise``
    ``int_0^T |e|^2 dt``, the integral of the squared error.
``effort``
    ``int_0^T (u - m g)^2 + |tau|^2 dt``: the control effort about hover (N^2 s and N^2 m^2 s).

The constrained quantities are *soft peaks*, ``(1/beta) log sum_k exp(beta q_k)``, which bound the
peak ``max_k q_k`` from above by at most ``log(N)/beta``: of the thrust ``u`` (N), the torque
``|tau|`` (N m) and the tilt ``1 - e3 . R e3`` (the peak tilt is its ``arccos(1 - .)``). Being upper
bounds, a gain that meets a limit on the soft peak meets it on the true peak. The true peak thrust
``thrust_max`` is kept too: it sets the default peak-thrust cap (:mod:`vtolpc.tuning.caps`),
which bounds the thrust by construction, not by a penalty.

:class:`Costs` is an observer of :func:`vtolpc.sim.loop.closed_loop` (the interface of
:mod:`vtolpc.sim.observers`): the integrals and soft peaks are running sums in the carry, so a batch
keeps a few numbers per run and the reverse pass stores no trajectory beyond what
:func:`jax.checkpoint` needs.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp

__all__ = ["OBJECTIVES", "CONSTRAINTS", "Costs", "soft_peaks", "tilt_from_soft"]

OBJECTIVES = {
    "settle": "time-weighted absolute position error, int t |x - x*| dt (ITAE): a smooth surrogate of settling time",
    "ise": "integral of the squared position error, int |x - x*|^2 dt",
    "effort": "control effort about hover, int (u - m g)^2 + |tau|^2 dt",
}
"""Objective name -> what it integrates."""

CONSTRAINTS = {
    "thrust": "peak thrust u (N)",
    "torque": "peak torque |tau| (N m)",
    "tilt": "peak tilt of the thrust axis from vertical (deg)",
}
"""Constraint name -> the peak it bounds."""

_EPS = 1e-3  # m, smoothing of |e| at 0
BETA = {"thrust": 10.0, "torque": 1.0, "tilt": 200.0}
"""``beta`` of each soft peak (per N, per N m, per unit of ``1 - cos tilt``)."""


class Costs(eqx.Module):
    """Observer accumulating the objectives of :data:`OBJECTIVES` and the soft peaks of
    :data:`CONSTRAINTS` over one run.

    Parameters
    ----------
    target : (3,) ``x*``.
    dt : the sample spacing (s).
    hover : ``m g`` of the nominal vehicle (N).
    """

    target: Any
    dt: Any
    hover: Any

    def start(self, dtype):
        z = jnp.zeros((), dtype)
        ninf = jnp.full((), -jnp.inf, dtype)
        return dict(settle=z, ise=z, effort=z, thrust=ninf, torque=ninf, tilt=ninf, thrust_max=ninf)

    def sample(self, acc, k, active, record):
        x, R, out = record["x"], record["R"], record["out"]
        thrust = record.get("u", out.thrust)
        tau = record.get("tau", out.torque)
        e2 = jnp.sum((x - self.target) ** 2)
        e = jnp.sqrt(e2 + _EPS**2) - _EPS
        t = k.astype(x.dtype) * self.dt
        tau2 = jnp.sum(tau**2)
        tau_norm = jnp.sqrt(tau2 + _EPS**2)
        return dict(
            settle=acc["settle"] + t * e * self.dt,
            ise=acc["ise"] + e2 * self.dt,
            effort=acc["effort"] + ((thrust - self.hover) ** 2 + tau2) * self.dt,
            thrust=jnp.logaddexp(acc["thrust"], BETA["thrust"] * thrust),
            torque=jnp.logaddexp(acc["torque"], BETA["torque"] * tau_norm),
            tilt=jnp.logaddexp(acc["tilt"], BETA["tilt"] * (1.0 - R[2, 2])),
            thrust_max=jnp.maximum(acc["thrust_max"], thrust),
        ), ()

    def finish(self, acc, k, active, record, carry):
        acc, _ = self.sample(acc, k, active, record)
        return dict(acc, bad_step=carry.bad_step)


def soft_peaks(acc) -> dict:
    """The soft peaks of a :class:`Costs` result in their units: thrust (N), torque (N m) and
    ``1 - cos`` of the tilt (convert with :func:`tilt_from_soft`)."""
    return {name: acc[name] * (1.0 / BETA[name]) for name in CONSTRAINTS}


def tilt_from_soft(one_minus_cos):
    """Tilt in degrees from ``1 - cos(tilt)`` (clipped to ``[0, 2]``)."""
    return jnp.degrees(jnp.arccos(jnp.clip(1.0 - one_minus_cos, -1.0, 1.0)))

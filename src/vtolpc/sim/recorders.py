r"""Recorders of a closed-loop run (:func:`vtolpc.sim.loop.closed_loop`): what a run keeps.

:class:`Log` keeps every plant-step sample (for :func:`vtolpc.simulate`); :class:`Summaries`
keeps a handful of running reductions (for :func:`vtolpc.sim.batch.batch_summaries`). Both are
pytrees (their parameters are the native engine's run-time parameters).

The summaries are taken over the ``N = n_steps + 1`` samples ``t_k = k dt`` that
:func:`vtolpc.simulate` logs (the last one with the controller re-evaluated at the final state),
the healthy ones only (the divergence rule of :mod:`vtolpc.sim.divergence`):

``last_out_x``
    Largest ``k`` with ``|x_k - x*| >= eps_x`` (``-1`` if none): the settling time is ``t_{k+1}``.
``last_violation``
    Largest ``k`` with ``|x_k - x*| >= eps_x`` or ``angle(R*^T R_k) >= eps_R`` (``-1`` if none).
``min_b3z``
    ``min_k e3 . R_k e3`` (the peak tilt is its arccos).
``max_thrust, min_thrust, max_torque, max_z``
    Extremes of the applied ``u``, ``|tau|`` and of ``e3 . x`` (e3 points down: the largest fall).
``bad_step``
    First ``k`` whose state is not finite or leaves the :class:`DivergenceBounds` (``-1`` if
    never); the sample is frozen from there and its reductions stop.
``final_error, final_cos``
    ``|x_N - x*|`` and ``(tr(R*^T R_N) - 1) / 2`` at the end (or at the frozen state); with the
    tilt criterion the cosine is ``(R* e3) . (R_N e3)`` (and so for ``last_violation``).
``switches`` (hybrid controllers only, :attr:`Summaries.switches`)
    The number of jumps of the logic state: ``z.jumps`` at the end.
``estimate_error, estimate_cos`` (runs with an estimator only)
    ``|xh_N - x_N|`` and ``(tr(Rh_N^T R_N) - 1) / 2`` at the end: how far the estimate the
    controller flies on is from the truth (:mod:`vtolpc.estimation`).

A controller that follows a moving reference (``follows_reference``, e.g. the tracking
composition) is judged against it: ``x*`` is its :meth:`reference_point` at ``t_k = k dt`` (and
its internal state), and the attitude error is that of eq. (8), ``Rt = Rr^T R`` (``Rr`` the
controller's reference attitude; the criterion's ``W`` is then ``I``, or ``e3 e3^T`` for the
tilt), which along the reference is the attitude the reference's acceleration and heading
require, so both errors vanish exactly when the vehicle flies the reference.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, DTypeLike, Float, Int

from vtolpc.geometry.types import Matrix3, Scalar
from vtolpc.sim.spec import SpecError

if TYPE_CHECKING:
    from vtolpc.sim.loop import Carry

__all__ = ["Log", "Summaries", "Tolerance", "SUMMARY_FIELDS", "ATTITUDE_CRITERIA"]

ATTITUDE_CRITERIA = ("full", "tilt")


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """When a run counts as converged: position within ``eps_x`` (m) and attitude within
    ``eps_R_deg`` (degrees) of the goal, the attitude measured as ``"full"`` (the geodesic angle
    of ``R*^T R``) or ``"tilt"`` (the angle between the thrust axes ``R e3`` and ``R* e3``, any
    heading: for laws that do not enforce ``R*``'s yaw, such as heading hold).

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    eps_x: float = 0.05
    eps_R_deg: float = 2.0
    attitude: str = "full"

    def __post_init__(self) -> None:
        for name in ("eps_x", "eps_R_deg"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise SpecError(f"{name} must be a finite number > 0, got {val!r}.", name)
            object.__setattr__(self, name, float(val))
        if self.eps_R_deg >= 180:
            raise SpecError(f"eps_R_deg must be < 180 degrees, got {self.eps_R_deg!r}.", "eps_R_deg")
        if self.attitude not in ATTITUDE_CRITERIA:
            raise SpecError(
                f"attitude must be 'full' (R* itself) or 'tilt' (R* e3 only), got {self.attitude!r}.", "attitude"
            )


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


class Log(eqx.Module):
    """Keep every sample: ``body`` returns the record of each plant step's start, ``finish`` the
    record at the final time (the caller stacks them into a trajectory)."""

    def start(self, dtype: DTypeLike) -> tuple[()]:
        return ()

    def sample(
        self, summary: tuple[()], k: Int[Array, ""], active: Bool[Array, ""], record: dict
    ) -> tuple[tuple[()], dict]:
        return summary, record

    def finish(
        self, summary: tuple[()], k: Int[Array, ""], active: Bool[Array, ""], record: dict, carry: Carry
    ) -> dict:
        return record


class Summaries(eqx.Module):
    """Running summaries of one run (see the module docstring).

    Parameters
    ----------
    target : (3,) ``x*``.
    W, a, b : the attitude criterion, cosine ``a tr(W^T R) + b``: ``(R*, 1/2, -1/2)`` is the
        geodesic angle of ``R*^T R`` (full attitude); ``W`` = ``R*`` with only its third column,
        ``a = 1, b = 0`` the angle between ``R e3`` and ``R* e3`` (tilt, any heading).
    eps_x : position tolerance (m).
    cos_eps : ``cos(eps_R)``, the attitude tolerance.
    moving : the controller when it follows a moving reference (``None``: the set point
        ``target``); its :meth:`reference_point` gives ``x*`` and ``W`` applies to ``Rt``.
    dt : the plant step (s), for ``t_k = k dt`` (with ``moving``).
    switches : bool
        Also report ``switches`` (a hybrid controller's jump count ``z.jumps``).
    """

    target: Any
    W: Any
    a: Any
    b: Any
    eps_x: Any
    cos_eps: Any
    moving: Any = None
    dt: Any = None
    switches: bool = eqx.field(static=True, default=False)

    def cosine(self, R: Matrix3) -> Scalar:
        """Cosine of the attitude error of ``R`` under the criterion."""
        return self.a * jnp.sum(self.W * R) + self.b

    def errors(self, k: Int[Array, ""], record: dict) -> tuple[Scalar, Scalar]:
        """``(|x - x*|, cosine of the attitude error)`` of the record of step ``k``."""
        if self.moving is None:
            x_star, R = self.target, record["R"]
        else:
            x_star, R = self.moving.reference_point(k * self.dt, record["z"]), record["out"].Rt
        return jnp.sqrt(jnp.sum((record["x"] - x_star) ** 2)), self.cosine(R)

    def start(self, dtype: DTypeLike) -> dict[str, Float[Array, ""] | Int[Array, ""]]:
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

    def sample(
        self, acc: dict[str, Array], k: Int[Array, ""], active: Bool[Array, ""], record: dict
    ) -> tuple[dict[str, Array], tuple[()]]:
        """Fold sample ``k`` into ``acc`` (when ``active``); the applied ``u, tau`` if recorded,
        else the command."""
        R, x, out = record["R"], record["x"], record["out"]
        e, c = self.errors(k, record)
        out_x = e >= self.eps_x
        viol = out_x | (c <= self.cos_eps)
        thrust = record.get("u", out.thrust)
        tau = jnp.sqrt(jnp.sum(record.get("tau", out.torque) ** 2))
        w = lambda cond, new, old: jnp.where(active & cond, new, old)  # noqa: E731
        return dict(
            last_out_x=w(out_x, k, acc["last_out_x"]),
            last_violation=w(viol, k, acc["last_violation"]),
            min_b3z=w(True, jnp.minimum(acc["min_b3z"], R[2, 2]), acc["min_b3z"]),
            max_thrust=w(True, jnp.maximum(acc["max_thrust"], thrust), acc["max_thrust"]),
            min_thrust=w(True, jnp.minimum(acc["min_thrust"], thrust), acc["min_thrust"]),
            max_torque=w(True, jnp.maximum(acc["max_torque"], tau), acc["max_torque"]),
            max_z=w(True, jnp.maximum(acc["max_z"], x[2]), acc["max_z"]),
        ), ()

    def finish(
        self, acc: dict[str, Array], k: Int[Array, ""], active: Bool[Array, ""], record: dict, carry: Carry
    ) -> dict[str, Array]:
        acc, _ = self.sample(acc, k, active, record)
        final_error, final_cos = self.errors(k, record)
        extra = dict(switches=carry.z.jumps) if self.switches else {}
        if "R_hat" in record:  # the estimate against the truth
            extra["estimate_error"] = jnp.sqrt(jnp.sum((record["x_hat"] - record["x"]) ** 2))
            extra["estimate_cos"] = 0.5 * jnp.sum(record["R_hat"] * record["R"]) - 0.5
        return dict(acc, bad_step=carry.bad_step, final_error=final_error, final_cos=final_cos, **extra)

"""Software in the loop: a compiled C99 export flying vtolpc's simulator.

:class:`ExportedController` is an :class:`~vtolpc.control.composition.AbstractController`
whose feedback is the exported C function (:class:`~vtolpc.deploy.c_binding.CompiledExport`),
called from the simulator's loop through :func:`jax.pure_callback`; its nominal vehicle, target
and initial controller state are those of the controller it was exported from. So
``vtolpc.simulate(ExportedController(ctl, compiled), ..., engine="xla")`` flies the C code on the
same plant, integrator and digital loop as ``vtolpc.simulate(ctl, ...)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.composition import AbstractController, ControlOutput
from vtolpc.deploy.c_binding import CompiledExport
from vtolpc.deploy.c_export import param_values
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["CExportFailed", "ExportedController"]


class CExportFailed(RuntimeError):
    """The exported step returned a non-zero code (a non-finite input, parameter or result)."""


class ExportedController(AbstractController):
    """The exported C feedback as a controller of the simulator (XLA engine: it calls back into C).

    Parameters
    ----------
    source : AbstractController
        The controller the export was generated from (nominal vehicle, target, initial state).
    compiled : CompiledExport
        Its compiled export (or that of any controller of the same structure): the parameters
        are ``source``'s (:func:`~vtolpc.deploy.c_export.param_values`), passed at run time, so
        one compiled loop serves every scenario.

    Notes
    -----
    ``Rt``, ``wt`` and ``tau_d`` of the :class:`ControlOutput` are not exported and are NaN.
    A non-zero return code of the C step raises :class:`CExportFailed` from the callback.
    """

    vehicle: Vehicle
    target: Target
    source: AbstractController
    params: Any
    compiled: Any = eqx.field(static=True)
    step: Callable = eqx.field(static=True)

    def __init__(self, source: AbstractController, compiled: CompiledExport):
        self.vehicle = source.vehicle
        self.target = source.target
        self.source = source
        self.params = jnp.asarray(param_values(source, precision=compiled.dtype.name))
        self.compiled = compiled
        self.step = _host_step(compiled, source.integral_dim)

    @property
    def integral_dim(self) -> int:
        return self.source.integral_dim

    def initial_integral_state(self):
        return self.source.initial_integral_state()

    def initial_integral_state_at(self, state: State):
        return self.source.initial_integral_state_at(state)

    def __call__(self, state: State, z) -> ControlOutput:
        p = self.integral_dim
        q = jnp.concatenate([state.x, state.v, state.R.reshape(-1), state.w, jnp.reshape(z, (p,))])
        flat = jax.pure_callback(self.step, jax.ShapeDtypeStruct((22 + p,), q.dtype), q, self.params)
        nan3 = jnp.full((3,), jnp.nan, q.dtype)
        return ControlOutput(
            thrust=flat[0],
            torque=flat[1:4],
            z_dot=flat[4 : 4 + p],
            Td=flat[4 + p : 7 + p],
            Rr=flat[7 + p : 16 + p].reshape(3, 3),
            wr=flat[16 + p : 19 + p],
            wr_dot=flat[19 + p : 22 + p],
            Rt=jnp.full((3, 3), jnp.nan, q.dtype),
            wt=nan3,
            tau_d=nan3,
        )


@functools.cache
def _host_step(compiled: CompiledExport, p: int) -> Callable:
    """The host function of the callback: packed state ``(18 + p,)`` -> packed outputs ``(22 + p,)``
    (thrust, torque, z', Td, Rr, wr, wr'), one function per compiled export (so the simulator's
    compiled loop is reused)."""

    def step(q, params):
        q = np.asarray(q)
        out, rc = compiled(q[None, :], np.asarray(params))
        if rc[0] != 0:
            raise CExportFailed(f"the exported step returned {int(rc[0])}")
        z_dot = out["z_dot"][0] if p else np.zeros(0)
        parts = [out["thrust"][0][None], out["torque"][0], z_dot, out["Td"][0], out["Rr"][0].reshape(-1)]
        return np.concatenate(parts + [out["wr"][0], out["wr_dot"][0]]).astype(q.dtype)

    return step

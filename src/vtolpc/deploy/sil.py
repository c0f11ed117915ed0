"""Software in the loop: a compiled C99 export flying vtolpc's simulator.

:class:`ExportedController` is an :class:`~vtolpc.control.composition.AbstractController`
whose feedback is the exported C function (:class:`~vtolpc.deploy.c_binding.CompiledExport`),
called from the simulator's loop through :func:`jax.pure_callback`; its nominal vehicle, goal
and initial controller state are those of the controller it was exported from. So
``vtolpc.simulate(ExportedController(ctl, compiled), ..., engine="xla")`` flies the C code on the
same plant, integrator and digital loop as ``vtolpc.simulate(ctl, ...)``. A hybrid controller's
jump map is the C step's too: the loop's jump takes the logic and jump count of the step's
``z_next`` (the step jumps before its feedback; the registered hybrid laws' jump maps are
idempotent, so the step's own jump at the jumped state changes nothing).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.goals import AbstractGoal
from vtolpc.control.state import ControllerState
from vtolpc.deploy.c_binding import CompiledExport
from vtolpc.deploy.c_export import param_values
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["CExportFailed", "ExportedController"]


class CExportFailed(RuntimeError):
    """The exported step returned a non-zero code (a non-finite input, parameter or result)."""


class ExportedController(AbstractController):
    """The exported C feedback as a controller of the simulator (XLA engine: it calls back into C).

    Parameters
    ----------
    source : AbstractController
        The controller the export was generated from (nominal vehicle, goal, initial state).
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
    goal: AbstractGoal
    source: AbstractController
    params: Any
    template: ControllerState
    compiled: Any = eqx.field(static=True)
    step: Callable = eqx.field(static=True)

    def __init__(self, source: AbstractController, compiled: CompiledExport):
        self.vehicle = source.vehicle
        self.goal = source.goal
        self.source = source
        self.params = jnp.asarray(param_values(source, precision=compiled.dtype.name))
        self.template = jax.tree_util.tree_map(np.asarray, source.initial_state())
        self.compiled = compiled
        self.step = _host_step(compiled, self.template.size())

    @property
    def hybrid(self) -> bool:
        return self.source.hybrid

    def initial_state(self, state: State | None = None) -> ControllerState:
        return self.source.initial_state(state)

    def _call(self, state: State, z: ControllerState):
        p = self.template.size()
        q = jnp.concatenate([state.x, state.v, state.R.reshape(-1), state.w, jnp.reshape(z.flatten(), (p,))])
        return jax.pure_callback(self.step, jax.ShapeDtypeStruct((22 + 2 * p,), q.dtype), q, self.params), p

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        """The C step's jump map: the logic and jump count of its ``z_next`` (they do not flow)."""
        if not self.hybrid:
            return z
        flat, p = self._call(state, z)
        after = z.unflatten(flat[4 : 4 + p])
        return z.replace(logic=after.logic, jumps=after.jumps)

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        flat, p = self._call(state, z)
        rate = z.unflatten(flat[4 + p : 4 + 2 * p])
        nan3 = jnp.full((3,), jnp.nan, flat.dtype)
        o = 4 + 2 * p
        return ControlOutput(
            thrust=flat[0],
            torque=flat[1:4],
            z_dot=rate.replace(logic=None, jumps=None),
            Td=flat[o : o + 3],
            Rr=flat[o + 3 : o + 12].reshape(3, 3),
            wr=flat[o + 12 : o + 15],
            wr_dot=flat[o + 15 : o + 18],
            Rt=jnp.full((3, 3), jnp.nan, flat.dtype),
            wt=nan3,
            tau_d=nan3,
        )


@functools.cache
def _host_step(compiled: CompiledExport, p: int) -> Callable:
    """The host function of the callback: packed state ``(18 + p,)`` -> packed outputs
    ``(22 + 2p,)`` (thrust, torque, z_next, z', Td, Rr, wr, wr'), one function per compiled export
    (so the simulator's compiled loop is reused)."""

    def step(q, params):
        q = np.asarray(q)
        out, rc = compiled(q[None, :], np.asarray(params))
        if rc[0] != 0:
            raise CExportFailed(f"the exported step returned {int(rc[0])}")
        z_next = out["z_next"][0] if p else np.zeros(0)
        z_dot = out["z_dot"][0] if p else np.zeros(0)
        parts = [out["thrust"][0][None], out["torque"][0], z_next, z_dot, out["Td"][0], out["Rr"][0].reshape(-1)]
        return np.concatenate(parts + [out["wr"][0], out["wr_dot"][0]]).astype(q.dtype)

    return step

"""The composed feedback compiled for a caller outside JAX (a flight stack, another simulator).

A deployment adapter: it takes any :class:`vtolpc.AbstractController` and one of the engines
(:mod:`vtolpc.engines`) and returns a plain NumPy-in, NumPy-out callable.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.engines import NativeLoop, check_engine, packed_call, run_engine
from vtolpc.model.vehicle import State
from vtolpc.validation import require_x64

__all__ = ["CompiledFeedback", "compile_feedback"]


@dataclasses.dataclass(frozen=True)
class CompiledFeedback:
    """The callable :func:`compile_feedback` returns: ``f(x, v, R, w, z=None) -> (u, tau, z_dot)``.

    Attributes
    ----------
    run : callable
        The compiled packed call, ``q (18 + p,) -> (u, tau, z_dot)`` packed into ``(4 + p,)``.
    z_init : ndarray, shape (p,)
        The controller's initial state, flat (used when ``z`` is not given).
    layout : tuple of StatePart
        The parts of the flat ``z`` (and ``z_dot``): name, shape and offset of each
        (:meth:`vtolpc.control.state.ControllerState.layout`).
    engine : str
        The engine that compiled it, ``"native"`` or ``"xla"``.
    """

    run: Callable[[np.ndarray], np.ndarray]
    z_init: np.ndarray
    layout: tuple
    engine: str

    def __call__(self, x, v, R, w, z=None) -> tuple[float, np.ndarray, np.ndarray]:
        """The feedback (6) at the state ``(x, v, R, w)`` and the flat controller state ``z`` (NumPy in, NumPy out)."""
        q = np.concatenate(
            [np.ravel(x), np.ravel(v), np.ravel(R), np.ravel(w), self.z_init if z is None else np.ravel(z)]
        )
        out = self.run(q)
        return float(out[0]), out[1:4], out[4:]


def compile_feedback(controller: AbstractController, *, engine: str = "auto") -> CompiledFeedback:
    """A compiled ``(x, v, R, w, z) -> (u, tau, z')`` for calling the feedback from Python.

    For a flight stack, a hardware-in-the-loop rig or another simulator that steps in Python. The
    state goes in as one packed float64 vector and the outputs come back as one, so a call costs one
    small copy each way (microseconds on the native engine, tens of microseconds through XLA; see
    ``vtolpc bench``); the controller's parameters are fixed when it is compiled. Use the
    controller itself (``controller(State, z)``) inside JAX code.

    Parameters
    ----------
    controller : AbstractController
    engine : ``"auto"`` (default), ``"native"`` or ``"xla"``
        ``"native"``: the feedback compiled to C++ by :mod:`vtolpc.engines.native` (needs a C++
        compiler); ``"xla"``: a jitted XLA executable; ``"auto"``: native where it can run.
        The callable's ``engine`` attribute says which.

    Returns
    -------
    CompiledFeedback
        A callable ``f(x, v, R, w, z=None) -> (u, tau, z_dot)`` on NumPy arrays (``u`` a float,
        ``tau`` (3,), ``z_dot`` (p,)); ``z`` is the controller state flat (its ``layout``),
        by default the initial state.

    Raises
    ------
    RuntimeError
        When JAX is not computing in float64 (``jax_enable_x64`` off): the state is packed as float64.
    TypeError
        A hybrid controller: its logic jumps between calls, which a feedback of ``(state, z)``
        to ``z'`` cannot carry. Fly it with :func:`vtolpc.simulate`, or export it with
        :func:`vtolpc.export_c`, whose step applies the jump map.
    """
    require_x64("a compiled feedback")
    check_engine(engine)
    if controller.hybrid:
        raise TypeError(
            f"compile_feedback: {type(controller).__name__} is hybrid (its logic state jumps), which a compiled "
            "feedback (state, z) -> (u, tau, z') cannot carry; fly it with vtolpc.simulate, or export it with "
            "vtolpc.export_c, whose step applies the jump map at each sample."
        )
    template = jax.tree_util.tree_map(np.asarray, controller.initial_state())
    p = template.size()
    z_init = np.asarray(template.flatten(), dtype=float)
    n_in = 18 + p

    def packed(ctl, q):
        state = State(q[0:3], q[3:6], q[6:15].reshape(3, 3), q[15:18])
        z = template.unflatten(q[18:])
        out = ctl(state, z)
        return jnp.concatenate([out.thrust[None], out.torque, z.flat_rate(out.z_dot)])

    def native():
        carry = (np.zeros(n_in), np.zeros(4 + p))
        loop = NativeLoop(lambda ctl, c: (c[0], packed(ctl, c[0])), carry, np.float64, params=controller)
        call = packed_call(loop, controller)
        return lambda q: call(q)[n_in:]

    def xla():
        compiled = jax.jit(lambda q: packed(controller, q)).lower(jax.ShapeDtypeStruct((n_in,), jnp.float64)).compile()
        return lambda q: np.asarray(compiled(q))

    run, ran = run_engine(engine, native, xla)
    return CompiledFeedback(run, z_init, template.layout(), ran.engine)

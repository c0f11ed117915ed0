r"""The internal state ``z`` of a controller, by named part.

Every controller's state is a :class:`ControllerState`, a pytree with four parts that every
consumer (the loop, the run's recorders and summaries, the saved run, the CLI, the C export,
tuning) reads by name, never by position:

``feedback``
    The feedback law's own continuous states, by name: for the eq. (6) composition the PMPC's
    integral state ``"pmpc"`` (``z in R^p`` of Def. 4.1) and the extraction map's state
    ``"extraction"`` (``h`` of Def. 4.3, e.g. a held heading); for a baseline its integrators and
    filters (``"velocity_integral"``, ``"rate_filter"``, ...).
``goal``
    The goal's state (:mod:`vtolpc.control.goals`), by name: nothing for a set point, the clock
    ``"clock"`` (``t' = 1``) for a reference tracked in time, the path parameter and its rate
    ``"theta"``, ``"theta_rate"`` for a path followed at a speed.
``logic``
    A hybrid attitude law's logic variables (:class:`~vtolpc.control.attitude.hybrid.AbstractHybridAC`),
    shape ``(l,)``; ``(0,)`` for a smooth law.
``jumps``
    How many jumps the logic has made (a float scalar: exact up to ``2^53`` in float64, ``2^24``
    in float32); it stays 0 for a smooth law.

``feedback`` and ``goal`` flow: the controller returns their rates in ``ControlOutput.z_dot``, a
:class:`ControllerState` whose ``logic`` and ``jumps`` are ``None`` (they change only at a jump,
:meth:`~vtolpc.AbstractController.jump`). The simulator integrates the flowing parts with the
plant; the digital loop and the C export update them by forward Euler.

Names are unique across ``feedback`` and ``goal`` (:meth:`ControllerState.named`), so a saved run
stores each part under its own name (``z.pmpc``, ``z.clock``, ``z.jumps``, ...), and the C
export lays them out one after the other in a flat ``z[]`` (:meth:`ControllerState.layout`). A
smooth controller's state has no logic (``(0,)``) and a jump count that stays 0: neither is named,
saved or exported.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, DTypeLike, Float

__all__ = ["ControllerState", "StatePart", "state_rate"]

Part = Float[Array, "..."]


@dataclasses.dataclass(frozen=True)
class StatePart:
    """One named entry of a flat layout of a :class:`ControllerState`: ``name``, its ``shape``
    (without a batch axis) and its ``offset`` in the flat vector (:meth:`ControllerState.layout`)."""

    name: str
    shape: tuple[int, ...]
    offset: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=int))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerState:
    """A controller's internal state ``z`` (see the module docstring).

    A pytree (a registered dataclass, so its tree structure pickles: the native engine keeps a
    warm loop's log structure on disk) whose leaves are the parts' arrays.

    Parameters
    ----------
    feedback : dict of str -> array
        The feedback law's continuous states by name.
    goal : dict of str -> array
        The goal's state by name.
    logic : array of shape (l,), or None in a rate
        A hybrid law's logic variables.
    jumps : scalar array, or None in a rate
        The number of jumps so far.
    """

    feedback: dict[str, Part]
    goal: dict[str, Part]
    logic: Float[Array, " l"] | None
    jumps: Float[Array, ""] | None

    @classmethod
    def make(
        cls,
        feedback: Mapping[str, ArrayLike] | None = None,
        goal: Mapping[str, ArrayLike] | None = None,
        logic: Float[ArrayLike, " l"] | None = None,
        jumps: Float[ArrayLike, ""] | None = None,
        *,
        dtype: DTypeLike | None = None,
    ) -> ControllerState:
        """A state from its parts, missing ones empty: no feedback or goal state, no logic (``(0,)``)
        and ``jumps = 0``; arrays are made of the given ``dtype`` (default float64 under x64)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        arr = lambda a: jnp.asarray(a, dtype)  # noqa: E731
        return cls(
            feedback={k: arr(v) for k, v in (feedback or {}).items()},
            goal={k: arr(v) for k, v in (goal or {}).items()},
            logic=arr(jnp.zeros((0,)) if logic is None else logic),
            jumps=arr(0.0 if jumps is None else jumps),
        )

    @property
    def hybrid(self) -> bool:
        """Whether the state has logic variables (a hybrid attitude law's)."""
        return self.logic is not None and self.logic.shape[-1] > 0

    def replace(self, **parts: Any) -> ControllerState:
        """This state with the given parts replaced (``feedback=``, ``goal=``, ``logic=``, ``jumps=``)."""
        fields = {"feedback": self.feedback, "goal": self.goal, "logic": self.logic, "jumps": self.jumps}
        unknown = set(parts) - set(fields)
        if unknown:
            raise TypeError(f"ControllerState has no part {sorted(unknown)}; its parts are {list(fields)}.")
        return ControllerState(**{**fields, **parts})

    # ------------------------------------------------------------------ flowing parts
    def flow(self) -> tuple[dict, dict]:
        """``(feedback, goal)``: the parts that flow (integrated with the plant)."""
        return self.feedback, self.goal

    def with_flow(self, flow: tuple[Mapping[str, Part], Mapping[str, Part]]) -> ControllerState:
        """This state with its flowing parts ``(feedback, goal)`` replaced."""
        feedback, goal = flow
        return self.replace(feedback=feedback, goal=goal)

    def advanced(self, h: Float[ArrayLike, ""], rate: ControllerState) -> ControllerState:
        """``z + h z'`` on the flowing parts (forward Euler over a control period), logic and jumps kept."""
        step = jax.tree_util.tree_map(lambda a, b: a + h * b, self.flow(), rate.flow())
        return self.with_flow(step)

    # ------------------------------------------------------------------ names and layout
    def named(self) -> dict[str, Any]:
        """Every part by a unique name: the ``feedback`` and ``goal`` entries under their own names
        (each group in the sorted order of its names, as JAX flattens a dict),
        then, for a hybrid state, ``"logic"`` and ``"jumps"`` (a smooth controller's empty logic and
        constant zero count are left out). Raises ``ValueError`` when a name is used twice."""
        out: dict[str, Any] = {}
        for group in (self.feedback, self.goal):
            for name, value in sorted(group.items()):  # JAX's order of a dict, whatever the insertion order
                if name in out or name in ("logic", "jumps"):
                    raise ValueError(f"ControllerState part name {name!r} is used twice; give each part its own name.")
                out[name] = value
        if self.hybrid:
            out["logic"] = self.logic
            if self.jumps is not None:
                out["jumps"] = self.jumps
        return out

    def layout(self, batch_dims: int = 0) -> tuple[StatePart, ...]:
        """The flat layout of the non-empty parts, in the order of :meth:`named` (``batch_dims``
        leading axes of every part are not part of its shape)."""
        parts, offset = [], 0
        for name, value in self.named().items():
            shape = tuple(int(s) for s in getattr(value, "shape", np.shape(value))[batch_dims:])
            part = StatePart(name, shape, offset)
            if part.size:
                parts.append(part)
                offset += part.size
        return tuple(parts)

    def size(self) -> int:
        """Entries of the flat vector (:meth:`flatten`)."""
        return sum(p.size for p in self.layout())

    def flatten(self) -> Float[Array, " n"]:
        """The non-empty parts as one flat vector, in the order of :meth:`layout`."""
        named = self.named()
        leaves = [jnp.reshape(named[p.name], (-1,)) for p in self.layout()]
        dtype = jnp.result_type(*leaves) if leaves else jnp.result_type(float)
        return jnp.concatenate(leaves) if leaves else jnp.zeros((0,), dtype)

    def flat_rate(self, rate: ControllerState) -> Float[Array, " n"]:
        """A rate of this state (``ControlOutput.z_dot``) as a flat vector in the layout of
        :meth:`flatten`, zero on the logic and the jump count."""
        full = self.replace(
            feedback=rate.feedback,
            goal=rate.goal,
            logic=jnp.zeros_like(self.logic),
            jumps=jnp.zeros_like(self.jumps),
        )
        return full.flatten()

    def unflatten(self, flat: Float[Array, " n"]) -> ControllerState:
        """A state of this one's structure from a flat vector of :meth:`layout` (empty parts stay
        empty; a part this state has as ``None`` stays ``None``)."""
        parts = {p.name: p for p in self.layout()}

        def take(name: str, like: Part | None) -> Part | None:
            if like is None:
                return None
            part = parts.get(name)
            if part is None:
                return jnp.zeros(np.shape(like), flat.dtype)
            return jnp.reshape(flat[part.offset : part.offset + part.size], part.shape)

        return ControllerState(
            feedback={k: take(k, v) for k, v in self.feedback.items()},
            goal={k: take(k, v) for k, v in self.goal.items()},
            logic=take("logic", self.logic),
            jumps=take("jumps", self.jumps),
        )


def state_rate(z: ControllerState, feedback: Mapping[str, Part], goal: Mapping[str, Part]) -> ControllerState:
    """The rate of ``z`` with the given ``feedback`` and ``goal`` rates (same names as ``z``'s),
    ``logic`` and ``jumps`` ``None``: what ``ControlOutput.z_dot`` holds."""
    if set(feedback) != set(z.feedback) or set(goal) != set(z.goal):
        raise ValueError(
            f"a rate must have the state's parts: feedback {sorted(z.feedback)} and goal {sorted(z.goal)}, "
            f"got {sorted(feedback)} and {sorted(goal)}."
        )
    return ControllerState(dict(feedback), dict(goal), None, None)

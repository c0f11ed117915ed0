r"""Unconstrained vectors <-> gains that satisfy the class conditions of the paper's modules.

A gradient step may move the gains anywhere; the almost-global guarantee of Theorem 4.6 holds only
while each module stays in its class. So the optimiser never sees a gain: it moves an unconstrained
vector ``theta`` in ``R^n``, and each entry is mapped to its gain by a function whose range is
exactly the set of admissible values:

* a positive gain ``k = k_ref s(theta) / s(0)`` with the bounded softplus
  ``s(t) = log(1 + exp(B tanh(t / B)))`` (``B = 10``): ``k`` lies in ``k_ref [6.5e-5, 14.4]``, and
  ``theta = 0`` is the reference gain. The ``tanh`` keeps every iterate finite and at most
  ``14.4 k_ref`` (a stiffer gain than that would also need a shorter step of the simulator);
* the vertical saturation level ``M_3 = g (1 - delta) sigmoid(B tanh(t / B))``, strictly below ``g``
  as Def. 4.1 requires (``sup e3 . Td < 0``);
* with a peak-thrust or tilt cap (:mod:`vtolpc.tuning.caps`), ``M_3`` below the lower of ``g`` and
  the thrust cap's end, and ``M_h = below(theta, h(M_3))``: the caps hold for every ``theta``;
* the distinct weights of eq. (13), ordered by a cumulative bounded softplus,
  ``a_1 = s_1, a_2 = a_1 + s_2, a_3 = a_2 + s_3``: ``a_1 < a_2 < a_3``, every gap at least
  ``6.5e-5`` times its reference.

:class:`ControllerGains` joins the blocks of a composition (eq. 6): its PMPC's and its AC's.
:meth:`ControllerGains.apply` puts traced gains into a controller (for ``jax.grad``);
:meth:`ControllerGains.build` builds the controller from concrete gains *through the modules'
constructors*, so the tuned gains are validated like any user input.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.control.composition import PositionController
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.pmpc.paper import NestedSaturation
from vtolpc.control.saturation import TanhSaturation
from vtolpc.tuning.caps import LevelCaps

__all__ = [
    "BOUND",
    "PROJECTED",
    "AbstractGainBlock",
    "NestedSaturationGains",
    "ChaturvediGains",
    "ControllerGains",
    "NoTunableGains",
    "controller_gains",
]

BOUND = 10.0
"""``B`` of the bounded softplus and sigmoid: ``theta`` enters through ``B tanh(theta / B)``."""

_MARGIN = 1e-3  # M_3 <= (1 - delta) g: a strict margin below g that survives rounding


class NoTunableGains(ValueError):
    """A controller none of whose modules has gains this tuner can move."""


def _squash(t):
    return BOUND * jnp.tanh(t * (1.0 / BOUND))


def _unsquash(y):
    return BOUND * np.arctanh(np.clip(np.asarray(y, float) / BOUND, -1 + 1e-16, 1 - 1e-16))


_S0 = float(np.log(2.0))  # s(0)


def positive(theta, ref):
    """``ref s(theta) / s(0)``: positive, bounded, ``ref`` at ``theta = 0``."""
    return ref * jnp.logaddexp(0.0, _squash(theta)) * (1.0 / _S0)


def positive_inverse(value, ref) -> np.ndarray:
    """``theta`` with :func:`positive` ``(theta, ref) = value``."""
    y = np.asarray(value, float) / np.asarray(ref, float) * _S0
    return _unsquash(y + np.log(-np.expm1(-y)))


def below(theta, top):
    """``top (1 - delta) sigmoid(B tanh(theta / B))``: in ``(0, top)`` for every ``theta``."""
    return top * (1.0 - _MARGIN) * (0.5 + 0.5 * jnp.tanh(0.5 * _squash(theta)))


def below_inverse(value, top) -> np.ndarray:
    """``theta`` with :func:`below` ``(theta, top) = value``. A ``value`` at or above the range's end
    (a start above a cap) is projected to :data:`PROJECTED` of it: inside, where the sigmoid's slope
    is not vanishing, so a gradient step can still move it."""
    p = np.asarray(value, float) / (np.asarray(top, float) * (1.0 - _MARGIN))
    p = np.clip(np.where(p >= 1.0, PROJECTED, p), 1e-12, 1.0 - 1e-12)
    return _unsquash(np.log(p) - np.log1p(-p))


PROJECTED = 0.98
"""Where :func:`below_inverse` puts a value above its range: this fraction of the range's end."""


class AbstractGainBlock(eqx.Module):
    """The tunable gains of one module.

    ``names`` label the entries of its slice of ``theta``; :meth:`encode` maps a module to its
    slice, :meth:`apply` the slice back into the module (traceable), :meth:`build` a validated
    module from a concrete slice.
    """

    names: ClassVar[tuple[str, ...]]

    @property
    def size(self) -> int:
        return len(self.names)

    @abc.abstractmethod
    def encode(self, module) -> np.ndarray:
        """``theta`` (``size``,) of ``module``'s gains (inside the parametrisation's range)."""

    @abc.abstractmethod
    def apply(self, module, theta):
        """``module`` with the gains of ``theta`` (JAX: differentiable in ``theta``)."""

    @abc.abstractmethod
    def build(self, module, theta):
        """A new module with the gains of a concrete ``theta``, through its constructor."""


def _hv(h, v):
    """A diagonal gain with the horizontal entries ``h`` and the vertical one ``v``."""
    return jnp.stack([h, h, v])


class NestedSaturationGains(AbstractGainBlock):
    r"""The gains of eq. (9): ``K1, K2, K3`` (a horizontal and a vertical entry each), ``lam`` and
    the saturation levels ``M_h`` (horizontal) and ``M_3 < g`` (Def. 4.1) of ``sigma = M tanh(s/M)``.

    References are the paper's (``K1 = 2, K2 = 0.4, K3 = 0.2, lam = 0.4, M = 5``). With active
    ``caps`` (:class:`~vtolpc.tuning.caps.LevelCaps`) the levels are ``M_3 = below(theta, top3)`` and
    ``M_h = below(theta, h(M_3))``: every ``theta`` then meets the peak-thrust and tilt caps on
    every state; without, ``M_h`` is a positive gain like the others.
    """

    names: ClassVar[tuple[str, ...]] = ("K1_h", "K1_v", "K2_h", "K2_v", "K3_h", "K3_v", "lam", "M_h", "M_v")
    gravity: float = eqx.field(static=True)
    caps: LevelCaps | None = None

    def _refs(self):
        return np.array([2.0, 2.0, 0.4, 0.4, 0.2, 0.2, 0.4, 5.0])

    def _active(self) -> LevelCaps | None:
        return self.caps if self.caps is not None and self.caps.active else None

    def values(self, theta):
        """``(K1_h, ..., lam, M_h)`` (8,) and ``M_3`` of ``theta``."""
        caps = self._active()
        if caps is None:
            return positive(theta[:8], self._refs()), below(theta[8], self.gravity)
        m3 = below(theta[8], caps.top3())
        m_h = below(theta[7], caps.top_h(m3))
        return jnp.concatenate([positive(theta[:7], self._refs()[:7]), m_h[None]]), m3

    def encode(self, module: NestedSaturation) -> np.ndarray:
        """``theta`` of ``module``'s gains; levels above active caps are projected onto them."""
        K1, K2, K3 = (np.asarray(k, float) for k in (module.K1, module.K2, module.K3))
        bound = np.asarray(module.saturation.bound, float)
        pos = np.array([K1[0], K1[2], K2[0], K2[2], K3[0], K3[2], float(module.lam), bound[0]])
        caps = self._active()
        if caps is None:
            return np.concatenate([positive_inverse(pos, self._refs()), [below_inverse(bound[2], self.gravity)]])
        t3 = below_inverse(bound[2], caps.top3())
        m3 = float(below(jnp.asarray(t3), caps.top3()))
        t_h = below_inverse(bound[0], float(caps.top_h(m3)))
        return np.concatenate([positive_inverse(pos[:7], self._refs()[:7]), [t_h, t3]])

    def apply(self, module, theta):
        pos, m3 = self.values(theta)
        new = (_hv(pos[0], pos[1]), _hv(pos[2], pos[3]), _hv(pos[4], pos[5]), pos[6], _hv(pos[7], m3))
        return eqx.tree_at(lambda p: (p.K1, p.K2, p.K3, p.lam, p.saturation.bound), module, new)

    def build(self, module, theta):
        pos, m3 = (np.asarray(a, float) for a in self.values(jnp.asarray(theta)))
        h = lambda i: [pos[i], pos[i], pos[i + 1]]  # noqa: E731
        sat = TanhSaturation([pos[7], pos[7], float(m3)])
        return NestedSaturation(K1=h(0), K2=h(2), K3=h(4), lam=float(pos[6]), saturation=sat)


class ChaturvediGains(AbstractGainBlock):
    r"""The gains of eq. (13): scalar ``K_R, K_w`` (times I) and the distinct weights ``a_1 < a_2 < a_3``
    (cumulative bounded softplus). References: the paper's ``K_R = 200, K_w = 8, a = (0.9, 1, 1.1)``."""

    names: ClassVar[tuple[str, ...]] = ("K_R", "K_w", "a1", "a2", "a3")

    def _refs(self):
        return np.array([200.0, 8.0, 0.9, 0.1, 0.1])

    def values(self, theta):
        pos = positive(theta, self._refs())
        return pos[0], pos[1], jnp.cumsum(pos[2:])

    def encode(self, module: ChaturvediAttitude) -> np.ndarray:
        K_R, K_w, a = (np.asarray(x, float) for x in (module.K_R, module.K_w, module.a))
        if not (np.allclose(K_R, K_R[0, 0] * np.eye(3)) and np.allclose(K_w, K_w[0, 0] * np.eye(3))):
            raise NoTunableGains("ChaturvediAttitude K_R and K_w must be multiples of I to be tuned (scalar gains).")
        order = np.sort(a)
        pos = np.array([K_R[0, 0], K_w[0, 0], order[0], order[1] - order[0], order[2] - order[1]])
        return positive_inverse(pos, self._refs())

    def apply(self, module, theta):
        K_R, K_w, a = self.values(theta)
        eye = jnp.eye(3)
        return eqx.tree_at(lambda m: (m.K_R, m.K_w, m.a), module, (K_R * eye, K_w * eye, a))

    def build(self, module, theta):
        K_R, K_w, a = (np.asarray(x, float) for x in self.values(jnp.asarray(theta)))
        return ChaturvediAttitude(K_R=float(K_R), K_w=float(K_w), a=a, form=module.form)


def _pmpc_block(pmpc: AbstractPMPC, gravity: float, caps: LevelCaps | None) -> AbstractGainBlock | None:
    if type(pmpc) is NestedSaturation and type(pmpc.saturation) is TanhSaturation:
        return NestedSaturationGains(gravity, caps)
    return None


def _attitude_block(attitude: AbstractAC) -> AbstractGainBlock | None:
    return ChaturvediGains() if type(attitude) is ChaturvediAttitude else None


class ControllerGains(eqx.Module):
    """The tunable gains of a composition (eq. 6): its PMPC's block, then its AC's (either may be absent).

    ``theta`` is the concatenation of the blocks' slices; :attr:`names` labels it.
    """

    pmpc: AbstractGainBlock | None
    attitude: AbstractGainBlock | None

    @property
    def blocks(self) -> tuple[tuple[str, AbstractGainBlock], ...]:
        return tuple((n, b) for n, b in (("pmpc", self.pmpc), ("attitude", self.attitude)) if b is not None)

    @property
    def size(self) -> int:
        return sum(b.size for _, b in self.blocks)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for _, b in self.blocks for name in b.names)

    def _slices(self):
        start = 0
        for field, block in self.blocks:
            yield field, block, slice(start, start + block.size)
            start += block.size

    def encode(self, controller: PositionController) -> np.ndarray:
        """``theta`` of ``controller``'s gains."""
        return np.concatenate([b.encode(getattr(controller, f)) for f, b, _ in self._slices()])

    def apply(self, controller: PositionController, theta) -> PositionController:
        """``controller`` with the gains of ``theta`` put in place (traceable; no validation)."""
        for field, block, sl in self._slices():
            module = block.apply(getattr(controller, field), theta[sl])
            controller = eqx.tree_at(lambda c, f=field: getattr(c, f), controller, module)
        return controller

    def build(self, controller: PositionController, theta) -> PositionController:
        """A new controller with the gains of a concrete ``theta``, built by the modules' constructors
        and :class:`PositionController` (which checks ``M_3 < g`` with the nominal vehicle)."""
        theta = np.asarray(theta, float)
        if theta.shape != (self.size,):
            raise ValueError(
                f"theta must have shape ({self.size},) for the gains {', '.join(self.names)}, got {theta.shape}."
            )
        modules = {f: b.build(getattr(controller, f), theta[sl]) for f, b, sl in self._slices()}
        return PositionController(
            modules.get("pmpc", controller.pmpc),
            controller.extraction,
            modules.get("attitude", controller.attitude),
            controller.vehicle,
            controller.target,
        )

    def table(self, theta) -> dict[str, float]:
        """``{name: gain}`` of a concrete ``theta`` (for reports)."""
        out: dict[str, float] = {}
        for _, block, sl in self._slices():
            vals = block.values(jnp.asarray(theta[sl]))
            flat = np.concatenate([np.atleast_1d(np.asarray(v, float)) for v in vals])
            out.update(zip(block.names, flat.tolist()))
        return out


def controller_gains(controller, name: str = "the controller", caps: LevelCaps | None = None) -> ControllerGains:
    """The :class:`ControllerGains` of a composition, its eq. (9) levels inside ``caps`` (if any);
    :class:`NoTunableGains` (a ``ValueError``) naming ``name`` when none of its modules has tunable gains."""
    if not isinstance(controller, PositionController):
        raise NoTunableGains(
            f"{name} is a {type(controller).__name__}, not a composition of eq. (6): it has no module gains to "
            "tune; choose a composition such as 'paper'."
        )
    gains = ControllerGains(
        _pmpc_block(controller.pmpc, float(controller.vehicle.gravity), caps), _attitude_block(controller.attitude)
    )
    if gains.size == 0:
        raise NoTunableGains(
            f"{name} has no tunable gains: its position law {type(controller.pmpc).__name__} and attitude law "
            f"{type(controller.attitude).__name__} are not among the tunable ones (eq. (9) with tanh, eq. (13)); "
            "choose a controller such as 'paper'."
        )
    return gains

"""A verification as a study one runs from Python: its :class:`VerifyPlan`, made from a scenario by
:func:`plan_verify`, and the :class:`VerifyResult` that :func:`~vtolpc.verify.run.run_verify` returns.

``vtolpc verify`` parses its options into exactly these calls, so a script gives the command's
numbers::

    plan = vtolpc.plan_verify("paper-case2", Sampling(samples=64, seed=0), controllers=["paper"])
    result = vtolpc.run_verify(plan, "verify-out")
    result.fraction_converged, result.ci95
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.model.vehicle import Vehicle
from vtolpc.scenarios.library import Scenario, get_scenario
from vtolpc.sim.divergence import DivergenceBounds
from vtolpc.sim.spec import Perturbations, SpecError
from vtolpc.validation import check_choice, check_seed
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.sampling import InitialConditions, read_initial_csv, sample_initial_conditions

__all__ = ["Sampling", "VerifyPlan", "VerifyResult", "plan_verify"]

_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
CENTRES = ("initial", "target")


def _controller_map(controllers) -> dict:
    """``{name: controller}``: a mapping as given (names become directory names), or one controller."""
    if isinstance(controllers, AbstractController):
        return {"controller": controllers}
    if not isinstance(controllers, Mapping):
        raise SpecError(
            f"controllers must be a controller or a mapping of names to controllers, got {type(controllers).__name__}.",
            "controllers",
        )
    if not controllers:
        raise SpecError("give at least one controller to verify.", "controllers")
    for name, ctl in controllers.items():
        if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS or name.startswith("."):
            raise SpecError(
                f"controller name {name!r} must be a non-empty string of letters, digits, '.', '_' or '-' "
                "(it names a directory).",
                "controllers",
            )
        if name in ("chunks",):
            raise SpecError(f"controller name {name!r} is reserved (it is a directory of the run).", "controllers")
        if not isinstance(ctl, AbstractController):
            raise SpecError(
                f"controller {name!r} must be an AbstractController, got {type(ctl).__name__}.", "controllers"
            )
    return dict(controllers)


@dataclasses.dataclass(frozen=True)
class Sampling:
    """How the initial conditions are drawn (:func:`~vtolpc.verify.sampling.sample_initial_conditions`).

    Parameters
    ----------
    samples : int
        How many (the first 4 are the special attitudes).
    center : ``"initial"`` or ``"target"``
        The ball's centre: the scenario's ``x0`` or its ``x*``.
    radius, max_speed, max_rate : float
        Positions, velocities and angular velocities uniform in balls of these radii (m, m/s, rad/s).
    seed : int
        The sampling's seed (``jax.random``, or the Sobol scrambling); also the base of a perturbed
        run's per-sample seeds.
    sobol : bool
        Scrambled Sobol points instead of pseudo-random ones.

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    samples: int = 1000
    center: str = "initial"
    radius: float = 1.0
    max_speed: float = 0.0
    max_rate: float = 0.0
    seed: int = 0
    sobol: bool = False

    def __post_init__(self):
        if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)) or self.samples < 1:
            raise SpecError(f"samples must be an integer >= 1, got {self.samples!r}.", "samples")
        check_choice("center", self.center, {"initial": "the scenario's x0", "target": "x*"})
        for name in ("radius", "max_speed", "max_rate"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise SpecError(f"{name} must be a finite number >= 0, got {val!r}.", name)
        check_seed(self.seed)

    def draw(self, scenario: Scenario) -> InitialConditions:
        """The initial conditions about the scenario's ``x0`` or ``x*``."""
        centre = np.asarray(scenario.initial.x if self.center == "initial" else scenario.target.position, float)
        return sample_initial_conditions(
            int(self.samples),
            centre,
            radius=float(self.radius),
            max_speed=float(self.max_speed),
            max_rate=float(self.max_rate),
            seed=int(self.seed),
            sobol=bool(self.sobol),
        )

    def describe(self, scenario: Scenario) -> dict:
        """What ``manifest.json`` records of the sampling."""
        centre = scenario.initial.x if self.center == "initial" else scenario.target.position
        return {
            "seed": int(self.seed),
            "sobol": bool(self.sobol),
            "center": self.center,
            "center_point": np.asarray(centre, float).tolist(),
            "radius": float(self.radius),
            "max_speed": float(self.max_speed),
            "max_rate": float(self.max_rate),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class VerifyPlan:
    """Everything a verification flies: the controllers (several fly the same samples), the plant,
    the initial conditions, the settings, the perturbations and the base seed of their per-sample
    streams (sample ``i`` draws ``(seed + i) mod 2**32``), and what the manifest records besides.

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    controllers: Mapping[str, AbstractController]
    plant: Vehicle
    initial: InitialConditions
    config: VerifyConfig = VerifyConfig()
    perturbations: Perturbations = Perturbations()
    seed: int = 0
    bounds: DivergenceBounds = DivergenceBounds()
    describe: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "controllers", _controller_map(self.controllers))
        if not isinstance(self.plant, Vehicle):
            raise SpecError(f"plant must be a Vehicle, got {type(self.plant).__name__}.", "plant")
        if not isinstance(self.initial, InitialConditions):
            raise SpecError(f"initial must be InitialConditions, got {type(self.initial).__name__}.", "initial")
        if not isinstance(self.config, VerifyConfig):
            raise SpecError(f"config must be a VerifyConfig, got {type(self.config).__name__}.", "config")
        if not isinstance(self.perturbations, Perturbations):
            raise SpecError(
                f"perturbations must be Perturbations, got {type(self.perturbations).__name__}.", "perturbations"
            )
        self.perturbations.check(self.config.timing)
        object.__setattr__(self, "seed", check_seed(self.seed))
        object.__setattr__(self, "describe", dict(self.describe))

    @property
    def seeds(self) -> np.ndarray | None:
        """The per-sample seeds ``(seed + i) mod 2**32`` of a perturbed run (``None`` unperturbed)."""
        if not self.perturbations.perturbed:
            return None
        return (int(self.seed) + np.arange(len(self.initial), dtype=np.int64)) % 2**32


@dataclasses.dataclass(frozen=True)
class VerifyResult:
    """A finished verification: ``summary`` (the contents of ``summary.json``) and the folder."""

    summary: dict
    out_dir: Path

    @property
    def fraction_converged(self) -> float:
        return float(self.summary["fraction_converged"])

    @property
    def ci95(self) -> tuple[float, float]:
        """The Wilson 95 % interval of the fraction converged."""
        lo, hi = self.summary["ci95"]
        return float(lo), float(hi)

    @property
    def converged(self) -> int:
        return int(self.summary["converged"])

    @property
    def samples(self) -> int:
        return int(self.summary["samples"])

    @property
    def failing(self) -> list[int]:
        """The indices of the samples that did not converge."""
        return list(self.summary["failing_indices"])


def _scenario_controllers(names: Sequence[str] | None, sc: Scenario) -> dict:
    """``{name: controller}`` for registered names (``"scenario"``: the scenario's own controller)."""
    from vtolpc.analysis.comparison import build_comparison_controller

    if not names:
        return {"scenario": sc.build_controller()}
    names = list(names)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SpecError(f"controller {dup[0]!r} is given twice; name each controller once.", "controllers")
    return {
        name: sc.build_controller() if name == "scenario" else build_comparison_controller(name, sc) for name in names
    }


def plan_verify(
    scenario: str | Scenario,
    sampling: Sampling | None = None,
    *,
    controllers: Sequence[str] | Mapping[str, AbstractController] | None = None,
    config: VerifyConfig | None = None,
    initial: str | Path | InitialConditions | None = None,
) -> VerifyPlan:
    """The plan of verifying ``scenario``: its plant, perturbations (with their seed) and goal.

    Parameters
    ----------
    scenario : str or Scenario
    sampling : Sampling, optional
        How to draw the initial conditions (default :class:`Sampling`); its seed is also the base
        of a perturbed run's per-sample seeds.
    controllers : names or mapping name -> controller, optional
        Registered names (``vtolpc controllers``; ``"scenario"`` is the scenario's own controller)
        or controllers by name; default the scenario's own, named ``scenario``.
    config : VerifyConfig, optional
        Default: the scenario's horizon at 1 ms, digital control at 1 kHz, the default tolerances.
    initial : path of a CSV file or InitialConditions, optional
        Fly these instead of sampling (a ``samples.csv`` of an earlier run reads back).

    Raises
    ------
    SpecError, UnknownScenario, UnknownController
        Bad input, named.
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    sampling = Sampling() if sampling is None else sampling
    if config is None:
        config = VerifyConfig(VerifyConfig().timing.replace(t_final=sc.t_final))
    if isinstance(controllers, Mapping):
        ctls = dict(controllers)
    else:
        ctls = _scenario_controllers(controllers, sc)
    if initial is None:
        ic = sampling.draw(sc)
        describe = {"scenario": sc.name, "sampling": sampling.describe(sc)}
    else:
        ic = initial if isinstance(initial, InitialConditions) else read_initial_csv(initial)
        describe = {"scenario": sc.name, "sampling": {"initial_file": str(initial)}}
    return VerifyPlan(ctls, sc.vehicle, ic, config, sc.perturbations, int(sampling.seed), describe=describe)

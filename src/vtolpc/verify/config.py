"""The settings of a Monte Carlo verification: how each sample flies and when it counts as converged."""

from __future__ import annotations

import dataclasses
import math

from vtolpc.engines.policy import check_engine
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.spec import SpecError, Timing
from vtolpc.validation import check_choice

__all__ = ["VerifyConfig", "PRECISIONS"]

PRECISIONS = ("float64", "float32")


@dataclasses.dataclass(frozen=True)
class VerifyConfig:
    """Settings of a verification run (all but the sampling and the perturbations).

    Parameters
    ----------
    timing : Timing
        How each sample flies (default 30 s at 1 ms, digital control at 1 kHz).
    tolerance : Tolerance
        The position and attitude tolerances and the attitude criterion (``"full"`` or ``"tilt"``).
    t_hold : float
        Both tolerances must hold over the last ``t_hold`` seconds (``<= t_final``).
    chunk : int
        Samples simulated at once (one compiled shape for all chunks).
    precision : ``"float64"`` or ``"float32"``
        The loop's floating-point type (:func:`vtolpc.sim.batch.batch_summaries`).
    engine : ``"auto"``, ``"native"`` or ``"xla"``

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    timing: Timing = Timing(30.0, 1e-3, "digital", 1000.0)
    tolerance: Tolerance = Tolerance()
    t_hold: float = 5.0
    chunk: int = 256
    precision: str = "float64"
    engine: str = "auto"

    def __post_init__(self):
        if not isinstance(self.timing, Timing):
            raise SpecError(f"timing must be a Timing, got {type(self.timing).__name__}.", "timing")
        if not isinstance(self.tolerance, Tolerance):
            raise SpecError(f"tolerance must be a Tolerance, got {type(self.tolerance).__name__}.", "tolerance")
        hold = self.t_hold
        if isinstance(hold, bool) or not (isinstance(hold, (int, float)) and math.isfinite(hold) and hold > 0):
            raise SpecError(f"t_hold must be a finite number > 0, got {hold!r}.", "t_hold")
        if hold > self.timing.t_final:
            raise SpecError(f"t_hold = {hold:g} s must not exceed t_final = {self.timing.t_final:g} s.", "t_hold")
        if isinstance(self.chunk, bool) or not isinstance(self.chunk, int) or self.chunk < 1:
            raise SpecError(f"chunk must be an integer >= 1, got {self.chunk!r}.", "chunk")
        check_choice("precision", self.precision, PRECISIONS)
        check_engine(self.engine)
        object.__setattr__(self, "t_hold", float(hold))

    def replace(self, **changes) -> VerifyConfig:
        """These settings with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The settings as ``manifest.json`` records them."""
        t = self.timing
        return {
            "t_final": t.t_final,
            "dt": t.dt,
            "control": t.control,
            "control_rate": t.control_rate,
            "eps_x": self.tolerance.eps_x,
            "eps_R_deg": self.tolerance.eps_R_deg,
            "t_hold": self.t_hold,
            "chunk": int(self.chunk),
            "precision": self.precision,
            "attitude": self.tolerance.attitude,
            "engine": self.engine,
        }

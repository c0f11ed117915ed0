"""Validated time-stepping settings of a closed-loop run: duration, plant step, control mode and rate."""

from __future__ import annotations

import dataclasses
import math

__all__ = ["SimulationConfig"]


@dataclasses.dataclass(frozen=True)
class SimulationConfig:
    """Validated time-stepping settings (see :func:`simulate`)."""

    t_final: float
    dt: float
    control: str
    control_rate: float | None
    n_steps: int
    substeps: int

    @classmethod
    def make(cls, t_final, dt, control, control_rate):
        for name, val in (("t_final", t_final), ("dt", dt)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {val!r}.")
        n = round(t_final / dt)
        if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, t_final):
            raise ValueError(f"t_final = {t_final:g} s must be a whole number of steps dt = {dt:g} s.")
        if control == "continuous":
            if control_rate is not None:
                raise ValueError("control_rate applies to control='digital' only.")
            return cls(float(t_final), float(dt), control, None, int(n), 1)
        if control != "digital":
            raise ValueError(f"control must be 'continuous' or 'digital', got {control!r}.")
        if control_rate is None:
            raise ValueError("control='digital' needs control_rate (Hz), e.g. 1000.")
        if not (isinstance(control_rate, (int, float)) and math.isfinite(control_rate) and control_rate > 0):
            raise ValueError(f"control_rate must be a finite rate in Hz > 0, got {control_rate!r}.")
        period = 1.0 / control_rate
        sub = round(period / dt)
        if sub < 1 or abs(sub * dt - period) > 1e-9 * period:
            raise ValueError(
                f"dt = {dt:g} s must divide the control period 1/{control_rate:g} Hz = {period:g} s "
                f"(choose dt = {period:g}/k for an integer k)."
            )
        if n % sub:
            raise ValueError(f"t_final = {t_final:g} s must be a whole number of control periods ({period:g} s).")
        return cls(float(t_final), float(dt), control, float(control_rate), int(n), int(sub))

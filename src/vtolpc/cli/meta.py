"""The metadata saved with a run of ``simulate`` and ``figure3``: versions, scenario, parameters and
the controller's modules (eq. 6: position law, extraction, attitude stabiliser) field by field.

The numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import dataclasses

__all__ = ["describe", "run_meta"]


def describe(obj):
    """A JSON-serialisable description of a controller module tree (type and every field)."""
    import equinox as eqx
    import numpy as np

    if isinstance(obj, eqx.Module):
        cls = type(obj)
        name = (
            f"vtolpc.{cls.__qualname__}"
            if cls.__module__.startswith("vtolpc.")
            else f"{cls.__module__}.{cls.__qualname__}"
        )
        out = {"type": name}
        for f in dataclasses.fields(obj):
            out[f.name] = describe(getattr(obj, f.name))
        return out
    if hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        a = np.asarray(obj)
        return a.item() if a.ndim == 0 else a.tolist()
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): describe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [describe(v) for v in obj]
    return repr(obj)


def run_meta(scenario, controller, cfg, law: dict | None = None, hover: dict | None = None) -> dict:
    """The ``meta`` of one run.

    Parameters
    ----------
    scenario : Scenario
        The scenario flown (its plant and nominal vehicle as simulated).
    controller : PositionController
        The composed controller (eq. 6).
    cfg : SimulationConfig
        Duration, step and control mode.
    law : dict, optional
        ``{"pmpc": name, "saturation": name}`` of the position-law options; adds them and the
        plant's and nominal masses to ``parameters``.
    hover : dict, optional
        The hover analysis of :func:`vtolpc.cli.laws.hover_analysis` (its summary line left out).
    """
    import jax

    from vtolpc import __version__

    law_params = {}
    if law is not None:
        nominal = scenario.nominal or scenario.vehicle
        law_params = {
            "pmpc": law["pmpc"],
            "saturation": law["saturation"],
            "mass": float(scenario.vehicle.mass),
            "nominal_mass": float(nominal.mass),
        }
    meta = {
        "vtolpc_version": __version__,
        "jax_version": jax.__version__,
        "command": "simulate",
        "scenario": scenario.to_dict(),
        "parameters": {
            "scenario": scenario.name,
            "t_final": cfg.t_final,
            "dt": cfg.dt,
            "control": cfg.control,
            "control_rate": cfg.control_rate,
            "n_steps": cfg.n_steps,
            **law_params,
        },
        "controller": {
            "pmpc": describe(controller.pmpc),
            "extraction": describe(controller.extraction),
            "attitude": describe(controller.attitude),
            "nominal_vehicle": describe(controller.vehicle),
            "target": describe(controller.target),
        },
    }
    if hover is not None:
        meta["hover_analysis"] = {k: v for k, v in hover.items() if k != "summary"}
    return meta

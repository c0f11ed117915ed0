"""The metadata saved with a run of ``simulate`` and ``figure3``: versions, scenario, parameters and
the controller's modules (eq. 6: position law, extraction, attitude stabiliser) field by field.

The numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

__all__ = ["run_meta"]


def run_meta(scenario, controller, law: dict | None = None, hover: dict | None = None) -> dict:
    """The ``meta`` of one run.

    Parameters
    ----------
    scenario : Scenario
        The scenario flown (its plant, nominal vehicle and timing as simulated).
    controller : AbstractController
        The controller: a composition (eq. 6) is described module by module, another as a whole.
    law : dict, optional
        ``{"pmpc": name, "saturation": name}`` of the position-law options; adds them and the
        plant's and nominal masses to ``parameters``.
    hover : dict, optional
        The hover analysis of :func:`vtolpc.cli.laws.hover_analysis` (its summary line left out).
    """
    import jax

    from vtolpc import __version__
    from vtolpc.control.composition import PositionController
    from vtolpc.describe import describe_module

    law_params = {}
    cfg = scenario.timing
    if law is not None:
        nominal = scenario.nominal_vehicle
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
        "controller": (
            {
                "type": describe_module(controller)["type"],
                "pmpc": describe_module(controller.pmpc),
                "extraction": describe_module(controller.extraction),
                "attitude": describe_module(controller.attitude),
                "nominal_vehicle": describe_module(controller.vehicle),
                "goal": describe_module(controller.goal),
                "target": describe_module(controller.target),
            }
            if isinstance(controller, PositionController)
            else describe_module(controller)
        ),
    }
    if hover is not None:
        meta["hover_analysis"] = {k: v for k, v in hover.items() if k != "summary"}
    return meta

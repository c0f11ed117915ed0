"""vtolpc: modular two-stage position control of underactuated VTOL vehicles.

Implements the controller class of A. Roza and M. Maggiore, "A Class of Position Controllers
for Underactuated VTOL Vehicles", IEEE Trans. Automatic Control 59(9):2580-2585, 2014: an outer
point-mass position controller (class PMPC, Def. 4.1), an attitude extraction map (Def. 4.3) and
an inner attitude stabiliser (class AC, Def. 4.2), composed by eq. (6).

Importing vtolpc computes nothing and changes no JAX setting: every public name is imported on
first use (PEP 562), so ``import vtolpc`` and ``vtolpc --help`` stay fast. See
``docs/architecture.md`` for the package layout.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

_EXPORTS = {
    "ATTITUDE_LAWS": "vtolpc.control.attitude.lee",
    "AbstractAC": "vtolpc.control.attitude.paper",
    "AbstractController": "vtolpc.control.composition",
    "AbstractDisturbance": "vtolpc.model.disturbances",
    "AbstractExtraction": "vtolpc.control.extraction.paper",
    "AbstractPMPC": "vtolpc.control.pmpc.paper",
    "AbstractSaturation": "vtolpc.control.saturation",
    "AuthorityLevel": "vtolpc.control.pmpc.authority",
    "CONTROLLERS": "vtolpc.analysis.compare",
    "ChaturvediAttitude": "vtolpc.control.attitude.paper",
    "ComparisonResult": "vtolpc.analysis.compare",
    "ConstantDisturbance": "vtolpc.model.disturbances",
    "ControlOutput": "vtolpc.control.composition",
    "DaskBackend": "vtolpc.verify.backends",
    "DivergenceBounds": "vtolpc.sim.simulate",
    "E402": "vtolpc.verify.run",
    "EXTRACTION_MAPS": "vtolpc.control.extraction.heading",
    "FIGURE3_CASES": "vtolpc.scenarios.library",
    "FixedHeadingExtraction": "vtolpc.control.extraction.paper",
    "FunctionDisturbance": "vtolpc.model.disturbances",
    "HeadingHoldExtraction": "vtolpc.control.extraction.heading",
    "HoverAuthorityError": "vtolpc.control.pmpc.authority",
    "HoverEquilibrium": "vtolpc.control.pmpc.authority",
    "InitialConditions": "vtolpc.verify.run",
    "LeeAttitude": "vtolpc.control.attitude.lee",
    "LeeGeometricController": "vtolpc.control.baselines",
    "LinearPD": "vtolpc.control.pmpc.pd",
    "LinearZoneSaturation": "vtolpc.control.saturation",
    "MeasurementNoise": "vtolpc.model.disturbances",
    "NestedSaturation": "vtolpc.control.pmpc.paper",
    "NestedSaturationIntegral": "vtolpc.control.pmpc.paper",
    "OutsideClassWarning": "vtolpc.control.pmpc.pd",
    "PMPC_LAWS": "vtolpc.analysis.laws",
    "POSITION_LAWS": "vtolpc.control.pmpc.pd",
    "PX4Cascade": "vtolpc.control.baselines",
    "PositionController": "vtolpc.control.composition",
    "QuadrotorMixer": "vtolpc.model.actuators",
    "QuaternionAttitude": "vtolpc.control.attitude.lee",
    "RandomDisturbance": "vtolpc.model.disturbances",
    "SATURATIONS": "vtolpc.analysis.laws",
    "SCENARIOS": "vtolpc.scenarios.library",
    "SaturatedPD": "vtolpc.control.pmpc.pd",
    "SaturatedPID": "vtolpc.control.pmpc.paper",
    "Scenario": "vtolpc.scenarios.library",
    "ScenarioFileError": "vtolpc.scenarios.toml_file",
    "SimulationDiverged": "vtolpc.sim.simulate",
    "SinusoidalGust": "vtolpc.model.disturbances",
    "State": "vtolpc.model.vehicle",
    "StepDisturbance": "vtolpc.model.disturbances",
    "Sum": "vtolpc.model.disturbances",
    "TanhSaturation": "vtolpc.control.saturation",
    "Target": "vtolpc.model.target",
    "TargetFacingExtraction": "vtolpc.control.extraction.heading",
    "ThreadBackend": "vtolpc.verify.backends",
    "Trajectory": "vtolpc.sim.trajectory",
    "UnknownController": "vtolpc.analysis.compare",
    "UnknownLaw": "vtolpc.analysis.laws",
    "UnknownScenario": "vtolpc.scenarios.library",
    "Vehicle": "vtolpc.model.vehicle",
    "VerifyConfig": "vtolpc.verify.run",
    "batch_summaries": "vtolpc.sim.batch",
    "batch_throughput": "vtolpc.verify.run",
    "build_attitude": "vtolpc.control.attitude.lee",
    "build_comparison_controller": "vtolpc.analysis.compare",
    "build_extraction": "vtolpc.control.extraction.heading",
    "build_pmpc": "vtolpc.analysis.laws",
    "build_position_law": "vtolpc.control.pmpc.pd",
    "build_saturation": "vtolpc.analysis.laws",
    "check_hover_authority": "vtolpc.control.pmpc.authority",
    "check_rotation": "vtolpc.geometry.rotations",
    "compare": "vtolpc.analysis.compare",
    "compare_position_laws": "vtolpc.analysis.laws",
    "comparison_metrics": "vtolpc.analysis.compare",
    "comparison_table": "vtolpc.analysis.compare",
    "compile_feedback": "vtolpc.deploy.feedback",
    "controller_summary": "vtolpc.analysis.compare",
    "exp_so3": "vtolpc.geometry.rotations",
    "extract_attitude": "vtolpc.control.extraction.paper",
    "figure3_trajectories": "vtolpc.scenarios.library",
    "geodesic_angle": "vtolpc.geometry.rotations",
    "get_scenario": "vtolpc.scenarios.library",
    "hat": "vtolpc.geometry.rotations",
    "hover_deficit": "vtolpc.control.pmpc.authority",
    "is_rotation": "vtolpc.geometry.rotations",
    "load_scenario_file": "vtolpc.scenarios.toml_file",
    "log_so3": "vtolpc.geometry.rotations",
    "orthogonality_error": "vtolpc.geometry.rotations",
    "plot_position_error_overlay": "vtolpc.analysis.laws",
    "plot_trajectory": "vtolpc.plots.trajectory",
    "position_law_metrics": "vtolpc.analysis.laws",
    "quaternion_from_rotation": "vtolpc.geometry.rotations",
    "random_rotation": "vtolpc.geometry.rotations",
    "read_initial_csv": "vtolpc.verify.run",
    "read_samples_csv": "vtolpc.plots.verify",
    "reference_jet": "vtolpc.control.composition",
    "rigid_body_rates": "vtolpc.model.vehicle",
    "rotation_from_quaternion": "vtolpc.geometry.rotations",
    "rotation_from_rpy": "vtolpc.geometry.rotations",
    "rpy_from_rotation": "vtolpc.geometry.rotations",
    "run_verify": "vtolpc.verify.run",
    "sample_initial_conditions": "vtolpc.verify.run",
    "scenario_names": "vtolpc.scenarios.library",
    "scenario_toml": "vtolpc.scenarios.toml_file",
    "settling_time": "vtolpc.analysis.laws",
    "simulate": "vtolpc.sim.simulate",
    "simulate_position_laws": "vtolpc.analysis.laws",
    "vee": "vtolpc.geometry.rotations",
    "wilson_interval": "vtolpc.verify.run",
    "write_comparison": "vtolpc.analysis.compare",
    "write_figure3": "vtolpc.plots.trajectory",
    "write_verify_plots": "vtolpc.plots.verify",
    # references as functions of time (docs/references.md)
    "AbstractReference": "vtolpc.references.base",
    "ReferenceJet": "vtolpc.references.base",
    "SetPoint": "vtolpc.references.points",
    "Line": "vtolpc.references.points",
    "Circle": "vtolpc.references.orbits",
    "Ellipse": "vtolpc.references.orbits",
    "Lemniscate": "vtolpc.references.orbits",
    "Helix": "vtolpc.references.orbits",
    "SmoothStep": "vtolpc.references.smoothstep",
    "MinimumSnap": "vtolpc.references.minimum_snap",
    "AbstractHeading": "vtolpc.references.heading",
    "ConstantHeading": "vtolpc.references.heading",
    "VelocityHeading": "vtolpc.references.heading",
    "required_acceleration": "vtolpc.references.authority",
    "check_tracking_authority": "vtolpc.references.authority",
    "TrackingAuthorityError": "vtolpc.references.authority",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:
    from vtolpc.analysis.compare import CONTROLLERS, ComparisonResult, UnknownController, build_comparison_controller, compare, comparison_metrics, comparison_table, controller_summary, write_comparison
    from vtolpc.analysis.laws import PMPC_LAWS, SATURATIONS, UnknownLaw, build_pmpc, build_saturation, compare_position_laws, plot_position_error_overlay, position_law_metrics, settling_time, simulate_position_laws
    from vtolpc.control.attitude.lee import ATTITUDE_LAWS, LeeAttitude, QuaternionAttitude, build_attitude
    from vtolpc.control.attitude.paper import AbstractAC, ChaturvediAttitude
    from vtolpc.control.baselines import LeeGeometricController, PX4Cascade
    from vtolpc.control.composition import AbstractController, ControlOutput, PositionController, reference_jet
    from vtolpc.control.extraction.heading import EXTRACTION_MAPS, HeadingHoldExtraction, TargetFacingExtraction, build_extraction
    from vtolpc.control.extraction.paper import AbstractExtraction, FixedHeadingExtraction, extract_attitude
    from vtolpc.control.pmpc.authority import AuthorityLevel, HoverAuthorityError, HoverEquilibrium, check_hover_authority, hover_deficit
    from vtolpc.control.pmpc.paper import AbstractPMPC, NestedSaturation, NestedSaturationIntegral, SaturatedPID
    from vtolpc.control.pmpc.pd import LinearPD, OutsideClassWarning, POSITION_LAWS, SaturatedPD, build_position_law
    from vtolpc.control.saturation import AbstractSaturation, LinearZoneSaturation, TanhSaturation
    from vtolpc.deploy.feedback import compile_feedback
    from vtolpc.geometry.rotations import check_rotation, exp_so3, geodesic_angle, hat, is_rotation, log_so3, orthogonality_error, quaternion_from_rotation, random_rotation, rotation_from_quaternion, rotation_from_rpy, rpy_from_rotation, vee
    from vtolpc.model.actuators import QuadrotorMixer
    from vtolpc.model.disturbances import AbstractDisturbance, ConstantDisturbance, FunctionDisturbance, MeasurementNoise, RandomDisturbance, SinusoidalGust, StepDisturbance, Sum
    from vtolpc.model.target import Target
    from vtolpc.model.vehicle import State, Vehicle, rigid_body_rates
    from vtolpc.plots.trajectory import plot_trajectory, write_figure3
    from vtolpc.plots.verify import read_samples_csv, write_verify_plots
    from vtolpc.scenarios.library import FIGURE3_CASES, SCENARIOS, Scenario, UnknownScenario, figure3_trajectories, get_scenario, scenario_names
    from vtolpc.scenarios.toml_file import ScenarioFileError, load_scenario_file, scenario_toml
    from vtolpc.sim.batch import batch_summaries
    from vtolpc.sim.simulate import DivergenceBounds, SimulationDiverged, simulate
    from vtolpc.sim.trajectory import Trajectory
    from vtolpc.verify.backends import DaskBackend, ThreadBackend
    from vtolpc.verify.run import E402, InitialConditions, VerifyConfig, batch_throughput, read_initial_csv, run_verify, sample_initial_conditions, wilson_interval


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'vtolpc' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])

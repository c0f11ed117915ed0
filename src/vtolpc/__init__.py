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
    "AbstractEstimator": "vtolpc.estimation",
    "PassThrough": "vtolpc.estimation",
    "ComplementaryFilter": "vtolpc.estimation",
    "PositionKalmanFilter": "vtolpc.estimation",
    "Observer": "vtolpc.estimation",
    "Sensors": "vtolpc.model.sensors",
    "Gyroscope": "vtolpc.model.sensors",
    "Accelerometer": "vtolpc.model.sensors",
    "Magnetometer": "vtolpc.model.sensors",
    "PositionSensor": "vtolpc.model.sensors",
    "plot_estimation_errors": "vtolpc.plots",
    "estimator_monte_carlo": "vtolpc.verify.estimation",
    "sample_wrong_estimates": "vtolpc.verify.estimation",
    "ATTITUDE_LAWS": "vtolpc.control",
    "AbstractAC": "vtolpc.control",
    "AbstractController": "vtolpc.control",
    "AbstractDisturbance": "vtolpc.model",
    "AbstractExtraction": "vtolpc.control",
    "AbstractPMPC": "vtolpc.control",
    "AbstractSaturation": "vtolpc.control",
    "AuthorityLevel": "vtolpc.control",
    "CONTROLLERS": "vtolpc.control",
    "ChaturvediAttitude": "vtolpc.control",
    "ComparisonResult": "vtolpc.analysis",
    "ConstantDisturbance": "vtolpc.model",
    "ControlOutput": "vtolpc.control",
    "ControllerSpec": "vtolpc.control",
    "DaskBackend": "vtolpc.verify.backends",
    "DivergenceBounds": "vtolpc.sim",
    "Timing": "vtolpc.sim",
    "Perturbations": "vtolpc.sim",
    "Tolerance": "vtolpc.sim",
    "SpecError": "vtolpc.sim",
    "BatchStart": "vtolpc.sim",
    "ControllerState": "vtolpc.control",
    "AbstractGoal": "vtolpc.control",
    "HoldSetPoint": "vtolpc.control",
    "TrackReference": "vtolpc.control",
    "FollowPath": "vtolpc.control",
    "reference_initial_state": "vtolpc.control",
    "EXTRACTION_MAPS": "vtolpc.control",
    "FIGURE3_CASES": "vtolpc.scenarios",
    "FixedHeadingExtraction": "vtolpc.control",
    "FunctionDisturbance": "vtolpc.model",
    "HeadingHoldExtraction": "vtolpc.control",
    "HoverAuthorityError": "vtolpc.control",
    "HoverEquilibrium": "vtolpc.control",
    "InitialConditions": "vtolpc.verify.sampling",
    "LeeAttitude": "vtolpc.control",
    "AbstractHybridAC": "vtolpc.control",
    "SynergisticAttitude": "vtolpc.control",
    "HystereticQuaternionAttitude": "vtolpc.control",
    "LeeGeometricController": "vtolpc.control",
    "LinearPD": "vtolpc.control",
    "LinearZoneSaturation": "vtolpc.control",
    "MeasurementNoise": "vtolpc.model",
    "NestedSaturation": "vtolpc.control",
    "NestedSaturationIntegral": "vtolpc.control",
    "OutsideClassWarning": "vtolpc.control",
    "PMPC_LAWS": "vtolpc.control",
    "POSITION_LAWS": "vtolpc.control",
    "PX4Cascade": "vtolpc.control",
    "PositionController": "vtolpc.control",
    "PositionLaw": "vtolpc.control",
    "QuadrotorMixer": "vtolpc.model",
    "QuaternionAttitude": "vtolpc.control",
    "RandomDisturbance": "vtolpc.model",
    "SATURATIONS": "vtolpc.control",
    "SCENARIOS": "vtolpc.scenarios",
    "SaturatedPD": "vtolpc.control",
    "SaturatedPID": "vtolpc.control",
    "Scenario": "vtolpc.scenarios",
    "ScenarioFileError": "vtolpc.scenarios",
    "SimulationDiverged": "vtolpc.sim",
    "SinusoidalGust": "vtolpc.model",
    "State": "vtolpc.model",
    "StepDisturbance": "vtolpc.model",
    "Sum": "vtolpc.model",
    "TanhSaturation": "vtolpc.control",
    "Target": "vtolpc.model",
    "TargetFacingExtraction": "vtolpc.control",
    "ThreadBackend": "vtolpc.verify.backends",
    "Trajectory": "vtolpc.sim",
    "UnknownController": "vtolpc.control",
    "UnknownLaw": "vtolpc.control",
    "UnknownScenario": "vtolpc.scenarios",
    "Vehicle": "vtolpc.model",
    "VerifyConfig": "vtolpc.verify.config",
    "VerifyPlan": "vtolpc.verify.plan",
    "VerifyResult": "vtolpc.verify.plan",
    "Sampling": "vtolpc.verify.plan",
    "plan_verify": "vtolpc.verify.plan",
    "Workload": "vtolpc.verify.throughput",
    "batch_summaries": "vtolpc.sim",
    "batch_throughput": "vtolpc.verify.throughput",
    "interleaved_throughput": "vtolpc.verify.throughput",
    "build_attitude": "vtolpc.control",
    "build_comparison_controller": "vtolpc.analysis",
    "build_controller": "vtolpc.control",
    "build_extraction": "vtolpc.control",
    "build_pmpc": "vtolpc.control",
    "build_position_law": "vtolpc.control",
    "build_saturation": "vtolpc.control",
    "check_hover_authority": "vtolpc.control",
    "check_rotation": "vtolpc.geometry",
    "compare": "vtolpc.analysis",
    "compare_position_laws": "vtolpc.analysis",
    "comparison_metrics": "vtolpc.analysis",
    "comparison_table": "vtolpc.analysis",
    "compile_feedback": "vtolpc.deploy",
    "export_c": "vtolpc.deploy",
    "CompiledExport": "vtolpc.deploy",
    "ExportedController": "vtolpc.deploy",
    "controller_summary": "vtolpc.control",
    "exp_so3": "vtolpc.geometry",
    "extract_attitude": "vtolpc.control",
    "figure3_trajectories": "vtolpc.scenarios",
    "geodesic_angle": "vtolpc.geometry",
    "get_scenario": "vtolpc.scenarios",
    "hat": "vtolpc.geometry",
    "hover_deficit": "vtolpc.control",
    "is_rotation": "vtolpc.geometry",
    "load_scenario_file": "vtolpc.scenarios",
    "log_so3": "vtolpc.geometry",
    "orthogonality_error": "vtolpc.geometry",
    "plot_position_error_overlay": "vtolpc.plots",
    "plot_trajectory": "vtolpc.plots",
    "position_law_metrics": "vtolpc.analysis",
    "quaternion_from_rotation": "vtolpc.geometry",
    "random_rotation": "vtolpc.geometry",
    "read_initial_csv": "vtolpc.verify.sampling",
    "read_samples_csv": "vtolpc.plots",
    "reference_jet": "vtolpc.control",
    "rigid_body_rates": "vtolpc.model",
    "rotation_from_quaternion": "vtolpc.geometry",
    "rotation_from_rpy": "vtolpc.geometry",
    "rpy_from_rotation": "vtolpc.geometry",
    "run_verify": "vtolpc.verify.run",
    "sample_initial_conditions": "vtolpc.verify.sampling",
    "scenario_names": "vtolpc.scenarios",
    "scenario_toml": "vtolpc.scenarios",
    "settling_time": "vtolpc.analysis",
    "simulate": "vtolpc.sim",
    "simulate_position_laws": "vtolpc.analysis",
    "vee": "vtolpc.geometry",
    "wilson_interval": "vtolpc.verify.statistics",
    "write_comparison": "vtolpc.analysis",
    "write_figure3": "vtolpc.plots",
    "write_verify_plots": "vtolpc.plots",
    "write_verify_report": "vtolpc.plots",
    "write_comparison_figures": "vtolpc.plots",
    "plot_comparison": "vtolpc.plots",
    # references as functions of time (docs/references.md)
    "AbstractReference": "vtolpc.references",
    "ReferenceJet": "vtolpc.references",
    "SetPoint": "vtolpc.references",
    "Line": "vtolpc.references",
    "Circle": "vtolpc.references",
    "Ellipse": "vtolpc.references",
    "Lemniscate": "vtolpc.references",
    "Helix": "vtolpc.references",
    "SmoothStep": "vtolpc.references",
    "MinimumSnap": "vtolpc.references",
    "AbstractHeading": "vtolpc.references",
    "ConstantHeading": "vtolpc.references",
    "VelocityHeading": "vtolpc.references",
    "required_acceleration": "vtolpc.control.pmpc.tracking_authority",
    "check_tracking_authority": "vtolpc.control.pmpc.tracking_authority",
    "TrackingAuthorityError": "vtolpc.control.pmpc.tracking_authority",
    # real flight logs (docs/how-to/flight-logs.md)
    "FlightLog": "vtolpc.flightlogs",
    "FlightLogError": "vtolpc.flightlogs",
    "load_flight_log": "vtolpc.flightlogs",
    "CrazyflieLee": "vtolpc.control.lee_firmware",
    "SampledReference": "vtolpc.references.sampled",
    "crazyflie_vehicle": "vtolpc.model.presets",
    "crazyflie_mixer": "vtolpc.model.presets",
    # gain tuning (docs/how-to/tune.md)
    "tune": "vtolpc.tuning",
    "TuneSettings": "vtolpc.tuning",
    "TuneResult": "vtolpc.tuning",
    "controller_gains": "vtolpc.tuning",
    "cma_es": "vtolpc.tuning",
    "TunePlan": "vtolpc.tuning",
    "TuneStudy": "vtolpc.tuning",
    "plan_tuning": "vtolpc.tuning",
    "run_tuning": "vtolpc.tuning",
    "heading_rotation": "vtolpc.geometry",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # the names of _EXPORTS for type checkers and editors (a test checks they agree)
    from vtolpc.analysis import (
        ComparisonResult,
        build_comparison_controller,
        compare,
        compare_position_laws,
        comparison_metrics,
        comparison_table,
        position_law_metrics,
        settling_time,
        simulate_position_laws,
        write_comparison,
    )
    from vtolpc.control import (
        ATTITUDE_LAWS,
        CONTROLLERS,
        EXTRACTION_MAPS,
        PMPC_LAWS,
        POSITION_LAWS,
        SATURATIONS,
        AbstractAC,
        AbstractController,
        AbstractExtraction,
        AbstractGoal,
        AbstractHybridAC,
        AbstractPMPC,
        AbstractSaturation,
        AuthorityLevel,
        ChaturvediAttitude,
        ControllerSpec,
        ControllerState,
        ControlOutput,
        FixedHeadingExtraction,
        FollowPath,
        HeadingHoldExtraction,
        HoldSetPoint,
        HoverAuthorityError,
        HoverEquilibrium,
        HystereticQuaternionAttitude,
        LeeAttitude,
        LeeGeometricController,
        LinearPD,
        LinearZoneSaturation,
        NestedSaturation,
        NestedSaturationIntegral,
        OutsideClassWarning,
        PositionController,
        PositionLaw,
        PX4Cascade,
        QuaternionAttitude,
        SaturatedPD,
        SaturatedPID,
        SynergisticAttitude,
        TanhSaturation,
        TargetFacingExtraction,
        TrackReference,
        UnknownController,
        UnknownLaw,
        build_attitude,
        build_controller,
        build_extraction,
        build_pmpc,
        build_position_law,
        build_saturation,
        check_hover_authority,
        controller_summary,
        extract_attitude,
        hover_deficit,
        reference_initial_state,
        reference_jet,
    )
    from vtolpc.control.lee_firmware import (
        CrazyflieLee,
    )
    from vtolpc.control.pmpc.tracking_authority import (
        TrackingAuthorityError,
        check_tracking_authority,
        required_acceleration,
    )
    from vtolpc.deploy import (
        CompiledExport,
        ExportedController,
        compile_feedback,
        export_c,
    )
    from vtolpc.estimation import (
        AbstractEstimator,
        ComplementaryFilter,
        Observer,
        PassThrough,
        PositionKalmanFilter,
    )
    from vtolpc.flightlogs import (
        FlightLog,
        FlightLogError,
        load_flight_log,
    )
    from vtolpc.geometry import (
        check_rotation,
        exp_so3,
        geodesic_angle,
        hat,
        heading_rotation,
        is_rotation,
        log_so3,
        orthogonality_error,
        quaternion_from_rotation,
        random_rotation,
        rotation_from_quaternion,
        rotation_from_rpy,
        rpy_from_rotation,
        vee,
    )
    from vtolpc.model import (
        AbstractDisturbance,
        ConstantDisturbance,
        FunctionDisturbance,
        MeasurementNoise,
        QuadrotorMixer,
        RandomDisturbance,
        SinusoidalGust,
        State,
        StepDisturbance,
        Sum,
        Target,
        Vehicle,
        rigid_body_rates,
    )
    from vtolpc.model.presets import (
        crazyflie_mixer,
        crazyflie_vehicle,
    )
    from vtolpc.model.sensors import (
        Accelerometer,
        Gyroscope,
        Magnetometer,
        PositionSensor,
        Sensors,
    )
    from vtolpc.plots import (
        plot_comparison,
        plot_estimation_errors,
        plot_position_error_overlay,
        plot_trajectory,
        read_samples_csv,
        write_comparison_figures,
        write_figure3,
        write_verify_plots,
        write_verify_report,
    )
    from vtolpc.references import (
        AbstractHeading,
        AbstractReference,
        Circle,
        ConstantHeading,
        Ellipse,
        Helix,
        Lemniscate,
        Line,
        MinimumSnap,
        ReferenceJet,
        SetPoint,
        SmoothStep,
        VelocityHeading,
    )
    from vtolpc.references.sampled import (
        SampledReference,
    )
    from vtolpc.scenarios import (
        FIGURE3_CASES,
        SCENARIOS,
        Scenario,
        ScenarioFileError,
        UnknownScenario,
        figure3_trajectories,
        get_scenario,
        load_scenario_file,
        scenario_names,
        scenario_toml,
    )
    from vtolpc.sim import (
        BatchStart,
        DivergenceBounds,
        Perturbations,
        SimulationDiverged,
        SpecError,
        Timing,
        Tolerance,
        Trajectory,
        batch_summaries,
        simulate,
    )
    from vtolpc.tuning import (
        TunePlan,
        TuneResult,
        TuneSettings,
        TuneStudy,
        cma_es,
        controller_gains,
        plan_tuning,
        run_tuning,
        tune,
    )
    from vtolpc.verify.backends import (
        DaskBackend,
        ThreadBackend,
    )
    from vtolpc.verify.config import (
        VerifyConfig,
    )
    from vtolpc.verify.estimation import (
        estimator_monte_carlo,
        sample_wrong_estimates,
    )
    from vtolpc.verify.plan import (
        Sampling,
        VerifyPlan,
        VerifyResult,
        plan_verify,
    )
    from vtolpc.verify.run import (
        run_verify,
    )
    from vtolpc.verify.sampling import (
        InitialConditions,
        read_initial_csv,
        sample_initial_conditions,
    )
    from vtolpc.verify.statistics import (
        wilson_interval,
    )
    from vtolpc.verify.throughput import (
        Workload,
        batch_throughput,
        interleaved_throughput,
    )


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

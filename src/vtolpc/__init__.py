"""vtolpc: modular two-stage position control of underactuated VTOL vehicles.

Implements the controller class of A. Roza and M. Maggiore, "A Class of Position Controllers
for Underactuated VTOL Vehicles", IEEE Trans. Automatic Control 59(9):2580-2585, 2014: an outer
point-mass position controller (class PMPC, Def. 4.1), an attitude extraction map (Def. 4.3) and
an inner attitude stabiliser (class AC, Def. 4.2), composed by eq. (6).

Importing vtolpc turns on JAX's float64 mode (``jax_enable_x64``): the controller's
derivatives and the accuracy targets of the simulator need double precision. It also turns off
asynchronous dispatch on the CPU (``jax_cpu_enable_async_dispatch``), which makes single
controller calls from Python about three times faster; ``VTOLPC_CPU_ASYNC_DISPATCH=1`` keeps it.
"""

import os as _os

import jax as _jax

_jax.config.update("jax_enable_x64", True)
# Synchronous dispatch on the CPU: one controller evaluation called from Python costs ~40 us instead
# of ~120 us (the hand-off to JAX's dispatch thread dominates such small computations). Set
# VTOLPC_CPU_ASYNC_DISPATCH=1 to keep JAX's default.
if _os.environ.get("VTOLPC_CPU_ASYNC_DISPATCH", "0") != "1":
    _jax.config.update("jax_cpu_enable_async_dispatch", False)

from ._attitude import AbstractAC, ChaturvediAttitude  # noqa: E402
from ._authority import (  # noqa: E402
    AuthorityLevel,
    HoverAuthorityError,
    HoverEquilibrium,
    check_hover_authority,
    hover_deficit,
)
from ._controller import AbstractController, ControlOutput, PositionController, compile_feedback, reference_jet  # noqa: E402
from ._extraction import AbstractExtraction, FixedHeadingExtraction, extract_attitude  # noqa: E402
from ._pmpc import AbstractPMPC, NestedSaturation, NestedSaturationIntegral, SaturatedPID  # noqa: E402
from ._rotations import (  # noqa: E402
    check_rotation,
    exp_so3,
    geodesic_angle,
    hat,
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
from ._saturation import AbstractSaturation, LinearZoneSaturation, TanhSaturation  # noqa: E402
from ._laws import (  # noqa: E402
    PMPC_LAWS,
    SATURATIONS,
    UnknownLaw,
    build_pmpc,
    build_saturation,
    compare_position_laws,
    plot_position_error_overlay,
    position_law_metrics,
    settling_time,
    simulate_position_laws,
)
from ._actuators import QuadrotorMixer  # noqa: E402
from ._disturbances import (  # noqa: E402
    AbstractDisturbance,
    ConstantDisturbance,
    FunctionDisturbance,
    MeasurementNoise,
    RandomDisturbance,
    SinusoidalGust,
    StepDisturbance,
    Sum,
)
from ._scenarios import (  # noqa: E402
    FIGURE3_CASES,
    SCENARIOS,
    Scenario,
    UnknownScenario,
    figure3_trajectories,
    get_scenario,
    scenario_names,
)
from ._attitude_laws import ATTITUDE_LAWS, LeeAttitude, QuaternionAttitude, build_attitude  # noqa: E402
from ._baselines import LeeGeometricController, PX4Cascade  # noqa: E402
from ._compare import (  # noqa: E402
    CONTROLLERS,
    ComparisonResult,
    UnknownController,
    build_comparison_controller,
    compare,
    comparison_metrics,
    comparison_table,
    controller_summary,
    write_comparison,
)
from ._extraction_laws import EXTRACTION_MAPS, HeadingHoldExtraction, TargetFacingExtraction, build_extraction  # noqa: E402
from ._pmpc_laws import POSITION_LAWS, LinearPD, OutsideClassWarning, SaturatedPD, build_position_law  # noqa: E402
from ._simulate import DivergenceBounds, SimulationDiverged, simulate  # noqa: E402
from ._batch import batch_summaries  # noqa: E402
from ._distributed import DaskBackend, ThreadBackend  # noqa: E402
from ._verify import (  # noqa: E402
    InitialConditions,
    VerifyConfig,
    batch_throughput,
    read_initial_csv,
    run_verify,
    sample_initial_conditions,
    wilson_interval,
)
from ._target import Target  # noqa: E402
from ._trajectory import Trajectory  # noqa: E402
from ._vehicle import State, Vehicle, rigid_body_rates  # noqa: E402

__version__ = "0.1.0"

_LAZY = {
    "write_verify_plots": "._verify_plots",
    "read_samples_csv": "._verify_plots",
    "write_figure3": "._plots",
    "plot_trajectory": "._plots",
    "load_scenario_file": "._scenario_file",
    "scenario_toml": "._scenario_file",
    "ScenarioFileError": "._scenario_file",
}


def __getattr__(name):
    # Plotting pulls in Matplotlib; import it only when asked for.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'vtolpc' has no attribute {name!r}")


__all__ = [
    "DaskBackend",
    "ThreadBackend",
    "write_verify_plots",
    "read_samples_csv",
    "InitialConditions",
    "VerifyConfig",
    "batch_summaries",
    "batch_throughput",
    "read_initial_csv",
    "run_verify",
    "sample_initial_conditions",
    "wilson_interval",
    "ATTITUDE_LAWS",
    "LeeAttitude",
    "QuaternionAttitude",
    "build_attitude",
    "LeeGeometricController",
    "PX4Cascade",
    "CONTROLLERS",
    "ComparisonResult",
    "UnknownController",
    "build_comparison_controller",
    "compare",
    "comparison_metrics",
    "comparison_table",
    "controller_summary",
    "write_comparison",
    "EXTRACTION_MAPS",
    "TargetFacingExtraction",
    "HeadingHoldExtraction",
    "build_extraction",
    "POSITION_LAWS",
    "LinearPD",
    "OutsideClassWarning",
    "SaturatedPD",
    "build_position_law",
    "AbstractDisturbance",
    "ConstantDisturbance",
    "FunctionDisturbance",
    "MeasurementNoise",
    "RandomDisturbance",
    "SinusoidalGust",
    "StepDisturbance",
    "Sum",
    "QuadrotorMixer",
    "FIGURE3_CASES",
    "figure3_trajectories",
    "load_scenario_file",
    "scenario_toml",
    "ScenarioFileError",
    "AuthorityLevel",
    "HoverAuthorityError",
    "HoverEquilibrium",
    "check_hover_authority",
    "hover_deficit",
    "NestedSaturationIntegral",
    "SaturatedPID",
    "LinearZoneSaturation",
    "PMPC_LAWS",
    "SATURATIONS",
    "UnknownLaw",
    "build_pmpc",
    "build_saturation",
    "compare_position_laws",
    "plot_position_error_overlay",
    "position_law_metrics",
    "settling_time",
    "simulate_position_laws",
    "AbstractAC",
    "AbstractController",
    "AbstractExtraction",
    "AbstractPMPC",
    "AbstractSaturation",
    "ChaturvediAttitude",
    "SCENARIOS",
    "Scenario",
    "UnknownScenario",
    "get_scenario",
    "scenario_names",
    "ControlOutput",
    "DivergenceBounds",
    "FixedHeadingExtraction",
    "NestedSaturation",
    "PositionController",
    "SimulationDiverged",
    "State",
    "Target",
    "TanhSaturation",
    "Trajectory",
    "Vehicle",
    "check_rotation",
    "compile_feedback",
    "exp_so3",
    "extract_attitude",
    "geodesic_angle",
    "hat",
    "is_rotation",
    "log_so3",
    "orthogonality_error",
    "plot_trajectory",
    "quaternion_from_rotation",
    "random_rotation",
    "reference_jet",
    "rigid_body_rates",
    "rotation_from_quaternion",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "simulate",
    "vee",
    "write_figure3",
]

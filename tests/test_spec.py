"""The run specification: one ``Timing`` and one ``Perturbations``, validated when they are made,
a refused value naming its field; the public names of the package, one list.

* ``Timing`` accepts exactly the horizons that are whole numbers of plant steps (and of control
  periods, digitally) and derives the step counts; every refusal is a ``SpecError`` whose
  ``field`` is the offending one, which the command line turns into its option's name without
  rewording the library's message.
* ``Perturbations`` checks types and combinations at construction (an estimator without sensors,
  noise with an estimator), folds the no-ops (a zero noise model, the pass-through estimator) and
  checks what needs the timing (a delay needs digital control) in ``check``.
* ``vtolpc.__init__`` lists every public name once (``_EXPORTS``); the ``TYPE_CHECKING`` imports
  for type checkers are generated from it and must agree with it.
"""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc as v
from vtolpc.cli.errors import OPTIONS, spec_error


@given(st.integers(1, 10_000), st.sampled_from([1e-3, 2e-3, 5e-3, 0.01]))
def test_a_whole_number_of_steps_is_a_timing(n, dt):
    timing = v.Timing(n * dt, dt)
    assert timing.n_steps == n and timing.substeps == 1 and not timing.digital


@given(st.integers(1, 400), st.sampled_from([(1e-3, 1000.0, 1), (1e-3, 500.0, 2), (1e-3, 250.0, 4), (5e-4, 100.0, 20)]))
def test_a_digital_timing_counts_its_plant_steps_per_period(periods, case):
    dt, rate, sub = case
    timing = v.Timing(periods * sub * dt, dt, "digital", rate)
    assert timing.substeps == sub and timing.n_steps == periods * sub


@pytest.mark.parametrize(
    ("args", "field", "words"),
    [
        ((0.0, 1e-3), "t_final", "t_final must be a finite number of seconds > 0"),
        ((1.0, float("nan")), "dt", "dt must be a finite number of seconds > 0"),
        ((1.0, True), "dt", "dt must be a finite number of seconds > 0"),
        ((1.0005, 1e-3), "t_final", "must be a whole number of steps"),
        ((1.0, 1e-3, "sampled"), "control", "control must be 'continuous' or 'digital'"),
        ((1.0, 1e-3, "continuous", 500.0), "control_rate", "control_rate applies to control='digital' only"),
        ((1.0, 1e-3, "digital"), "control_rate", "control='digital' needs control_rate"),
        ((1.0, 1e-3, "digital", -5.0), "control_rate", "control_rate must be a finite rate in Hz > 0"),
        ((0.9, 3e-3, "digital", 500.0), "dt", "must divide the control period"),
        ((1.001, 1e-3, "digital", 500.0), "t_final", "whole number of control periods"),
    ],
)
def test_a_bad_timing_names_its_field(args, field, words):
    with pytest.raises(v.SpecError, match=words) as err:
        v.Timing(*args)
    assert err.value.field == field and isinstance(err.value, ValueError)


def test_timing_replace_validates_again():
    timing = v.Timing(2.0, 1e-3, "digital", 500.0)
    assert timing.replace(t_final=4.0).n_steps == 4000
    with pytest.raises(v.SpecError) as err:
        timing.replace(dt=8e-4)  # 2500 steps, but 2.5 of them per control period
    assert err.value.field == "dt"
    assert timing.to_dict() == {
        "t_final": 2.0,
        "dt": 1e-3,
        "control": "digital",
        "control_rate": 500.0,
        "n_steps": 2000,
        "substeps": 2,
    }


def test_perturbations_fold_the_no_ops_and_refuse_what_cannot_run():
    assert not v.Perturbations().perturbed
    quiet = v.Perturbations(measurement=v.MeasurementNoise(), estimator=v.PassThrough())
    assert quiet.measurement is None and quiet.estimator is None and not quiet.perturbed
    observed = v.get_scenario("paper-case1-observer").perturbations
    with pytest.raises(v.SpecError, match="estimator needs sensors") as err:
        v.Perturbations(estimator=observed.estimator)
    assert err.value.field == "sensors"
    with pytest.raises(v.SpecError, match="measurement noise and an estimator exclude each other") as err:
        observed.replace(measurement=v.MeasurementNoise(gyro_bound=0.1))
    assert err.value.field == "measurement"
    assert v.Perturbations(sensors=observed.sensors).sensors is None  # nothing reads them
    with pytest.raises(v.SpecError, match="disturbance must be an AbstractDisturbance, got str") as err:
        v.Perturbations(disturbance="wind")
    assert err.value.field == "disturbance"
    with pytest.raises(v.SpecError, match="delay must be True or False") as err:
        v.Perturbations(delay=1)
    delayed = v.Perturbations(delay=True)
    with pytest.raises(v.SpecError, match="applies to control='digital' only") as err:
        delayed.check(v.Timing(1.0, 1e-3))
    assert err.value.field == "delay"
    assert delayed.check(v.Timing(1.0, 1e-3, "digital", 500.0)) is None


def test_simulate_refuses_a_state_of_another_structure():
    """``z0`` must have the controller's parts with their shapes: a state of another controller
    (here without the integral law's 3 entries) is refused naming ``z0``."""
    sc = v.get_scenario("mass-mismatch")
    ctl = sc.build_controller(pmpc=v.NestedSaturationIntegral())
    other = sc.build_controller().initial_state()
    with pytest.raises(v.SpecError, match="z0 must have the parts") as err:
        v.simulate(ctl, sc.initial, v.Timing(0.01, 1e-3), z0=other, engine="xla")
    assert err.value.field == "z0"


@pytest.mark.parametrize("field", ["dt", "control_rate", "t_final", "delay", "engine"])
def test_the_command_line_names_the_option_in_front_of_the_library_message(field):
    exc = v.SpecError("the library's own words, not reworded", field)
    err = spec_error(exc)
    assert str(err) == f"{OPTIONS[field]}: the library's own words, not reworded" and err.code == 2
    assert str(spec_error(v.SpecError("no option here", "nowhere"))) == "no option here"


def test_the_type_checking_imports_are_the_public_names():
    """Every name of ``_EXPORTS`` is imported under ``TYPE_CHECKING`` from the module it maps to,
    and nothing else is: the two cannot drift apart."""
    path = pathlib.Path(v.__file__)
    tree = ast.parse(path.read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", None) == "TYPE_CHECKING")
    imported = {
        (alias.name, node.module) for node in block.body if isinstance(node, ast.ImportFrom) for alias in node.names
    }
    from vtolpc import _EXPORTS

    assert imported == {(name, module) for name, module in _EXPORTS.items()}
    for name in _EXPORTS:  # and each resolves
        assert getattr(v, name) is not None


def test_one_list_of_engine_names():
    """The engines' names are defined once; the batch, the verify settings and the command line
    take theirs from it."""
    import vtolpc.engines as engines
    from vtolpc.verify.config import VerifyConfig

    assert engines.ENGINES == ("auto", "native", "xla")
    for bad in ("cuda", "Native"):
        with pytest.raises(v.SpecError, match="engine must be one of 'auto', 'native', 'xla'") as err:
            VerifyConfig(engine=bad)
        assert err.value.field == "engine"
    np.testing.assert_equal(sorted(engines.ENGINES), ["auto", "native", "xla"])

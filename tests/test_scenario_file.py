"""TOML scenario files: round trip of every built-in scenario, rejection of malformed files
naming the field, the CLI helper functions and the disturbed scenario's definition."""

from __future__ import annotations

import numpy as np
import pytest

import vtolpc as v
import vtolpc.cli.config as _cli_config
import vtolpc.scenarios.library as library_module
from vtolpc.describe import describe_module
from vtolpc.scenarios.library import TRACKING_SCENARIOS
from vtolpc.scenarios.toml_file import parse_scenario_toml


@pytest.mark.parametrize("name", [n for n in v.scenario_names() if n not in TRACKING_SCENARIOS])
def test_example_file_round_trips(name, tmp_path):
    text = v.scenario_toml(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    sc = v.load_scenario_file(path)
    ref = v.get_scenario(name)
    assert sc.to_dict() == ref.to_dict()
    assert sc.t_final == ref.t_final
    for k in ("disturbance", "measurement", "sensors", "estimator", "actuator"):
        assert describe_module(getattr(sc.perturbations, k)) == describe_module(getattr(ref.perturbations, k)), k
    # the file's [simulation] table is the scenario's timing, seed and delay
    assert (sc.timing.t_final, sc.timing.dt, sc.timing.control, sc.timing.control_rate) == (
        ref.t_final,
        1e-3,
        "continuous",
        None,
    )
    assert sc.seed == 0 and sc.perturbations.delay is False
    assert "#" in text  # documented


def test_disturbed_scenario_matches_spec(monkeypatch):
    sc = v.get_scenario("paper-case1-disturbed")
    ref = v.get_scenario("paper-case1")
    assert sc.to_dict()["initial"] == ref.to_dict()["initial"] and sc.to_dict()["target"] == ref.to_dict()["target"]
    d, m = sc.perturbations.disturbance, sc.perturbations.measurement
    assert float(d.force_bound) == 0.5 and float(d.torque_bound) == 0.5 and d.rate == 1000.0
    np.testing.assert_array_equal(m.attitude_bound, [0.5, 0.5, 0.5])
    assert float(m.gyro_bound) == 0.5 and m.rate == 1000.0
    np.testing.assert_array_equal(m.gyro_bias, [0.1, 0.1, 0.1])
    p = sc.perturbations
    assert (p.sensors, p.estimator, p.actuator, p.delay) == (None, None, None, False)
    assert sc.perturbed and not ref.perturbed
    # Scenario.simulate flies the scenario's perturbations on its plant, from the seed it is given
    calls = []

    def record(controller, initial, timing, perturbations, **kwargs):
        calls.append((timing, perturbations, kwargs))

    monkeypatch.setattr(library_module, "simulate", record)
    sc.simulate(seed=7)
    ref.simulate()
    (timing, pert, kw), (ref_timing, ref_pert, ref_kw) = calls
    assert kw["seed"] == 7 and pert is p and pert.disturbance is d and pert.measurement is m
    assert kw["plant"] is sc.vehicle and timing is sc.timing
    assert (
        ref_kw["seed"] == 0 and ref_kw["plant"] is ref.vehicle and not ref_pert.perturbed and ref_timing is ref.timing
    )


BASE = v.scenario_toml("paper-case1")


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda t: t.replace("[vehicle]\n", "[vehicle]\ncolour = 1\n"), "vehicle.colour"),
        (lambda t: t + "\n[wind]\nspeed = 1.0\n", "wind"),
        (lambda t: t.replace("mass = 2.0", 'mass = "2"'), "vehicle.mass"),
        (lambda t: t.replace("mass = 2.0", "mass = -2.0"), "vehicle.mass"),
        (lambda t: t.replace("x = [1.0, 1.0, 1.0]", "x = [1.0, 1.0]"), "initial.x"),
        (lambda t: t.replace("R = [[1.0, 0.0, 0.0]", "R = [[2.0, 0.0, 0.0]"), "initial.R"),
        (
            lambda t: t.replace(
                "attitude = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]",
                "attitude = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]",
            ),
            "target.attitude",
        ),
        (lambda t: t + "\n[controller]\nsaturation_bound = 10.0\n", "controller.saturation_bound"),
        (lambda t: t + "\n[controller]\ngains = { K9 = 1.0 }\n", "controller.gains"),
        (lambda t: t + '\n[[disturbance]]\ntype = "random"\nforce_bound = -0.5\n', "disturbance[0].force_bound"),
        (lambda t: t + '\n[[disturbance]]\ntype = "wind"\n', "disturbance[0]"),
        (lambda t: t + "\n[measurement]\ngyro_bound = -0.5\n", "measurement.gyro_bound"),
        (lambda t: t + "\n[actuator]\nrotor_min = 1.0\nrotor_max = 0.0\n", "actuator"),
        (lambda t: t.replace('control = "continuous"', 'control = "digital"'), "simulation.control_rate"),
        (lambda t: t.replace("delay = false", "delay = true"), "simulation.delay"),
        (lambda t: t.replace("seed = 0", "seed = 1.5"), "simulation.seed"),
        (lambda t: t.replace("[initial]\n", ""), "x"),
        (lambda t: t + "\nthis is not toml", "not valid TOML"),
    ],
)
def test_malformed_files_are_rejected_naming_the_field(edit, field):
    with pytest.raises(v.ScenarioFileError) as err:
        parse_scenario_toml(edit(BASE), "bad.toml")
    msg = str(err.value)
    assert field in msg and msg.startswith("bad.toml: ")


def test_file_with_every_section_loads(tmp_path):
    text = (
        (
            BASE
            + """
[nominal]
mass = 1.8
inertia = [1.2416, 1.2416, 1.2416]

[controller]
law = "nested-integral"
saturation = "linear-zone"
saturation_bound = 5.0

[controller.attitude]
K_R = 150.0
K_w = 6.0

[[disturbance]]
type = "constant"
force = [0.1, 0.0, 0.0]

[[disturbance]]
type = "step"
time = 2.0
torque = [0.0, 0.0, 0.2]

[[disturbance]]
type = "gust"
amplitude = 0.3
frequency = 0.5
direction = [0.0, 1.0, 0.0]

[measurement]
position_bound = 0.01
gyro_bias = [0.0, 0.0, 0.05]

[actuator]
rotor_min = 0.0
rotor_max = 0.2
time_constant = 0.02
"""
        )
        .replace('control = "continuous"', 'control = "digital"\ncontrol_rate = 500.0')
        .replace("delay = false", "delay = true")
    )
    sc = parse_scenario_toml(text)
    p = sc.perturbations
    assert isinstance(p.disturbance, v.Sum) and len(p.disturbance.terms) == 3
    assert isinstance(sc.pmpc, v.NestedSaturationIntegral) and float(sc.nominal.mass) == 1.8
    assert p.actuator.time_constant == 0.02 and p.measurement is not None
    assert sc.timing.control == "digital" and sc.timing.control_rate == 500.0 and p.delay
    ctl = sc.build_controller()
    assert ctl.initial_state().feedback["pmpc"].shape == (3,) and float(ctl.attitude.K_R[0, 0]) == 150.0
    # the file's own TOML round-trips except for the controller (written only as a comment)
    assert "[[disturbance]]" in v.scenario_toml(sc.replace(pmpc=None, attitude=None))


def test_cli_helpers(tmp_path):
    sc = _cli_config.resolve_scenario("paper-case2")
    assert isinstance(sc, v.Scenario) and sc.to_dict() == v.get_scenario("paper-case2").to_dict()
    path = tmp_path / "s.toml"
    shown = _cli_config.show_scenario("paper-case1-disturbed")
    path.write_text(shown)
    sc = _cli_config.resolve_scenario(str(path))
    assert sc.name == "paper-case1-disturbed" and sc.seed == 0
    assert sc.to_dict() == v.get_scenario("paper-case1-disturbed").to_dict()
    assert "seed = 0" in shown  # the file's seed is the scenario's
    path.write_text(shown.replace("seed = 0", "seed = 3"))
    assert _cli_config.resolve_scenario(str(path)).seed == 3
    with pytest.raises(ValueError, match="unknown scenario"):
        _cli_config.resolve_scenario("nope")
    with pytest.raises(ValueError, match="unknown scenario"):
        _cli_config.show_scenario("nope")
    with pytest.raises(ValueError, match="cannot read"):
        _cli_config.resolve_scenario(str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError, match="--seed"):
        _cli_config.check_seed(-3)
    assert _cli_config.check_seed(3) == 3
    assert [label for label, _ in _cli_config.FIGURE3_CASES] == [
        "Case 1 (upright)",
        "Case 1 (disturbed)",
        "Case 2 (upside-down)",
    ]

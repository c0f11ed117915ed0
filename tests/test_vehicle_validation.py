"""Every invalid parameter is rejected where it is written, with a message naming it.

None of these calls reaches the compiled simulator: validation happens before any tracing, so the
whole module runs in about a second.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtolpc as v
from vtolpc.sim.spec import Timing

NAN = float("nan")
INF = float("inf")


def raises(match, exc=ValueError):
    return pytest.raises(exc, match=match)


# ----------------------------------------------------------------------------- Vehicle
@pytest.mark.parametrize("mass", [0.0, -1.0, NAN, INF, [1.0, 2.0]])
def test_vehicle_rejects_bad_mass(mass):
    with pytest.raises((ValueError, TypeError), match="mass"):
        v.Vehicle(mass, np.eye(3))


@pytest.mark.parametrize(
    "J, words",
    [
        (np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]), "symmetric"),
        (np.diag([1.0, 0.0, 1.0]), "positive definite"),
        (np.diag([1.0, -2.0, 1.0]), "positive definite"),
        (np.array([[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1]]), "positive definite"),  # symmetric, eigenvalue -1
        (np.diag([1.0, NAN, 1.0]), "NaN"),
        (np.eye(2), "3x3"),
        (np.ones(4), "3x3"),
    ],
)
def test_vehicle_rejects_bad_inertia(J, words):
    with raises("inertia") as err:
        v.Vehicle(2.0, J)
    assert words in str(err.value)


@pytest.mark.parametrize("g", [0.0, -9.81, NAN])
def test_vehicle_rejects_bad_gravity(g):
    with raises("gravity"):
        v.Vehicle(2.0, np.eye(3), gravity=g)


def test_vehicle_accepts_vector_inertia_and_paper_values():
    veh = v.Vehicle(1.5, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.asarray(veh.inertia), np.diag([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(np.asarray(veh.inertia_inv) @ np.asarray(veh.inertia), np.eye(3), atol=1e-14)
    p = v.Vehicle.paper()
    assert float(p.mass) == 2.0 and float(p.gravity) == 9.81
    np.testing.assert_array_equal(np.asarray(p.inertia), 1.2416 * np.eye(3))
    assert p.to_dict() == {"mass": 2.0, "inertia": (1.2416 * np.eye(3)).tolist(), "gravity": 9.81}


# ----------------------------------------------------------------------------- saturation and PMPC gains
@pytest.mark.parametrize("bound", [0.0, -5.0, NAN, [5.0, -1.0, 5.0], np.ones((2, 2))])
def test_tanh_saturation_rejects_bad_bound(bound):
    with raises("saturation bound M"):
        v.TanhSaturation(bound)


@pytest.mark.parametrize("name", ["K1", "K2", "K3"])
@pytest.mark.parametrize(
    "value, words",
    [
        (0.0, "positive definite"),
        (-1.0, "positive definite"),
        ([1.0, 0.0, 1.0], "positive definite"),
        (np.diag([1.0, -1.0, 1.0]), "positive definite"),
        (np.array([[1.0, 0.1, 0], [0.1, 1, 0], [0, 0, 1]]), "diagonal"),  # SPD but not diagonal
        (NAN, "positive definite"),
        (np.ones(4), "shape"),
    ],
)
def test_nested_saturation_rejects_bad_gains(name, value, words):
    with raises(f"NestedSaturation {name}") as err:
        v.NestedSaturation(**{name: value})
    assert words in str(err.value)


@pytest.mark.parametrize("lam", [0.0, -0.4, NAN, INF, [0.4, 0.4, 0.4]])
def test_nested_saturation_rejects_bad_lambda(lam):
    with raises("NestedSaturation lam"):
        v.NestedSaturation(lam=lam)


def test_nested_saturation_rejects_non_saturation():
    with raises("saturation", TypeError):
        v.NestedSaturation(saturation=lambda s: s)


def test_nested_saturation_accepts_gain_forms():
    a = v.NestedSaturation(K1=2.0, K2=[0.4, 0.4, 0.4], K3=0.2 * np.eye(3))
    np.testing.assert_array_equal(np.asarray(a.K1), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(np.asarray(a.K2), [0.4, 0.4, 0.4])
    np.testing.assert_array_equal(np.asarray(a.K3), [0.2, 0.2, 0.2])
    assert float(a.lam) == 0.4


@pytest.mark.parametrize("M3, g", [(10.0, 9.81), (9.81, 9.81), (5.0, 4.0)])
def test_vertical_saturation_bound_must_be_below_gravity(M3, g):
    pmpc = v.NestedSaturation(saturation=v.TanhSaturation([5.0, 5.0, M3]))  # fine on its own
    veh = v.Vehicle(2.0, np.eye(3), gravity=g)
    with raises("M3") as err:
        v.PositionController(pmpc, v.FixedHeadingExtraction(), v.ChaturvediAttitude(), veh, v.Target())
    assert "< g" in str(err.value)
    with raises("M3"):
        pmpc.check_vehicle(veh)


def test_horizontal_saturation_bounds_are_free():
    """Only M3 < g is required: horizontal bounds far above g are accepted and are the ones in force."""
    veh = v.Vehicle.paper()
    pmpc = v.NestedSaturation(saturation=v.TanhSaturation([50.0, 50.0, 9.0]))
    assert 50.0 > float(veh.gravity) > 9.0
    assert pmpc.check_vehicle(veh) is None
    ctl = v.PositionController(pmpc, v.FixedHeadingExtraction(), v.ChaturvediAttitude(), veh, v.Target())
    np.testing.assert_array_equal(np.asarray(ctl.pmpc.saturation.bound), [50.0, 50.0, 9.0])
    out = ctl(v.State(np.array([100.0, 0.0, 0.0]), np.zeros(3), np.eye(3), np.zeros(3)), ctl.initial_state())
    assert np.isfinite(float(out.thrust)) and np.all(np.isfinite(np.asarray(out.torque)))
    with raises("M3"):  # the vertical bound alone is constrained
        v.NestedSaturation(saturation=v.TanhSaturation([50.0, 50.0, 10.0])).check_vehicle(veh)


# ----------------------------------------------------------------------------- attitude stabiliser
@pytest.mark.parametrize("name", ["K_R", "K_w"])
@pytest.mark.parametrize(
    "value, words",
    [
        (0.0, "positive definite"),
        (-3.0, "positive definite"),
        (np.diag([1.0, 1.0, -1.0]), "positive definite"),
        (np.array([[1.0, 0.5, 0], [0.0, 1, 0], [0, 0, 1]]), "symmetric"),
        (np.array([[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1]]), "positive definite"),
        (np.diag([1.0, NAN, 1.0]), "NaN"),
        (np.ones((2, 2)), "shape"),
    ],
)
def test_chaturvedi_rejects_bad_gains(name, value, words):
    with raises(f"ChaturvediAttitude {name}") as err:
        v.ChaturvediAttitude(**{name: value})
    assert words in str(err.value)


@pytest.mark.parametrize("a", [(1.0, 1.0, 1.1), (0.9, 1.0, 0.9), (2.0, 2.0, 2.0), (1.0, 1.0 + 1e-15, 2.0)])
def test_chaturvedi_rejects_equal_weights(a):
    with raises("distinct"):
        v.ChaturvediAttitude(a=a)


@pytest.mark.parametrize("a", [(0.0, 1.0, 2.0), (-0.9, 1.0, 1.1), (NAN, 1.0, 1.1)])
def test_chaturvedi_rejects_non_positive_weights(a):
    with raises("ChaturvediAttitude a"):
        v.ChaturvediAttitude(a=a)


@pytest.mark.parametrize("form", ["gradiant", "", None, "PRINTED"])
def test_chaturvedi_rejects_unknown_form(form):
    with raises("form") as err:
        v.ChaturvediAttitude(form=form)
    assert "gradient" in str(err.value) and "printed" in str(err.value)


def test_chaturvedi_accepts_general_spd_gains():
    K = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 3.0]])
    ac = v.ChaturvediAttitude(K_R=K, K_w=[1.0, 2.0, 3.0], a=(3.0, 1.0, 2.0), form="printed")
    np.testing.assert_array_equal(np.asarray(ac.K_R), K)
    np.testing.assert_array_equal(np.asarray(ac.K_w), np.diag([1.0, 2.0, 3.0]))


# ----------------------------------------------------------------------------- target
def test_target_rejects_non_rotation():
    with raises("target attitude R\\*") as err:
        v.Target(np.zeros(3), 1.1 * np.eye(3))
    assert "not a rotation" in str(err.value)
    with raises("reflection"):
        v.Target(np.zeros(3), np.diag([-1.0, 1.0, 1.0]))


@pytest.mark.parametrize("tilt", [(0.1, 0.0, 0.0), (0.0, -0.05, 0.3), (np.pi, 0.0, 0.0)])
def test_target_rejects_tilted_attitude(tilt):
    with raises("pure heading"):
        v.Target(np.zeros(3), v.rotation_from_rpy(*tilt))


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, np.pi])
def test_target_accepts_any_heading(yaw):
    t = v.Target([1.0, -2.0, -3.0], v.rotation_from_rpy(0.0, 0.0, yaw))
    np.testing.assert_allclose(np.asarray(t.attitude)[:, 2], [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("pos", [[NAN, 0.0, 0.0], [0.0, INF, 0.0], [1.0, 2.0]])
def test_target_rejects_bad_position(pos):
    with raises("target position x\\*"):
        v.Target(pos)


# ----------------------------------------------------------------------------- composition types
def test_position_controller_rejects_wrong_module_types():
    pm, ex, ac = v.NestedSaturation(), v.FixedHeadingExtraction(), v.ChaturvediAttitude()
    with raises("pmpc", TypeError):
        v.PositionController(ac, ex, ac)
    with raises("extraction", TypeError):
        v.PositionController(pm, pm, ac)
    with raises("attitude", TypeError):
        v.PositionController(pm, ex, ex)
    with raises("vehicle", TypeError):
        v.PositionController(pm, ex, ac, vehicle={"mass": 2.0})
    with raises("target", TypeError):
        v.PositionController(pm, ex, ac, target=np.eye(3))


# ----------------------------------------------------------------------------- simulate settings
@pytest.fixture(scope="module")
def setup():
    sc = v.get_scenario("paper-case1")
    return sc.build_controller(), sc.initial


def _state(**kw):
    base = dict(x=np.ones(3), v=np.zeros(3), R=np.eye(3), w=np.zeros(3))
    base.update(kw)
    return v.State(**base)


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("x", np.array([NAN, 0.0, 0.0]), "initial state.x contains NaN"),
        ("v", np.array([0.0, INF, 0.0]), "initial state.v contains NaN or infinity"),
        ("w", np.array([0.0, 0.0, NAN]), "initial state.w contains NaN"),
        ("R", np.diag([1.0, 1.0, NAN]), "initial state.R contains NaN"),
        ("R", 1.2 * np.eye(3), "initial state.R is not a rotation"),
        ("R", np.diag([1.0, 1.0, -1.0]), "initial state.R has determinant -1"),
        ("x", np.zeros(2), "initial state.x must have shape"),
    ],
)
def test_simulate_rejects_bad_initial_state(setup, field, value, words):
    ctl, _ = setup
    with pytest.raises(ValueError) as err:
        v.simulate(ctl, _state(**{field: value}), timing=Timing(t_final=1.0, dt=1e-3))
    assert words in str(err.value)


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(dt=0.0), "dt must be a finite number"),
        (dict(dt=-1e-3), "dt must be a finite number"),
        (dict(dt=NAN), "dt must be a finite number"),
        (dict(t_final=0.0), "t_final must be a finite number"),
        (dict(t_final=-1.0), "t_final must be a finite number"),
        (dict(t_final=INF), "t_final must be a finite number"),
        (dict(t_final=1.0005, dt=1e-3), "whole number of steps"),
        (dict(t_final=1.0, dt=0.3), "whole number of steps"),
        (dict(t_final=1e-4, dt=1e-3), "whole number of steps"),
        (dict(control="analog"), "control must be 'continuous' or 'digital'"),
        (dict(control_rate=100.0), "control_rate applies to control='digital' only"),
        (dict(control="digital"), "needs control_rate"),
        (dict(control="digital", control_rate=0.0), "control_rate must be a finite rate"),
        (dict(control="digital", control_rate=-100.0), "control_rate must be a finite rate"),
        (dict(control="digital", control_rate=NAN), "control_rate must be a finite rate"),
        (dict(control="digital", control_rate=300.0, dt=1e-3), "must divide the control period"),
        (dict(control="digital", control_rate=2000.0, dt=1e-3), "must divide the control period"),
        (dict(control="digital", control_rate=400.0, dt=4e-4), "must divide the control period"),
        (dict(control="digital", control_rate=100.0, dt=1e-3, t_final=1.005), "whole number of control periods"),
        (dict(z0=np.zeros(3)), "z0 must be a ControllerState"),
        (dict(z0=v.ControllerState.make({"pmpc": np.zeros(3), "extraction": np.zeros(0)})), "z0 must have the parts"),
        (dict(z0=v.ControllerState.make({"pmpc": np.zeros(0)})), "z0 must have the parts"),
    ],
)
def test_simulate_rejects_bad_settings(setup, kw, words):
    ctl, init = setup
    kw = {"t_final": 1.0, "dt": 1e-3, **kw}
    z0 = kw.pop("z0", None)
    with pytest.raises(ValueError) as err:
        v.simulate(ctl, init, timing=v.Timing(**kw), z0=z0)
    assert words in str(err.value), str(err.value)


def test_simulate_rejects_wrong_types(setup):
    ctl, init = setup
    with raises("controller must be a PositionController", TypeError):
        v.simulate(v.ChaturvediAttitude(), init, timing=Timing(t_final=1.0))
    with raises("plant must be a Vehicle", TypeError):
        v.simulate(ctl, init, timing=Timing(t_final=1.0), plant=2.0)


# ----------------------------------------------------------------------------- scenarios
@pytest.mark.parametrize("name", ["paper-case3", "", "Paper-Case1", "case1"])
def test_unknown_scenario_lists_known_ones(name):
    with pytest.raises(v.UnknownScenario) as err:
        v.get_scenario(name)
    assert isinstance(err.value, KeyError)
    msg = str(err.value)
    assert repr(name) in msg
    for known in v.scenario_names():
        assert known in msg
    assert {"paper-case1", "paper-case2"} <= set(v.scenario_names())


def test_paper_scenarios_match_the_spec():
    s1, s2 = v.get_scenario("paper-case1"), v.get_scenario("paper-case2")
    for s in (s1, s2):
        np.testing.assert_array_equal(np.asarray(s.initial.x), [1.0, 1.0, 1.0])
        np.testing.assert_array_equal(np.asarray(s.initial.v), np.zeros(3))
        np.testing.assert_array_equal(np.asarray(s.initial.w), np.zeros(3))
        np.testing.assert_array_equal(np.asarray(s.target.position), np.zeros(3))
        assert float(s.vehicle.mass) == 2.0
        ctl = s.build_controller()
        assert isinstance(ctl.pmpc, v.NestedSaturation) and isinstance(ctl.attitude, v.ChaturvediAttitude)
        np.testing.assert_array_equal(np.asarray(ctl.pmpc.K1), [2.0] * 3)
        np.testing.assert_array_equal(np.asarray(ctl.pmpc.K2), [0.4] * 3)
        np.testing.assert_array_equal(np.asarray(ctl.pmpc.K3), [0.2] * 3)
        assert float(ctl.pmpc.lam) == 0.4
        np.testing.assert_array_equal(np.asarray(ctl.pmpc.saturation.bound), [5.0] * 3)
        np.testing.assert_array_equal(np.asarray(ctl.attitude.K_R), 200 * np.eye(3))
        np.testing.assert_array_equal(np.asarray(ctl.attitude.K_w), 8 * np.eye(3))
        np.testing.assert_array_equal(np.asarray(ctl.attitude.a), [0.9, 1.0, 1.1])
        assert ctl.attitude.form == "gradient"
    # case 1: R0 = I, R* = [e2, -e1, e3]; case 2: R0 = diag(1, -1, -1), R* = I
    np.testing.assert_array_equal(np.asarray(s1.initial.R), np.eye(3))
    np.testing.assert_array_equal(np.asarray(s1.target.attitude), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    np.testing.assert_array_equal(np.asarray(s2.initial.R), np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(np.asarray(s2.target.attitude), np.eye(3))

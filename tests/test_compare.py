"""`compare` and the baselines.

* the numbers ``compare`` writes (``table.csv``) EQUAL the metrics of the same runs flown again
  with :func:`vtolpc.simulate`, and agree with an independent re-implementation of each metric;
* ``vtolpc compare`` / ``vtolpc controllers`` (registered on a local Typer app, as cli.py does);
* baselines: Lee et al.'s controller at hover is at equilibrium, and (slow) recovers from the
  upside-down start of its paper's numerical example (Lee, Leok & McClamroch, CDC 2010, case 2: ``R(0)`` 178 deg from ``I``, ``x(0) = 0``, their vehicle and gains); the PX4 cascade
  converges on paper case 1 and, unlike every smooth law, turns on an exact 180 deg heading
  reversal;
* (slow) every AC module composes with the paper's PMPC and extraction map and flies paper case 1.
"""

from __future__ import annotations

import csv
import importlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import typer
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import vtolpc as v
from _support import central_diff, central_diff_tolerance
from vtolpc.analysis.comparison import (
    METRIC_COLUMNS,
    actuator_range,
    build_comparison_controller,
    command_range,
    compare,
    comparison_metrics,
    comparison_perturbations,
)
from vtolpc.cli.compare import compare_command, controllers_command
from vtolpc.control.baselines import LeeGeometricController, PX4Cascade
from vtolpc.control.registry import CONTROLLERS, UnknownController
from vtolpc.model.actuators import ThrustTorqueLimits
from vtolpc.plots.compare import write_comparison_figures
from vtolpc.sim.spec import Timing

T_SHORT, DT = 3.0, 0.005
CONTROLLERS_UNDER_TEST = ["saturated-pd", "px4"]
SCENARIOS_UNDER_TEST = ["setpoint-step", "paper-case1"]

runner = CliRunner()


def _app():
    app = typer.Typer()
    app.command("compare")(compare_command)
    app.command("controllers")(controllers_command)
    return app


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    res = compare(CONTROLLERS_UNDER_TEST, SCENARIOS_UNDER_TEST, timing=Timing(T_SHORT, DT), out_dir=out)
    res.files += write_comparison_figures(res, out)
    return res, out


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _parse(value: str):
    if value == "":
        return None
    if value in ("true", "false"):
        return value == "true"
    return float(value)


def _independent_metrics(traj, sc):
    """The metric definitions, written again without vtolpc's helpers."""
    xs = np.asarray(sc.target.position)
    err = np.sqrt(np.sum((traj.x - xs) ** 2, axis=1))

    def stay(tol):
        bad = np.nonzero(err > tol)[0]
        if bad.size == 0:
            return traj.t[0]
        return None if bad[-1] == len(err) - 1 else traj.t[bad[-1] + 1]

    d0 = (traj.x[0] - xs) / np.linalg.norm(traj.x[0] - xs)
    past = -np.einsum("ij,j->i", traj.x - xs, d0)
    Rs = np.asarray(sc.target.attitude)
    cos_att = np.clip((np.einsum("ij,nij->n", Rs, traj.R) - 1.0) / 2.0, -1, 1)
    tau2 = np.einsum("ij,ij->i", traj.tau, traj.tau)
    return {
        "t_5cm_s": stay(0.05),
        "t_1cm_s": stay(0.01),
        "overshoot_m": max(0.0, past.max()),
        "peak_tilt_deg": np.degrees(np.arccos(np.clip(traj.R[:, 2, 2], -1, 1))).max(),
        "peak_thrust_N": traj.u.max(),
        "min_thrust_N": traj.u.min(),
        "peak_torque_Nm": np.sqrt(tau2).max(),
        "effort_tau2": np.sum(tau2[:-1]) * DT,
        "max_fall_m": max(0.0, traj.x[:, 2].max() - max(traj.x[0, 2], xs[2])),
        "final_error_m": err[-1],
        "final_attitude_error_deg": np.degrees(np.arccos(cos_att[-1])),
    }


def test_compare_table_equals_metrics_of_the_same_runs(comparison):
    res, out = comparison
    rows = _read_csv(out / "table.csv")
    assert [(r["controller"], r["scenario"]) for r in rows] == [
        (c, s) for s in SCENARIOS_UNDER_TEST for c in CONTROLLERS_UNDER_TEST
    ]
    for row in rows:
        assert row["status"] == "ok"
        sc = v.get_scenario(row["scenario"])
        ctl = build_comparison_controller(row["controller"], sc)
        assert row["actuators"] == "limited"  # by default through the scenario's actuator range
        traj = v.simulate(
            ctl,
            sc.initial,
            timing=Timing(t_final=T_SHORT, dt=DT),
            perturbations=comparison_perturbations(sc, limits=True),
            seed=sc.seed,
        )
        mine = comparison_metrics(traj, actuator_range(sc))
        for key, _ in METRIC_COLUMNS:
            assert _parse(row[key]) == mine[key], (row["controller"], row["scenario"], key)  # exactly equal
        ref = _independent_metrics(traj, sc)
        for key, val in ref.items():
            if val is None:
                assert mine[key] is None, key
            else:
                assert mine[key] == pytest.approx(float(val), rel=1e-9, abs=1e-12), (row["controller"], key)
    # the Markdown table and one figure per scenario were written
    md = (out / "table.md").read_text()
    assert md.count("\n| ") == len(rows) and "converged" in md
    for s in SCENARIOS_UNDER_TEST:
        assert (out / f"{s}.png").stat().st_size > 10_000
    assert set(res.trajectories) == {(c, s) for c in CONTROLLERS_UNDER_TEST for s in SCENARIOS_UNDER_TEST}


def test_compare_reports_a_divergence_as_a_row(monkeypatch):
    _compare = importlib.import_module("vtolpc.analysis.comparison")  # the package attribute is the function compare

    def boom(*a, **k):
        raise v.SimulationDiverged("simulation diverged at t = 1 s", 1.0, None)

    monkeypatch.setattr(_compare, "simulate", boom)
    res = compare(["px4"], ["paper-case1"], timing=Timing(1.0))
    (row,) = res.rows
    assert row["status"].startswith("diverged") and row["converged"] is False and row["t_1cm_s"] is None


def test_compare_input_errors():
    with pytest.raises(UnknownController, match="known controllers: paper"):
        compare(["nope"], ["paper-case1"])
    with pytest.raises(v.UnknownScenario):
        compare(["paper"], ["nope"])
    with pytest.raises(TypeError, match="factory"):
        compare({"bad": 3}, ["paper-case1"])


def test_cli_controllers_lists_every_controller_on_one_line():
    res = runner.invoke(_app(), ["controllers"])
    assert res.exit_code == 0, res.output
    for name in CONTROLLERS:
        line = next(ln for ln in res.output.splitlines() if f" {name} " in ln)
        assert ("baseline" in line) == (name in ("lee-geometric", "px4"))
    assert "outside PMPC" in res.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controller", "nope"], "unknown controller 'nope'"),
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--dt", "0.007", "--t-final", "1"], "--t-final: t_final = 1 s must be a whole number of steps dt = 0.007 s"),
        (["--control", "digital"], "--control-rate: control='digital' needs control_rate (Hz)"),
        (["--control", "analog"], "--control: control must be 'continuous' or 'digital', got 'analog'"),
    ],
)
def test_cli_compare_bad_input_exits_2_before_simulating(args, message, tmp_path, monkeypatch):
    _compare = importlib.import_module("vtolpc.analysis.comparison")  # the package attribute is the function compare

    monkeypatch.setattr(_compare, "simulate", lambda *a, **k: pytest.fail("simulated despite bad input"))
    res = runner.invoke(_app(), ["compare", "--out", str(tmp_path / "o"), *args])
    assert res.exit_code == 2
    assert message in res.output and "vtolpc: error:" in res.output


def test_cli_compare_writes_table_and_prints_it(tmp_path, comparison):
    """Same controllers and duration as the module fixture, so the compiled simulators are reused."""
    out = tmp_path / "cmp"
    res = runner.invoke(
        _app(),
        [
            "compare",
            "-c",
            "px4",
            "-s",
            "setpoint-step",
            "--t-final",
            str(T_SHORT),
            "--dt",
            str(DT),
            "--out",
            str(out),
            "--no-plots",
        ],
    )
    assert res.exit_code == 0, res.output
    rows = _read_csv(out / "table.csv")
    assert len(rows) == 1 and rows[0]["controller"] == "px4"
    fixture_row = next(
        r
        for r in _read_csv(comparison[1] / "table.csv")
        if r["controller"] == "px4" and r["scenario"] == "setpoint-step"
    )
    assert rows[0] == fixture_row
    assert "px4" in res.output and f"wrote {out / 'table.csv'}" in res.output
    assert not (out / "setpoint-step.png").exists()


# ----------------------------------------------------------------------------- actuator limits
@given(
    st.lists(st.floats(-50.0, 80.0, allow_subnormal=False), min_size=1, max_size=30),
    st.floats(-300.0, 300.0, allow_subnormal=False),
)
@settings(max_examples=30, deadline=None)
def test_command_range_counts_exactly_the_commands_the_range_cannot_produce(thrusts, torque):
    """The share flagged is the share of samples with ``u < 0``, ``u > u_max`` or some ``|tau_i| >
    tau_max_i`` (written out here), whether the commands were applied or clipped by an actuator."""
    veh = v.Vehicle.paper()
    box = ThrustTorqueLimits.for_vehicle(veh)
    u = np.asarray(thrusts)
    n = len(u)
    tau = np.outer(np.linspace(-1.0, 1.0, n), [torque, 0.5 * torque, 0.1 * torque])
    u_max, t_max = float(box.thrust_max), np.asarray(box.torque_max)
    # a command within rounding of a bound counts as inside: leave those ambiguous draws out
    assume(np.all(np.abs(u) > 1e-6) and np.all(np.abs(u - u_max) > 1e-6))
    assume(np.all(np.abs(np.abs(tau) - t_max) > 1e-6))
    outside = (u < 0) | (u > u_max) | np.any(np.abs(tau) > t_max, axis=1)
    blank = np.zeros((n, 3))
    traj = v.Trajectory(np.arange(n) * 0.01, blank, blank, np.tile(np.eye(3), (n, 1, 1)), blank, blank, u, tau, {})
    got = command_range(traj, box)
    assert got["outside_range_pct"] == pytest.approx(100.0 * outside.mean(), abs=1e-12)
    assert got["min_thrust_command_N"] == u.min() and got["max_torque_command_Nm"] == np.abs(tau).max()
    clipped = v.Trajectory(
        traj.t,
        blank,
        blank,
        traj.R,
        blank,
        blank,
        np.clip(u, 0, u_max),
        np.clip(tau, -t_max, t_max),
        {"thrust_command": u, "torque_command": tau},
    )
    assert command_range(clipped, box) == got  # the commands, not the applied inputs
    assert command_range(traj, None)["outside_range_pct"] is None


def test_the_range_is_the_scenarios_rotor_limited_mixer_where_it_has_one():
    """``crazyflie-hover`` flies through its own mixer (not replaced by a box); a scenario without
    one gets the box of its plant. Through the mixer, rotor torques within the limits give a
    wrench inside the range and one rotor beyond its limit a wrench outside it."""
    cf, case2 = v.get_scenario("crazyflie-hover"), v.get_scenario("paper-case2")
    mixer = actuator_range(cf)
    assert mixer is cf.perturbations.actuator and comparison_perturbations(cf, limits=True).actuator is mixer
    assert isinstance(actuator_range(case2), ThrustTorqueLimits)
    box = comparison_perturbations(case2, limits=True).actuator
    assert float(box.thrust_max) == 2.0 * float(case2.vehicle.mass) * float(case2.vehicle.gravity)
    assert comparison_perturbations(case2).actuator is None
    lo, hi = float(mixer.rotor_min), float(mixer.rotor_max)
    rotors = np.array([[lo, hi, 0.5 * (lo + hi), 0.3 * hi], [lo, hi, 0.5 * (lo + hi), 1.5 * hi]])
    wrenches = [mixer.wrench(jnp.asarray(r)) for r in rotors]  # the paper's map, no limits applied
    u = np.array([float(w[0]) for w in wrenches])
    tau = np.array([np.asarray(w[1]) for w in wrenches])
    blank = np.zeros((2, 3))
    traj = v.Trajectory(np.array([0.0, 0.01]), blank, blank, np.tile(np.eye(3), (2, 1, 1)), blank, blank, u, tau, {})
    assert command_range(traj, mixer)["outside_range_pct"] == 50.0  # only the second sample


@pytest.mark.parametrize("flag, limits", [([], True), (["--unlimited"], False)])
def test_cli_compare_flies_through_the_limits_unless_unlimited(flag, limits, tmp_path, monkeypatch):
    """``vtolpc compare`` asks for the actuator limits by default, ``--unlimited`` turns them off, and
    the printed table's title says which."""
    _compare = importlib.import_module("vtolpc.analysis.comparison")
    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs)
        return _compare.ComparisonResult([], {})

    monkeypatch.setattr(_compare, "compare", fake)
    res = runner.invoke(_app(), ["compare", "--out", str(tmp_path / "o"), "--no-plots", *flag])
    assert res.exit_code == 0, res.output
    assert seen["limits"] is limits
    assert ("unlimited: commands applied as they are" in res.output) != limits


@pytest.mark.slow
def test_lee_on_case2_commands_negative_thrust_flagged_and_limits_keep_it_from_the_plant(tmp_path):
    """Lee's law asks for a negative thrust while upside down (paper case 2). Flown unlimited, the
    run applies it and the table flags it; flown through the limits (the default), the plant only
    receives ``0 <= u <= 2 m g`` and ``|tau_i| <= 150 J_ii`` while the commands are still flagged."""
    sc = v.get_scenario("paper-case2")
    m, g, J = float(sc.vehicle.mass), float(sc.vehicle.gravity), np.diag(np.asarray(sc.vehicle.inertia))
    runs = {}
    for limits in (False, True):
        res = compare(["lee-geometric"], [sc], timing=Timing(1.0, 0.01), limits=limits, out_dir=tmp_path / str(limits))
        (row,) = res.rows
        runs[limits] = res.trajectories[("lee-geometric", "paper-case2")]
        assert row["actuators"] == ("limited" if limits else "unlimited")
        assert row["min_thrust_command_N"] < 0 and row["outside_range_pct"] > 0
        note = (tmp_path / str(limits) / "table.md").read_text()
        assert "lee-geometric on paper-case2: commands outside the actuator range" in note
        assert ("not flyable" in note) != limits
    free, held = runs[False], runs[True]
    assert free.u.min() < 0  # unlimited: the negative thrust reached the plant
    assert held.u.min() >= 0.0 and held.u.max() <= 2.0 * m * g * (1 + 1e-15)
    assert np.all(np.abs(held.tau) <= 150.0 * J * (1 + 1e-15))
    cmd = held.diagnostics["thrust_command"]
    np.testing.assert_array_equal(held.u, np.clip(cmd, 0.0, 2.0 * m * g))  # what is applied is the clipped command
    assert cmd.min() < 0


# ----------------------------------------------------------------------------- baselines
def test_baselines_hold_hover_at_the_set_point():
    sc = v.get_scenario("paper-case1")
    hover = v.State(np.zeros(3), np.zeros(3), np.asarray(sc.target.attitude), np.zeros(3))
    for ctl in (LeeGeometricController(sc.vehicle, sc.target), PX4Cascade(sc.vehicle, sc.target)):
        out = ctl(hover, ctl.initial_state(hover))
        assert float(out.thrust) == pytest.approx(2.0 * 9.81, rel=1e-12)
        np.testing.assert_allclose(np.asarray(out.torque), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(out.Rr), np.asarray(sc.target.attitude), atol=1e-12)
        rates = jax.tree_util.tree_leaves(out.z_dot)  # every state part at rest (PX4: integrators, filters)
        assert len(rates) == (0 if isinstance(ctl, LeeGeometricController) else 4)
        for rate in rates:
            np.testing.assert_allclose(np.asarray(rate), 0.0, atol=1e-12)


def _rotation_of_quaternion(q):
    """``R(q)`` of scalar-first unit quaternions, written out (independent of the library)."""
    w, x, y, z = np.moveaxis(np.asarray(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def test_px4_quaternion_and_validation():
    """The quaternion of the PX4 attitude loop (``quaternion_from_rotation``, traced) is the
    rotation's, scalar part >= 0, on random rotations and on the half turns (a zero scalar part)."""
    half_turns = jnp.asarray(
        np.stack([np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])])
    )
    Rs = jnp.concatenate([v.random_rotation(jax.random.PRNGKey(3), (64,)), half_turns])
    q = np.asarray(jax.jit(jax.vmap(v.quaternion_from_rotation))(Rs))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(_rotation_of_quaternion(q), np.asarray(Rs), atol=1e-12)
    # exactly upside down at the set point: the thrust axes are opposite; PX4 falls back to the full
    # setpoint and rolls at the rate limit MC_ROLLRATE_MAX
    px4 = PX4Cascade()
    out = px4(
        v.State(jnp.zeros(3), jnp.zeros(3), jnp.asarray(np.diag([1.0, -1.0, -1.0])), jnp.zeros(3)), px4.initial_state()
    )
    np.testing.assert_allclose(np.abs(np.asarray(out.wr)), [np.radians(220.0), 0.0, 0.0], atol=1e-12)
    assert np.all(np.isfinite(np.asarray(out.torque)))
    with pytest.raises(TypeError, match="unknown parameters"):
        PX4Cascade(MPC_XY_P=1.0)
    with pytest.raises(ValueError, match="mpc_tiltmax_air_deg"):
        PX4Cascade(mpc_tiltmax_air_deg=95.0)
    with pytest.raises(ValueError, match="mpc_xy_p"):
        PX4Cascade(mpc_xy_p=-1.0)
    with pytest.raises(ValueError, match="LeeGeometricController k_R"):
        LeeGeometricController(k_R=0.0)


def _lee_case2_initial():
    R0 = np.array([[1.0, 0.0, 0.0], [0.0, -0.9995, -0.0314], [0.0, 0.0314, -0.9995]])
    U, _, Vt = np.linalg.svd(R0)  # the paper prints 4 digits; project onto SO(3)
    return v.State(np.zeros(3), np.zeros(3), U @ Vt, np.zeros(3))


@pytest.mark.slow
def test_lee_geometric_recovers_from_its_papers_upside_down_case():
    """Lee et al. 2010, numerical example, case 2 (their vehicle m = 4.34 kg, J = diag(0.082, 0.0845, 0.1377),
    gains k_x = 16, k_v = 5.6, k_R = 8.81, k_Omega = 2.54; x_d = 0, b1d = e1): the vehicle flips
    over within a few seconds and returns to the origin."""
    ctl = LeeGeometricController.paper(v.Target())
    init = _lee_case2_initial()
    traj = v.simulate(ctl, init, timing=Timing(t_final=10.0, dt=DT))
    att = traj.attitude_error_deg()
    err = traj.position_error()
    assert att[0] > 178.0
    assert att[int(3.0 / DT)] < 30.0  # flipped upright within 3 s
    assert traj.u.min() < 0  # the paper's model lets f go negative while upside down
    assert err[-1] < 0.05 and att[-1] < 1.0
    assert err.max() < 5.0
    # Omega_c' (from the nested JVPs along the closed loop) is the time derivative of Omega_c
    wr, wr_dot = traj.diagnostics["wr"], traj.diagnostics["wr_dot"]
    fd = central_diff(wr, DT)
    tol = central_diff_tolerance(wr, DT, slack=3.0, floor=1e-6)
    assert np.all(np.abs(fd - wr_dot[1:-1]).max(axis=1) <= tol)


@pytest.mark.slow
def test_px4_converges_on_case1_and_turns_on_exact_heading_reversal():
    for name, final_att in (("paper-case1", 1e-2), ("heading-reversal", 1e-2)):
        sc = v.get_scenario(name)
        traj = v.simulate(PX4Cascade(sc.vehicle, sc.target), sc.initial, timing=Timing(t_final=20.0, dt=DT))
        m = comparison_metrics(traj)
        assert m["final_error_m"] < 0.01 and m["final_attitude_error_deg"] < final_att, (name, m)
        assert m["peak_tilt_deg"] <= 45.0 + 1e-6  # MPC_TILTMAX_AIR (the attitude follows the limited setpoint)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lee-ac", "quaternion-ac", "paper-printed", "target-facing", "linear-pd"])
def test_module_swaps_fly_paper_case1(name):
    """Swapping one module needs no other change; every composition converges on paper case 1."""
    sc = v.get_scenario("paper-case1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctl = build_comparison_controller(name, sc)
    traj = v.simulate(ctl, sc.initial, timing=Timing(t_final=30.0, dt=DT))
    m = comparison_metrics(traj)
    assert m["final_error_m"] < 0.01 and m["final_attitude_error_deg"] < 0.5, m  # target-facing: heading follows x

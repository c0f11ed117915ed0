"""One composition over goals: every registered controller flies every goal, hybrid laws keep their
logic on every goal, and a combination that cannot fly is refused when it is built.

* Every registered controller (compositions and baselines) is built on each goal kind (a set point,
  a reference in time, a path at a speed) and flies one RKMK4 plant step with its jump map; its
  state has the goal's parts and, for a hybrid law, the logic and the jump count.
* A hybrid law in a tracking or path-following composition has its logic state (it was once
  flown memoryless there); on a stationary reference it flies exactly the set-point composition;
  under measurement noise its hysteresis keeps the jumps few, where the same law without a margin
  chatters, and the jump counter moves on ``circle-upside-down`` under the paper's attitude noise.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc as v
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.control.registry import CONTROLLERS, build_controller

CIRCLE = v.Circle(np.zeros(3), 2.0, 8.0)
GOALS = {
    "set point": v.Target(np.array([0.5, -0.5, -1.0])),
    "reference": v.TrackReference(CIRCLE),
    "path": v.FollowPath(CIRCLE, np.pi / 2),
}
GOAL_PARTS = {"set point": set(), "reference": {"clock"}, "path": {"theta", "theta_rate"}}
HYBRID = ("synergistic-ac", "hysteretic-ac")


def _one_step(controllers, state, dt=1e-3):
    """One step of each controller's closed loop, all in one compiled program: the jump map, the
    feedback, then the rigid body (eq. 1-2) and the controller state advanced by explicit Euler
    (the loop's RKMK4 step is checked elsewhere; one program for all 48 keeps this test cheap).
    Returns ``(state, z, output)`` of each."""

    @eqx.filter_jit
    def run(ctls, s):
        out = []
        for ctl in ctls:
            z = ctl.initial_state(s)
            if ctl.hybrid:
                z = ctl.jump(s, z)
            o = ctl(s, z)
            x_dot, v_dot, w_dot = v.rigid_body_rates(ctl.vehicle, s, o.thrust, o.torque)
            R1 = s.R @ v.exp_so3(dt * s.w)
            s1 = v.State(s.x + dt * x_dot, s.v + dt * v_dot, R1, s.w + dt * w_dot)
            out.append((s1, z.advanced(dt, o.z_dot), o))
        return out

    return run(controllers, state)


@pytest.fixture(scope="module")
def matrix():
    """Every registered controller on every goal kind, one step from 1.5 m off the goal, tilted."""
    built = {
        (name, goal): build_controller(name, v.Vehicle.paper(), GOALS[goal]) for name in CONTROLLERS for goal in GOALS
    }
    R0 = np.asarray(v.rotation_from_rpy(0.3, -0.2, 0.5))
    state = v.State(np.array([2.0, 1.0, -0.5]), np.array([0.1, 0.0, 0.2]), R0, np.array([0.2, -0.1, 0.3]))
    steps = _one_step(list(built.values()), state)
    return built, dict(zip(built, steps)), state


def test_every_registered_controller_flies_every_goal(matrix):
    """Each of the 16 registered controllers is built on each goal (none is refused: compositions
    and both baselines fly paths too) and its step is finite, on SO(3), and moved the state."""
    built, steps, state = matrix
    assert len(built) == len(CONTROLLERS) * len(GOALS) == 48
    for key, (s1, z1, out) in steps.items():
        leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves((s1, z1, out.thrust, out.torque))]
        assert all(np.all(np.isfinite(a)) for a in leaves), key
        R = np.asarray(s1.R)
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14 and np.linalg.det(R) > 0, key
        assert float(out.thrust) > 0 and not np.allclose(s1.v, state.v), key


def test_each_state_has_the_goal_parts_and_a_hybrid_law_its_logic(matrix):
    """The state's goal part is the goal's (nothing, the clock, the path parameter and its rate);
    the logic and the jump count are there exactly for the hybrid laws; each part advanced as its
    own rate says (the clock by one step)."""
    built, steps, _ = matrix
    for (name, goal), ctl in built.items():
        z = steps[(name, goal)][1]
        assert set(z.goal) == GOAL_PARTS[goal], (name, goal)
        hybrid = (
            CONTROLLERS[name].attitude in ("synergistic", "hysteretic-quaternion")
            and CONTROLLERS[name].baseline is None
        )
        assert ctl.hybrid is hybrid and z.hybrid is hybrid, (name, goal)
        names = {p.name for p in ctl.state_layout()}
        assert ({"logic", "jumps"} <= names) is hybrid and GOAL_PARTS[goal] <= names, (name, goal)
        if goal == "reference":
            assert float(z.goal["clock"]) == pytest.approx(1e-3, rel=1e-12)


def test_a_combination_that_cannot_fly_is_refused_when_it_is_built():
    """Refusals come at construction, naming the reason: a path's authority needs an outer
    saturation (an unbounded linear PD has none); a reference that needs more acceleration than
    the outer saturation gives cannot be tracked (eq. A2); a C2 reference lacks the snap of the
    feed-forward."""
    with pytest.raises(TypeError, match="has no outer saturation"), pytest.warns(v.OutsideClassWarning):
        v.PositionController(
            v.LinearPD(), v.FixedHeadingExtraction(), v.ChaturvediAttitude(), None, v.FollowPath(CIRCLE, 1.0)
        )
    drop = v.MinimumSnap(np.array([0.0, 1.0]), np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 4.0]]))  # 4 m down in 1 s
    with pytest.raises(v.TrackingAuthorityError, match="the outer saturation's component 3 .* must supply"):
        v.PositionController(
            v.NestedSaturation(), v.FixedHeadingExtraction(), v.ChaturvediAttitude(), None, v.TrackReference(drop)
        )
    zeros = np.zeros((21, 3))
    log = v.SampledReference(np.linspace(0.0, 2.0, 21), zeros, zeros, zeros)
    with pytest.raises(ValueError, match="TrackReference: the reference SampledReference is C2"):
        v.TrackReference(log)


# ============================================================================= hybrid laws on moving goals
@pytest.mark.parametrize("name", HYBRID)
@pytest.mark.parametrize("scenario", ["circle", "circle-upside-down", "path-circle"])
def test_a_hybrid_law_keeps_its_logic_on_a_moving_goal(name, scenario):
    """``synergistic-ac`` and ``hysteretic-ac`` on a tracking or path-following scenario: a hybrid
    composition whose state names the goal's parts, the logic and the jump count, and whose jump
    map is the law's (a jump changes the logic and counts it)."""
    sc = v.get_scenario(scenario)
    ctl = build_comparison_controller(name, sc)
    assert ctl.hybrid and isinstance(ctl, v.PositionController) and ctl.goal is sc.goal
    z = ctl.initial_state(sc.initial)
    assert z.hybrid and float(z.jumps) == 0.0
    assert set(z.goal) == ({"clock"} if scenario != "path-circle" else {"theta", "theta_rate"})
    layout = {p.name for p in ctl.state_layout()}
    assert {"logic", "jumps"} <= layout and set(z.goal) <= layout


@pytest.fixture(scope="module")
def stationary():
    """A hover at ``x* = (1, -2, -3)``, heading 0.7, from an upside-down start 1 m away: as a
    set point, and as a stationary reference tracked in time."""
    target = v.Target(np.array([1.0, -2.0, -3.0]), np.asarray(v.heading_rotation(0.7)))
    reference = v.SetPoint(np.array([1.0, -2.0, -3.0]), 0.7)
    start = v.State(np.array([1.5, -1.5, -2.3]), np.zeros(3), np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.3, 0.0]))
    return target, reference, start


@pytest.mark.parametrize("name", HYBRID)
def test_a_hybrid_law_tracking_a_stationary_reference_is_the_set_point_composition(stationary, name):
    """On a reference that does not move the tracking law (T1) is the set-point law: the same
    trajectory, logic and jumps as the set-point composition, to rounding (measured 0 to 3e-15 m
    over 3 s on the native engine), from an upside-down start where the logic matters."""
    target, reference, start = stationary
    timing = v.Timing(3.0, 1e-3, "digital", 500.0)
    runs = {}
    for label, goal in (("set point", target), ("reference", v.TrackReference(reference))):
        ctl = build_controller(name, v.Vehicle.paper(), goal)
        runs[label] = v.simulate(ctl, start, timing, engine="native")
    a, b = runs["set point"], runs["reference"]
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.R, a.R, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(b.jumps, a.jumps)
    np.testing.assert_allclose(b.z.logic, a.z.logic, rtol=0, atol=1e-12)
    # The goal's own clock: the time of the last control sample (a digital controller's state
    # is updated at its samples and held between them).
    period = 1.0 / timing.control_rate
    np.testing.assert_allclose(b.z.goal["clock"], np.floor(b.t / period + 1e-9) * period, rtol=0, atol=1e-12)
    assert a.attitude_error_deg()[0] > 100.0 and a.attitude_error_deg()[-1] < 5.0


def _yawed_half_turn(sc):
    """The scenario's start on its reference, the body turned by pi about its thrust axis: the
    attitude error ``Rt = Rz(pi)``, an equilibrium of every smooth law and a switching surface."""
    s = sc.initial
    turn = np.diag([-1.0, -1.0, 1.0])
    return v.State(s.x, s.v, np.asarray(s.R) @ turn, turn.T @ np.asarray(s.w))


@pytest.mark.parametrize(
    ("name", "bare"),
    [
        ("hysteretic-ac", v.HystereticQuaternionAttitude(delta=1e-3)),
        ("synergistic-ac", v.SynergisticAttitude(delta=1e-3)),
    ],
    ids=["hysteretic", "synergistic"],
)
def test_hysteresis_keeps_the_jumps_few_under_noise_where_a_law_without_margin_chatters(name, bare):
    """Tracking the circle from a half-turn heading error with attitude noise (0.05 rad per angle,
    500 Hz): the registered law (margins 0.4 and 0.5) does not jump at all, while the same law
    with a margin of 1e-3 switches back and forth with the noise (7 to 25 jumps measured over
    2 s): hysteresis is what makes the hybrid law robust (Mayhew, Sanfelice & Teel 2011)."""
    sc = v.get_scenario("circle")
    start = _yawed_half_turn(sc)
    timing = v.Timing(2.0, 1e-3, "digital", 500.0)
    noise = v.Perturbations(measurement=v.MeasurementNoise(attitude_bound=0.05))
    hyb = build_comparison_controller(name, sc)
    chattering = v.PositionController(hyb.pmpc, hyb.extraction, bare, hyb.vehicle, hyb.goal)
    jumps = {}
    for label, ctl in (("hysteresis", hyb), ("no margin", chattering)):
        counts = [
            v.simulate(ctl, start, timing, noise, plant=sc.vehicle, seed=s, engine="native").jumps for s in (0, 1)
        ]
        for c in counts:  # a jump count: whole, non-decreasing
            assert np.all(np.diff(c) >= 0) and np.all(c == np.round(c))
        jumps[label] = [int(c[-1]) for c in counts]
    assert max(jumps["hysteresis"]) <= 1, jumps
    assert min(jumps["no margin"]) >= 5, jumps


def test_the_jump_counter_moves_on_circle_upside_down_under_the_papers_attitude_noise():
    """``synergistic-ac`` on ``circle-upside-down`` with the disturbed case's attitude noise
    (0.5 rad per angle, 500 Hz): the logic jumps (the counter moves: 10 and 19 jumps measured
    over 8 s for seeds 0 and 1) and each jump is one count; without noise it flips by the flow
    alone and never jumps."""
    sc = v.get_scenario("circle-upside-down")
    ctl = build_comparison_controller("synergistic-ac", sc)
    timing = v.Timing(8.0, 1e-3, "digital", 500.0)
    quiet = sc.simulate(ctl, timing, engine="native")
    assert quiet.jumps[-1] == 0.0
    noisy = v.simulate(
        ctl,
        sc.initial,
        timing,
        v.Perturbations(measurement=v.MeasurementNoise(attitude_bound=0.5, gyro_bound=0.5)),
        plant=sc.vehicle,
        seed=0,
        engine="native",
    )
    steps = np.diff(noisy.jumps)
    assert noisy.jumps[-1] >= 5 and set(np.unique(steps)) <= {0.0, 1.0}
    # the logic changes exactly where the counter does (a jump is a change of potential index)
    changed = np.abs(np.diff(noisy.z.logic[:, 0])) > 0
    np.testing.assert_array_equal(changed, steps > 0)


def test_the_state_of_a_run_is_saved_by_name(tmp_path):
    """A hybrid tracking run saved to .npz and read back keeps each part of its state by name:
    the PMPC's and the extraction map's states, the clock, the logic and the jump count."""
    sc = v.get_scenario("circle")
    ctl = build_comparison_controller("hysteretic-ac", sc)
    tr = sc.simulate(ctl, v.Timing(0.1, 1e-3), engine="xla")
    back = v.Trajectory.load(tr.save(tmp_path / "run.npz"))
    with np.load(tmp_path / "run.npz") as data:
        assert {"z.pmpc", "z.extraction", "z.clock", "z.logic", "z.jumps"} <= set(data.files)
    for name, part in tr.z.named().items():
        np.testing.assert_array_equal(back.z.named()[name], part)
    assert tr.meta["controller_state"] == {
        "feedback": {"extraction": [0], "pmpc": [0]},
        "goal": {"clock": []},
        "logic": [4],
        "jumps": [],
    }


def test_controller_state_round_trips_through_its_flat_layout():
    """``flatten`` and ``unflatten`` are inverse on every part, in the layout's order (each group
    sorted by name, as JAX orders a dict), whatever the insertion order of the parts."""
    z = v.ControllerState(
        {"rate_filter": jnp.arange(3.0), "velocity_integral": jnp.arange(3.0, 6.0)},
        {"theta": jnp.asarray(7.0), "clock": jnp.asarray(6.0)},
        jnp.asarray([8.0, 9.0]),
        jnp.asarray(2.0),
    )
    flat = np.asarray(z.flatten())
    np.testing.assert_array_equal(flat, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 2.0])
    assert [(p.name, p.offset) for p in z.layout()] == [
        ("rate_filter", 0),
        ("velocity_integral", 3),
        ("clock", 6),
        ("theta", 7),
        ("logic", 8),
        ("jumps", 10),
    ]
    back = z.unflatten(jnp.asarray(flat))
    assert jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), back, z))
    with pytest.raises(ValueError, match="part name 'clock' is used twice"):
        v.ControllerState({"clock": jnp.zeros(())}, {"clock": jnp.zeros(())}, jnp.zeros(0), jnp.zeros(())).named()

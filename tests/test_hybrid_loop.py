"""Hybrid AC laws in the closed loop: jumps in the one loop, eq. (8) between them, global reach.

* A smooth controller traces no jump: its loop body never calls ``jump`` and (where the
  integrator's checkout is present) its jaxpr is the one the loop had before hybrid laws.
* From the exact upside-down start of ``paper-case1`` (pi about e1, where eq. (13)'s torque
  vanishes) both hybrid compositions turn over at once: the fall stays under 10 m and the vehicle
  is upright within a few seconds; from the exact heading reversal ``Rz(pi)`` (an equilibrium of
  every smooth law) they turn the heading.
* A run starts the synergistic law's logic on the lowest potential at the initial attitude error.
* Along those runs, and one whose logic starts on a potential that its flow leaves by a jump at
  0.05 s, eq. (8) holds between jumps, ``wr, wr'`` are the time derivatives of ``Rr``, and
  the jump counter ``z.jumps`` counts changes of the logic variable ``z.logic``.
* Digital control jumps at the samples: native == XLA (the registry parametrisation of
  ``test_native.py`` also flies both hybrid controllers on both engines).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
import vtolpc.engines.native as _native
from _support import eq8_residuals
from test_native import _assert_summaries_equal
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.model.vehicle import State
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.loop import LoopParams, LoopShape, closed_loop
from vtolpc.sim.recorders import Log, Tolerance
from vtolpc.sim.spec import Timing
from vtolpc.verify.sampling import sample_initial_conditions

DT, T_FINAL = 2e-3, 6.0
UPSIDE_DOWN = np.diag([1.0, -1.0, -1.0])
HYBRID = ("synergistic-ac", "hysteretic-ac")


def _stack(states):
    """ControllerStates (one per sample) as one of (B, ...) arrays."""
    return jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(x) for x in a]), *states)


def _leaves_equal(a, b):
    """Two ControllerStates are equal part by part (same names, same values)."""
    assert a.named().keys() == b.named().keys()
    for name, part in a.named().items():
        np.testing.assert_array_equal(np.asarray(part), np.asarray(b.named()[name]), err_msg=name)


def test_a_smooth_controller_traces_no_jump(monkeypatch):
    def refuse(self, state, z):
        raise AssertionError("a smooth controller's loop called jump")

    sc = get_scenario("paper-case1")
    ctl = build_comparison_controller("paper", sc)
    assert not ctl.hybrid
    monkeypatch.setattr(type(ctl), "jump", refuse)  # the composition's own jump map
    s0 = State(np.ones(3), np.zeros(3), np.eye(3), np.zeros(3))
    with pytest.raises(AssertionError, match="called jump"):  # the patch is in place
        ctl.jump(s0, ctl.initial_state())
    for control, sub in (("continuous", 1), ("digital", 4)):
        prog = closed_loop(LoopParams(ctl, sc.vehicle, 1e-3, (1e5, 1e4, 1e4)), Log(), LoopShape(control, sub, 8))
        jax.make_jaxpr(prog.body)(prog.init(s0, ctl.initial_state()))


@settings(max_examples=10)
@given(st.integers(0, 2**31 - 1))
def test_the_synergistic_logic_starts_on_the_lowest_potential_of_the_initial_error(seed):
    """At rest at ``x*`` the reference is ``R*`` (the hover thrust along ``-R* e3``), so the error
    is ``R*^T R``; ``z(0)``'s logic is the index of the lowest potential there."""
    sc = get_scenario("paper-case1")
    ctl = build_comparison_controller("synergistic-ac", sc)
    R = SciRot.random(random_state=seed).as_matrix()
    Rs = np.asarray(ctl.target.attitude)
    z0 = ctl.initial_state(State(np.asarray(ctl.target.position), np.zeros(3), R, np.zeros(3)))
    U = np.asarray(ctl.attitude.potentials(Rs.T @ R))
    assert z0.hybrid and np.asarray(z0.logic).shape == (1,)
    assert float(z0.logic[0]) == float(np.argmin(U)) and float(z0.jumps) == 0.0


def test_each_batch_sample_starts_from_its_own_initial_logic():
    """``batch_summaries`` without ``z0`` starts every sample from ``initial_state`` of its own
    state: the same summaries as the batch given those states, computed one by one (samples
    whose lowest potential differs, so a logic shared across samples would show)."""
    sc = get_scenario("paper-case1")
    ctl = build_comparison_controller("synergistic-ac", sc)
    ic = sample_initial_conditions(8, np.asarray(sc.initial.x), seed=3)
    R = ic.rotations()
    z0 = _stack([ctl.initial_state(State(ic.x[i], ic.v[i], R[i], ic.w[i])) for i in range(8)])
    assert len(set(z0.logic[:, 0])) > 1, "the samples all start on one potential: the check would see nothing"
    timing = Timing(0.3, 1e-3, "digital", 1000.0)
    state = State(ic.x, ic.v, R, ic.w)
    tol = Tolerance(eps_x=0.05, eps_R_deg=2.0)
    default, _ = batch_summaries(ctl, sc.vehicle, state, timing, tolerance=tol)
    given_z0, _ = batch_summaries(ctl, sc.vehicle, BatchStart(state, z0=z0), timing, tolerance=tol)
    assert set(default) == set(given_z0) and "switches" in default
    for k in given_z0:
        np.testing.assert_array_equal(default[k], given_z0[k], err_msg=k)


@pytest.fixture(scope="module", params=HYBRID)
def runs(request):
    """``(name, {start: (controller, trajectory)})``: a hybrid composition from the exact upside-down
    start of paper-case1 and from the exact heading reversal, 6 s at 2 ms (one compiled simulator),
    and from pi about e2 with the logic started at ``z = 1`` instead of the value chosen at the start
    (for the synergistic law, ``U_1``, whose flow enters the jump set at 0.05 s: a jump inside the
    logged run)."""
    case1, reversal = get_scenario("paper-case1"), get_scenario("heading-reversal")
    starts = {
        "upside-down": (case1, State(case1.initial.x, case1.initial.v, UPSIDE_DOWN, case1.initial.w), False),
        "heading-reversal": (reversal, reversal.initial, False),
        "jump": (case1, State(case1.initial.x, case1.initial.v, np.diag([-1.0, 1.0, -1.0]), case1.initial.w), True),
    }
    out = {}
    for start, (sc, s0, set_logic) in starts.items():
        ctl = build_comparison_controller(request.param, sc)
        z0 = None
        if set_logic:
            z0 = ctl.initial_state()
            # the synergistic q; for the quaternion law m = (1, 0, 0, 0), its default
            z0 = z0.replace(logic=z0.logic.at[0].set(1.0))
        out[start] = (
            ctl,
            v.simulate(ctl, s0, timing=Timing(t_final=T_FINAL, dt=DT), plant=sc.vehicle, engine="xla", z0=z0),
        )
    return request.param, out


@pytest.mark.slow
def test_upside_down_start_falls_less_than_10_m_and_turns_over(runs):
    _, traj = runs[1]["upside-down"]
    fall = traj.x[:, 2].max() - traj.x[0, 2]  # e3 points down
    assert fall < 10.0
    tilt = np.degrees(np.arccos(np.clip(traj.R[:, 2, 2], -1, 1)))
    assert tilt[0] == pytest.approx(180.0) and tilt[-1] < 5.0


@pytest.mark.slow
def test_heading_reversal_turns_the_heading(runs):
    ctl, traj = runs[1]["heading-reversal"]
    Rs = np.asarray(ctl.target.attitude)
    angle = lambda R: np.degrees(np.arccos(np.clip((np.trace(Rs.T @ R) - 1) / 2, -1, 1)))  # noqa: E731
    assert angle(traj.R[0]) == pytest.approx(180.0)
    assert angle(traj.R[-1]) < 5.0
    assert np.linalg.norm(traj.x[-1] - np.asarray(ctl.target.position)) < 0.5


@pytest.mark.slow
@pytest.mark.parametrize("start", ["upside-down", "heading-reversal", "jump"])
def test_eq8_holds_between_jumps_and_the_counter_counts_them(runs, start):
    name, (ctl, traj) = runs[0], runs[1][start]
    logic = np.asarray(traj.z.logic)
    count = traj.jumps
    assert logic.shape == (len(traj), ctl.attitude.logic_dim) and count.shape == (len(traj),)
    if name == "synergistic-ac":
        changed = np.any(logic[1:] != logic[:-1], axis=1)
        np.testing.assert_array_equal(np.diff(count), changed.astype(float))  # one count per change of q
    else:  # the memory m = h Q follows the motion; a jump reverses it
        flips = np.sum(logic[1:] * logic[:-1], axis=1) < 0
        np.testing.assert_array_equal(np.diff(count), flips.astype(float))
    jumps = np.flatnonzero(np.diff(count) > 0) + 1  # samples whose logic differs from the previous one
    if name == "synergistic-ac" and start == "jump":
        assert len(jumps) >= 1  # the check below then spans a jump
    # no chattering: without noise a few jumps (each lowers V by delta), far apart
    assert len(jumps) <= 2 and np.all(np.diff(traj.t[jumps]) > 0.1)
    # a central difference at sample k uses k - 1 and k + 1: drop the samples next to a jump
    near = np.zeros(len(traj.t) - 2, bool)
    for j in jumps:
        near[max(0, j - 3) : j + 2] = True
    for what, (res, tol, _) in eq8_residuals(traj, v.Vehicle.paper().inertia, DT).items():
        ok = (res <= tol) | near
        assert np.all(ok), f"{what}: residual {res[~ok].max():.3g} between jumps"


@pytest.mark.slow
@pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")
def test_jumps_at_step_boundaries_are_the_same_on_both_engines():
    """Continuous control (the digital case is in test_native.py): the special attitudes, which
    make the synergistic law jump at its first step, and random ones; the jump counts agree."""
    sc = get_scenario("paper-case1")
    ic = sample_initial_conditions(13, np.asarray(sc.initial.x), seed=3)
    timing = Timing(0.3, 1e-3, "continuous", None)
    ctl = build_comparison_controller("synergistic-ac", sc)
    z0 = _stack([ctl.initial_state()] * len(ic.x))  # q = 0: the specials jump at once
    start = BatchStart(State(ic.x, ic.v, ic.rotations(), ic.w), z0=z0)
    native, rep = batch_summaries(ctl, sc.vehicle, start, timing, engine="native")
    assert rep.engine == "native"
    xla, rep = batch_summaries(ctl, sc.vehicle, start, timing, engine="xla")
    assert rep.engine == "xla"
    assert np.any(xla["switches"] > 0)
    _assert_summaries_equal(native, xla, 1e-9)


@pytest.mark.parametrize("control", ["continuous", "digital"])
def test_the_jump_map_acts_before_the_first_feedback(control):
    """A run whose initial logic is in the jump set at its initial attitude: the loop applies the
    composition's jump map at the start (of the first step, or the first sample) before it
    evaluates the feedback, so the first logged ``z`` is the jumped one, its counter at one, and
    the first command is the feedback at that ``z``."""
    sc = get_scenario("paper-case1")
    ctl = build_comparison_controller("synergistic-ac", sc)
    s0 = State(
        sc.initial.x, sc.initial.v, SciRot.from_rotvec(2.8 * np.array([0.6, 0.8, 0.0])).as_matrix(), sc.initial.w
    )
    z0 = ctl.initial_state()  # q = 0
    jumped = ctl.jump(s0, z0)
    assert float(jumped.jumps) == 1.0 and float(jumped.logic[0]) != float(z0.logic[0])
    rate = None if control == "continuous" else 100.0
    traj = v.simulate(ctl, s0, timing=Timing(t_final=0.05, control=control, control_rate=rate), z0=z0, engine="xla")
    _leaves_equal(jax.tree_util.tree_map(lambda a: np.asarray(a)[0], traj.z), jumped)
    assert traj.jumps[0] == 1.0
    np.testing.assert_allclose(float(np.asarray(traj.u)[0]), float(ctl(s0, jumped).thrust), rtol=1e-13)

"""References as functions of time (``vtolpc.references``): derivatives, minimum snap, checks.

Properties, not examples: the AD jet agrees with closed forms (line, circle, ellipse, figure eight,
helix) and with finite differences (every reference); the minimum-snap curve interpolates its
waypoints, is continuous up to snap (in fact C^6) at the joins, and no other interpolant with the
same waypoints and end conditions has a smaller snap cost; the smoothstep's derivatives 1-4 vanish
at both ends; bad input is one line naming the field; everything traces under ``jit``.
"""

from __future__ import annotations

import pathlib
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.polynomial import polynomial as npoly

import vtolpc as vp
from vtolpc.control.pmpc.tracking_authority import (
    TrackingAuthorityError,
    check_tracking_authority,
    required_acceleration,
)
from vtolpc.references import (
    AbstractReference,
    Circle,
    ConstantHeading,
    Ellipse,
    Helix,
    Lemniscate,
    Line,
    MinimumSnap,
    PiecewisePolynomial,
    SetPoint,
    SmoothStep,
    SplineHeading,
    VelocityHeading,
    read_waypoints_csv,
    time_derivatives,
)
from vtolpc.references.minimum_snap import hermite_segments, snap_cost

ORDER = 4
PLANES = ["xy", "xz", "yz", [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]]]


@eqx.filter_jit
def _compiled_jet(reference, t, order):
    return reference.jet(t, order)


def _jet(reference, t, order=ORDER):
    """The jet as NumPy arrays (compiled once per reference structure: the examples stay fast)."""
    j = _compiled_jet(reference, jnp.asarray(t, dtype=float), order)
    return np.asarray(j.position), np.asarray(j.heading)


def _rotate(c, s, k):
    """``(cos(theta + k pi/2), sin(theta + k pi/2))`` from ``(cos theta, sin theta)``."""
    for _ in range(k % 4):
        c, s = -s, c
    return c, s


# --------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("plane", PLANES)
@pytest.mark.parametrize("t", [0.0, 0.7, 3.1])
def test_circle_and_ellipse_derivatives_match_closed_form(plane, t):
    centre, period, phase = np.array([1.0, -2.0, -3.0]), 4.0, 0.3
    w = 2 * np.pi / period
    for ref, (a, b) in [
        (Circle(centre, 1.5, period, plane, phase), (1.5, 1.5)),
        (Ellipse(centre, (2.0, 0.5), period, plane, phase), (2.0, 0.5)),
    ]:
        u, v = np.asarray(ref.axes)
        pos, _ = _jet(ref, t)
        th = w * t + phase
        for k in range(ORDER + 1):
            c, s = _rotate(np.cos(th), np.sin(th), k)
            expected = (centre if k == 0 else 0) + w**k * (a * c * u + b * s * v)
            np.testing.assert_allclose(pos[k], expected, rtol=1e-12, atol=1e-12)


def test_figure_eight_derivatives_match_closed_form():
    ref = Lemniscate([0.0, 0.0, -2.0], 3.0, 8.0, half_width=1.0, phase=0.2)
    w = 2 * np.pi / 8.0
    for t in [0.0, 1.3, 5.9]:
        pos, _ = _jet(ref, t)
        th = w * t + 0.2
        for k in range(ORDER + 1):
            _, s1 = _rotate(np.cos(th), np.sin(th), k)
            _, s2 = _rotate(np.cos(2 * th), np.sin(2 * th), k)
            expected = np.array([3.0 * w**k * s1, 1.0 * (2 * w) ** k * s2, 0.0]) + (
                np.array([0, 0, -2.0]) if k == 0 else 0
            )
            np.testing.assert_allclose(pos[k], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("climb", [0.0, 0.8, -0.5])
def test_helix_derivatives_match_closed_form_and_climbing_decreases_z(climb):
    ref = Helix([0.5, 0.0, -1.0], 2.0, 6.0, climb, phase=1.0)
    w = 2 * np.pi / 6.0
    for t in [0.0, 2.2]:
        pos, _ = _jet(ref, t)
        th = w * t + 1.0
        for k in range(ORDER + 1):
            c, s = _rotate(np.cos(th), np.sin(th), k)
            expected = 2.0 * w**k * np.array([c, s, 0.0])
            expected += {0: np.array([0.5, 0.0, -1.0 - climb * t]), 1: np.array([0.0, 0.0, -climb])}.get(k, 0.0)
            np.testing.assert_allclose(pos[k], expected, rtol=1e-12, atol=1e-12)


def test_line_is_constant_velocity():
    ref = Line([1.0, 2.0, -3.0], [0.5, -1.0, -0.2], start_time=2.0)
    pos, heading = _jet(ref, 5.0)
    np.testing.assert_allclose(pos[0], [2.5, -1.0, -3.6], rtol=1e-14)
    np.testing.assert_allclose(pos[1], [0.5, -1.0, -0.2], rtol=1e-14)
    np.testing.assert_array_equal(pos[2:], 0.0)
    np.testing.assert_array_equal(heading, 0.0)


def test_velocity_heading_on_a_horizontal_circle_is_the_tangent():
    """e3 down: a positive yaw rate; psi = theta + pi/2, psi' = 2 pi / T, higher derivatives 0."""
    ref = Circle([0.0, 0.0, -1.0], 2.0, 5.0, heading="velocity")
    w = 2 * np.pi / 5.0
    for t in [0.0, 1.1, 4.0]:
        _, psi = _jet(ref, t)
        assert np.cos(psi[0] - (w * t + np.pi / 2)) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(psi[1:], [w, 0, 0, 0], atol=1e-10)


def test_set_point_is_todays_target():
    target = vp.Target([1.0, -2.0, -3.0], vp.rotation_from_rpy(0.0, 0.0, 0.7))
    sp = SetPoint.from_target(target)
    np.testing.assert_allclose(np.asarray(sp.target().attitude), np.asarray(target.attitude), atol=1e-15)
    np.testing.assert_array_equal(np.asarray(sp.target().position), np.asarray(target.position))
    pos, psi = _jet(sp, 12.3)
    np.testing.assert_array_equal(pos[0], [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(pos[1:], 0.0)
    assert psi[0] == pytest.approx(0.7) and np.all(psi[1:] == 0.0)


# --------------------------------------------------------------------------- finite differences
def _fd_stencil(f, t, h):
    """Five-point central difference of ``f`` at ``t`` (error O(h^4))."""
    values = [np.asarray(f(t + k * h)) for k in (-2, -1, 1, 2)]
    return (values[0] - 8 * values[1] + 8 * values[2] - values[3]) / (12 * h)


def _reference_zoo():
    waypoints = [[0.0, 0.0, 0.0], [2.0, 1.0, -1.0], [3.0, -1.0, -2.0], [1.0, 0.5, -1.5]]
    return {
        "set-point": SetPoint([1.0, 2.0, 3.0], 0.4),
        "line": Line([0.0, 0.0, -1.0], [1.0, 0.5, -0.2], heading="velocity"),
        "circle": Circle([0.0, 0.0, -1.0], 2.0, 7.0, heading="velocity"),
        "circle-xz": Circle([0.0, 0.0, -1.0], 2.0, 7.0, plane="xz", heading=0.3),
        "ellipse": Ellipse([1.0, 0.0, -1.0], (3.0, 1.0), 9.0, heading="velocity"),
        "figure-eight": Lemniscate([0.0, 0.0, -2.0], 3.0, 10.0, heading=VelocityHeading(offset=0.5)),
        "helix": Helix([0.0, 0.0, -1.0], 1.5, 6.0, 0.4, heading="velocity"),
        "smoothstep": SmoothStep([0.0, 0.0, 0.0], SetPoint([3.0, -1.0, -2.0], 1.2), 4.0, start_time=1.0),
        "min-snap": MinimumSnap([0.0, 1.5, 3.0, 5.0], waypoints, heading=0.2),
        "min-snap-yaw": MinimumSnap([0.0, 1.5, 3.0, 5.0], waypoints, heading=[0.0, 3.0, -3.0, 1.0]),
    }


@pytest.mark.parametrize("name", list(_reference_zoo()))
def test_every_derivative_is_the_rate_of_the_one_below(name):
    """Row k of the jet is the finite-difference rate of row k - 1 (position and heading)."""
    ref = _reference_zoo()[name]
    lo, hi = ref.span()
    times = [lo + 0.31 * (hi - lo) + 0.37, lo + 0.77 * (hi - lo) + 0.05]
    h = 1e-3
    jet = jax.jit(lambda s: ref.jet(s, ORDER))
    for t in times:
        pos, psi = (np.asarray(a) for a in jet(t))
        for k in range(1, ORDER + 1):
            fd_pos = _fd_stencil(lambda s, k=k: jet(s).position[k - 1], t, h)
            scale = max(1.0, np.max(np.abs(pos[k])))
            np.testing.assert_allclose(pos[k], fd_pos, atol=2e-7 * scale, err_msg=f"{name} d^{k}x at t={t}")
            fd_psi = _fd_stencil(lambda s, k=k, t=t: np.unwrap([jet(t).heading[k - 1], jet(s).heading[k - 1]])[1], t, h)
            np.testing.assert_allclose(
                psi[k], fd_psi, atol=2e-7 * max(1.0, abs(psi[k])), err_msg=f"{name} d^{k}psi at t={t}"
            )


# --------------------------------------------------------------------------- minimum snap
@st.composite
def waypoint_sets(draw, min_size=2, max_size=6):
    """Waypoints with segment durations within a factor 5 of each other: a time allocation a planner
    would make (a 20:1 allocation makes the polynomial coefficients, and so their rounding, large)."""
    n = draw(st.integers(min_size, max_size))
    durations = draw(st.lists(st.floats(0.5, 2.5, allow_subnormal=False), min_size=n - 1, max_size=n - 1))
    start = draw(st.floats(-5.0, 5.0, allow_subnormal=False))
    times = start + np.concatenate([[0.0], np.cumsum(durations)])
    coords = draw(st.lists(st.floats(-10.0, 10.0, allow_subnormal=False), min_size=3 * n, max_size=3 * n))
    return times, np.array(coords).reshape(n, 3)


def _derivative_scale(times, waypoints, order):
    """A size for derivatives ``0..order`` of a curve through the waypoints: ``max|p|`` and
    ``max|p_{i+1} - p_i| / min T^k`` (never 0, so that "relative" means something at a zero)."""
    step = max(np.max(np.abs(np.diff(waypoints, axis=0))), 1.0)
    return np.concatenate(
        [[max(1.0, np.max(np.abs(waypoints)))], step / np.min(np.diff(times)) ** np.arange(1, order + 1)]
    )


@eqx.filter_jit
def _compiled_segment_jet(curve, k, t, order):
    return jnp.stack(time_derivatives(lambda s: curve(s, segment=k), t, order))


def _segment_jet(ref: MinimumSnap, k: int, t, order):
    """Derivatives of segment ``k``'s polynomial at ``t`` (a one-sided limit at a join)."""
    return np.asarray(_compiled_segment_jet(ref.curve, jnp.asarray(k), jnp.asarray(t, dtype=float), order))


@given(waypoint_sets())
def test_min_snap_interpolates_and_rests_at_both_ends(data):
    times, waypoints = data
    ref = MinimumSnap(times, waypoints)
    scale = _derivative_scale(times, waypoints, 3)
    # each waypoint starts a segment (s = 0: the constant coefficient, exact); the last ends one
    # (s = 1: a sum of coefficients, exact to rounding, which the coefficients of a short segment amplify)
    at = np.stack([_jet(ref, t)[0][0] for t in times])
    np.testing.assert_array_equal(at[:-1], waypoints[:-1])
    np.testing.assert_allclose(at[-1], waypoints[-1], atol=1e-9 * scale[0])
    for t in (times[0], times[-1]):
        assert np.all(np.abs(_jet(ref, t)[0][1:4]) <= 1e-11 * scale[1:, None])
    # held outside [t0, tN]: every derivative exactly zero
    before, after = _jet(ref, times[0] - 3.0)[0], _jet(ref, times[-1] + 3.0)[0]
    np.testing.assert_array_equal(before, np.vstack([waypoints[0], np.zeros((4, 3))]))
    np.testing.assert_array_equal(after[1:], 0.0)
    np.testing.assert_allclose(after[0], waypoints[-1], atol=1e-9 * scale[0])


@given(waypoint_sets(min_size=3))
def test_min_snap_is_continuous_up_to_snap_across_joins(data):
    """Left and right limits of x*, ..., x*'''' (and x*^(5), x*^(6): the optimum is C^6) agree to
    1e-9 relative to that derivative's size at the joins."""
    times, waypoints = data
    ref = MinimumSnap(times, waypoints)
    left = np.stack([_segment_jet(ref, k - 1, times[k], 6) for k in range(1, len(times) - 1)])
    right = np.stack([_segment_jet(ref, k, times[k], 6) for k in range(1, len(times) - 1)])
    scale = np.maximum(np.max(np.abs(left), axis=(0, 2)), _derivative_scale(times, waypoints, 6))
    jump = np.max(np.abs(left - right), axis=(0, 2)) / scale
    assert np.all(jump <= 1e-9), jump


@eqx.filter_jit
def _snap(curve, ts):
    return jax.vmap(lambda t: time_derivatives(curve, t, 4)[4])(ts)


def _gauss_snap_cost(curve, breaks, nodes=8):
    """The snap cost (M1) by Gauss-Legendre per segment (exact to degree 15), the snap by AD:
    independent of the closed form (M2)."""
    s, w = np.polynomial.legendre.leggauss(nodes)
    a, b = np.asarray(breaks[:-1])[:, None], np.asarray(breaks[1:])[:, None]
    ts = (0.5 * (a + b) + 0.5 * (b - a) * s).ravel()
    snap = np.asarray(_snap(curve, jnp.asarray(ts))).reshape(len(breaks) - 1, nodes, -1)
    return float(np.sum(0.5 * (b - a)[:, :, None] * w[None, :, None] * snap**2))


def _hermite9(times, knots):
    """Degree-9 segments (coefficients in s) with derivatives 0..4 ``knots`` (N + 1, 5, dim) at the
    joins: a C^4 interpolant, built here with NumPy's polynomial derivatives."""
    basis = np.eye(10)
    rows = [npoly.polyval(x, npoly.polyder(basis[i], j)) for x in (0.0, 1.0) for j in range(5) for i in range(10)]
    A = np.array(rows).reshape(10, 10)  # row (end, j), column power i
    coefficients = []
    for k, T in enumerate(np.diff(times)):
        d = np.concatenate([knots[k], knots[k + 1]]) * (T ** np.tile(np.arange(5), 2))[:, None]
        coefficients.append(np.linalg.solve(A, d))
    return np.array(coefficients)


@given(waypoint_sets(min_size=3, max_size=5), st.integers(0, 2**32 - 1))
def test_min_snap_cost_is_below_every_other_interpolant(data, seed):
    times, waypoints = data
    rng = np.random.default_rng(seed)
    ref = MinimumSnap(times, waypoints)
    best = ref.snap_cost()
    assert best == pytest.approx(_gauss_snap_cost(ref.curve, times), rel=1e-9)
    knots = np.asarray(ref.knots)
    scale = _derivative_scale(times, waypoints, 4)
    # (a) perturbing the free interior derivatives 1..3 raises the cost, quadratically (stationarity)
    delta = np.zeros_like(knots)
    delta[1:-1, 1:] = rng.normal(size=delta[1:-1, 1:].shape) * scale[1:4, None]
    costs = {}
    for eps in (-1e-3, 1e-3, 0.3):
        perturbed = knots + eps * delta
        costs[eps] = snap_cost(times, perturbed)
        curve = PiecewisePolynomial(times, hermite_segments(times, perturbed))
        assert costs[eps] == pytest.approx(_gauss_snap_cost(curve, times), rel=1e-8)
        assert costs[eps] > best
    rise = costs[1e-3] - best
    assert costs[-1e-3] - best == pytest.approx(rise, rel=1e-4)  # no first-order term
    # (b) a C^4 degree-9 interpolant with random interior derivatives 1..4 and end snap costs more
    knots9 = np.zeros((len(times), 5, 3))
    knots9[:, 0] = waypoints
    knots9[1:-1, 1:4] = knots[1:-1, 1:] + rng.normal(size=(len(times) - 2, 3, 3)) * scale[1:4, None]
    knots9[1:-1, 4] = rng.normal(size=(len(times) - 2, 3)) * scale[4]
    knots9[[0, -1], 4] = rng.normal(size=(2, 3)) * scale[4]
    rival = PiecewisePolynomial(times, _hermite9(times, knots9))
    # it interpolates too, to the rounding of its coefficients (which grow with its random derivatives)
    assert np.max(np.abs(np.asarray(jax.vmap(rival)(jnp.asarray(times))) - waypoints)) <= 1e-9 * max(
        1.0, np.max(np.abs(waypoints))
    ) + 1e-13 * sum(np.max(np.abs(knots9[:, k])) * np.max(np.diff(times)) ** k for k in range(5))
    assert _gauss_snap_cost(rival, times) > best


def test_min_snap_between_two_points_is_the_rest_to_rest_septic():
    """One segment: every derivative is fixed, x* = p0 + (p1 - p0)(35 s^4 - 84 s^5 + 70 s^6 - 20 s^7)."""
    ref = MinimumSnap([1.0, 3.0], [[0.0, 0.0, 0.0], [2.0, -4.0, 6.0]])
    s = 0.3
    blend = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    np.testing.assert_allclose(np.asarray(ref.position(1.0 + 2.0 * s)), blend * np.array([2.0, -4.0, 6.0]), rtol=1e-12)


def test_min_snap_yaw_waypoints_are_unwrapped_and_interpolated():
    times, wp = [0.0, 2.0, 4.0], [[0, 0, 0], [1, 1, -1], [2, 0, -1]]
    yaw = [3.0, -3.0, 3.0]  # -3 is 3 + (2 pi - 6) ahead, not 6 rad back
    ref = MinimumSnap(times, wp, heading=yaw)
    psi = np.asarray(jax.vmap(ref.heading)(jnp.asarray(times)))
    np.testing.assert_allclose(psi, np.unwrap(yaw), atol=1e-12)
    assert np.max(np.abs(np.diff(psi))) < 0.3
    np.testing.assert_allclose(_jet(ref, 0.0, 3)[1][1:], 0.0, atol=1e-12)


def test_min_snap_from_csv_equals_python(tmp_path):
    times = [0.0, 1.0, 2.5, 4.0]
    wp = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, -1.0], [2.0, 2.0, -2.0], [0.0, 1.0, -1.0]])
    yaw = [0.0, 0.5, 1.0, 0.2]
    with_yaw = tmp_path / "path.csv"
    with_yaw.write_text(
        "t,x,y,z,yaw\n# comment\n"
        + "".join(f"{t},{p[0]},{p[1]},{p[2]},{y}\n" for t, p, y in zip(times, wp, yaw))
        + "\n"
    )
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(f"{t}, {p[0]}, {p[1]}, {p[2]}\n" for t, p in zip(times, wp)))
    ts = jnp.linspace(-1.0, 5.0, 41)
    for path, python in [(with_yaw, MinimumSnap(times, wp, yaw)), (bare, MinimumSnap(times, wp, 0.7))]:
        loaded = MinimumSnap.from_csv(path) if path is with_yaw else MinimumSnap.from_csv(path, heading=0.7)
        for f in ("position", "heading"):
            np.testing.assert_array_equal(
                np.asarray(jax.vmap(getattr(loaded, f))(ts)), np.asarray(jax.vmap(getattr(python, f))(ts))
            )


# --------------------------------------------------------------------------- smoothstep
@pytest.mark.parametrize("start_time", [0.0, -2.5, 10.0])
def test_smoothstep_rests_exactly_at_both_ends(start_time):
    p0, p1 = SetPoint([1.0, 2.0, -3.0], -0.5), SetPoint([-4.0, 0.5, -8.0], 2.0)
    ref = SmoothStep(p0, p1, 3.0, start_time)
    for t, end in [(start_time, p0), (start_time + 3.0, p1), (start_time - 1.0, p0), (start_time + 4.0, p1)]:
        pos, psi = _jet(ref, t)
        np.testing.assert_allclose(pos[0], np.asarray(end.point), rtol=1e-15)
        assert psi[0] == pytest.approx(float(end.heading_rule.psi), abs=1e-15)
        assert np.all(np.abs(pos[1:]) <= 1e-12) and np.all(np.abs(psi[1:]) <= 1e-12), (pos, psi)
    pos, _ = _jet(ref, start_time + 1.5)
    peak = 315 / 128 * np.linalg.norm(np.asarray(p1.point - p0.point)) / 3.0
    assert np.linalg.norm(pos[1]) == pytest.approx(peak, rel=1e-12)


# --------------------------------------------------------------------------- jit and vmap
def test_references_trace_under_jit_and_vmap_without_retracing_for_new_parameters():
    traces = []

    @eqx.filter_jit
    def jets(ref, ts):
        traces.append(1)
        return jax.vmap(lambda t: ref.jet(t))(ts)

    ts = jnp.linspace(0.0, 3.0, 7)
    for ref in _reference_zoo().values():
        got = jets(ref, ts)
        eager = _jet(ref, 1.5)
        np.testing.assert_allclose(np.asarray(got.position[3]), eager[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(got.heading[3]), eager[1], rtol=1e-12, atol=1e-12)
    before = len(traces)
    jets(Circle([1.0, 1.0, -1.0], 3.0, 2.0, heading="velocity"), ts)  # same structure: no new trace
    jets(MinimumSnap([0.0, 1.0, 2.0, 3.0], np.arange(12.0).reshape(4, 3)), ts)
    assert len(traces) == before
    assert isinstance(jax.jit(lambda t: Circle([0, 0, 0], 1.0, 1.0).position(t))(0.25), jax.Array)


# --------------------------------------------------------------------------- validation
def _raises(match, fn, *args, **kwargs):
    with pytest.raises(ValueError, match=match) as info:
        fn(*args, **kwargs)
    assert "\n" not in str(info.value)
    return info.value


_spun = SplineHeading(PiecewisePolynomial([0.0, 1.0], [[[0.0], [1.0]]]))  # psi* = t on [0, 1]


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: Circle([0, 0, 0], 0.0, 1.0), "Circle radius"),
        (lambda: Circle([0, 0, 0], 1.0, 0.0), "Circle period"),
        (lambda: Circle([0, 0, np.nan], 1.0, 1.0), "Circle centre"),
        (lambda: Circle([0, 0, 0], 1.0, 1.0, plane="xx"), "Circle plane"),
        (lambda: Circle([0, 0, 0], 1.0, 1.0, plane=[[1, 0, 0], [-2, 0, 0]]), "Circle plane"),
        (lambda: Ellipse([0, 0, 0], (1.0, 0.0), 1.0), "Ellipse semi_axes"),
        (lambda: Ellipse([0, 0, 0], (1.0, 1.0), -1.0), "Ellipse period"),
        (lambda: Lemniscate([0, 0, 0], 0.0, 1.0), "Lemniscate half_length"),
        (lambda: Helix([0, 0, 0], 1.0, 0.0, 0.1), "Helix period"),
        (lambda: Helix([0, 0, 0], 1.0, 1.0, np.inf), "Helix climb_rate"),
        (lambda: Line([0, 0, 0], [1, 0]), "Line velocity"),
        (lambda: SmoothStep([0, 0, 0], [1, 1, 1], 0.0), "SmoothStep duration"),
        (lambda: SmoothStep([0, 0, 0], [1, 1], 1.0), "SmoothStep end must have shape (3,)"),
        (
            lambda: SmoothStep(SetPoint(heading=_spun), [1, 1, 1], 1.0),
            "SmoothStep start must be a SetPoint with a constant heading",
        ),
        (lambda: SetPoint([0, 0, 0], heading="north"), "SetPoint heading must be a yaw angle"),
        (lambda: SetPoint([0, 0, 0], heading=np.nan), "SetPoint heading must be a finite number"),
        (lambda: Circle([0, 0, 0], 1.0, 1.0, heading=[0.0, 1.0]), "Circle heading must be a yaw angle"),
        (lambda: ConstantHeading(np.inf), "ConstantHeading psi"),
        (lambda: VelocityHeading(min_speed=0.0), "VelocityHeading min_speed"),
    ],
)
def test_bad_parameters_name_the_field(build, field):
    _raises(re.escape(field), build)


@pytest.mark.parametrize(
    "build, name",
    [
        (lambda h: SetPoint([0, 0, 0], heading=h), "SetPoint"),
        (lambda h: Line([0, 0, 0], [0, 0, -1], heading=h), "Line"),
        (lambda h: Circle([0, 0, 0], 1.0, 4.0, plane="yz", heading=h), "Circle"),
        (lambda h: Ellipse([0, 0, 0], (1.0, 2.0), 4.0, plane="xz", heading=h), "Ellipse"),
        (lambda h: MinimumSnap([0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [2, 1, 0]], heading=h), "MinimumSnap"),
    ],
)
def test_velocity_heading_where_the_horizontal_velocity_vanishes_is_rejected(build, name):
    err = _raises(rf"{name} heading 'velocity' is undefined at t = ", build, "velocity")
    t = float(re.search(r"at t = (\S+) s", str(err)).group(1))
    ref = build(0.0)
    assert np.hypot(*np.asarray(ref.velocity(t))[:2]) < 1e-2  # the named time is where it stops


@given(waypoint_sets(min_size=2, max_size=6), st.data())
def test_waypoint_times_must_increase_strictly(data, draw):
    times, wp = data
    i = draw.draw(st.integers(1, len(times) - 1))
    bad = times.copy()
    bad[i] = bad[i - 1] - draw.draw(st.sampled_from([0.0, 0.5]))
    _raises(
        rf"times must be strictly increasing: waypoint {i} has t = .* not after waypoint {i - 1}", MinimumSnap, bad, wp
    )


@given(waypoint_sets(min_size=2, max_size=6), st.data())
def test_non_finite_waypoints_are_named(data, draw):
    times, wp = data
    i = draw.draw(st.integers(0, len(times) - 1))
    j = draw.draw(st.integers(0, 2))
    bad = wp.copy()
    bad[i, j] = draw.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    _raises(rf"MinimumSnap waypoint {i} \(t = .* s\): position .* is not finite", MinimumSnap, times, bad)
    bad_t = times.copy()
    bad_t[i] = np.nan
    _raises(rf"MinimumSnap waypoint {i}: time t = nan is not finite", MinimumSnap, bad_t, wp)


def test_waypoint_count_and_shape_are_checked():
    _raises("at least two waypoints", MinimumSnap, [0.0], [[0, 0, 0]])
    _raises(r"waypoints must have shape \(3, 3\)", MinimumSnap, [0.0, 1.0, 2.0], [[0, 0, 0], [1, 1, 1]])
    _raises(r"yaw must have shape \(2,\)", MinimumSnap, [0.0, 1.0], [[0, 0, 0], [1, 1, 1]], heading=[0.0, 1.0, 2.0])
    _raises(
        r"waypoint 1 \(t = 1 s\): yaw nan is not finite",
        MinimumSnap,
        [0.0, 1.0],
        [[0, 0, 0], [1, 1, 1]],
        heading=[0.0, np.nan],
    )


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,x,y,z\n0,0,0,0\n1,1,1\n", r"bad\.csv line 3: expected 4 columns"),
        ("0,0,0,0\n1,1,1,1,0.5\n", r"bad\.csv line 2: expected 4 columns"),
        ("t,x,y,z\n0,0,0,0\n1,1,one,1\n", r"bad\.csv line 3: column 'y' is not a number: 'one'"),
        ("t,x,y,w\n0,0,0,0\n", r"bad\.csv line 1: the header must be 't,x,y,z' or 't,x,y,z,yaw'"),
        ("t,x,y,z\n0,0,0,0\n", r"at least two waypoints"),
        ("# nothing\n\n", r"has no waypoints"),
        ("0,0,0,0\n2,1,1,1\n1,2,2,2\n", r"strictly increasing: bad\.csv line 3 has t = 1 s, not after bad\.csv line 2"),
        ("0,0,0,0\n1,nan,1,1\n", r"bad\.csv line 2 \(t = 1 s\): position .* is not finite"),
    ],
)
def test_bad_waypoint_files_name_the_line(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    _raises(match, MinimumSnap.from_csv, path)


def test_waypoint_file_problems_outside_the_rows(tmp_path):
    _raises("cannot read the waypoint file", read_waypoints_csv, tmp_path / "missing.csv")
    path = tmp_path / "yaw.csv"
    path.write_text("0,0,0,0,0\n1,1,1,1,1\n")
    _raises("has a yaw column, so heading must not also be given", MinimumSnap.from_csv, path, heading=0.5)


# --------------------------------------------------------------------------- tracking authority
def test_required_acceleration_of_a_circle_is_centripetal_plus_gravity():
    r, T = 3.0, 4.0
    ref = Circle([0.0, 0.0, -2.0], r, T)
    req = required_acceleration(ref, np.linspace(0.0, T, 33), gravity=9.81)
    centripetal = r * (2 * np.pi / T) ** 2
    np.testing.assert_allclose(np.linalg.norm(req.acceleration, axis=1), centripetal, rtol=1e-12)
    assert req.peak == pytest.approx(np.hypot(centripetal, 9.81), rel=1e-12)
    step = SmoothStep([0.0, 0.0, 0.0], [0.0, 0.0, -10.0], 4.0)  # a climb: peak thrust early, peak x*'' < 0
    grid = np.linspace(0.0, 4.0, 401)
    req = required_acceleration(step, grid)
    norms = np.linalg.norm(
        np.asarray(jax.vmap(lambda t: step.jet(t, 2).position[2])(jnp.asarray(grid))) - [0, 0, 9.81], axis=1
    )
    assert req.time == grid[np.argmax(norms)] and req.time < 2.0


def test_a_set_point_needs_the_hover_deficit_of_the_hover_analysis():
    law, vehicle = vp.NestedSaturation(), vp.Vehicle.paper()
    for rho in (0.8, 1.0, 10 / 9, 1.25):
        hover = law.hover_equilibrium(rho, vehicle).levels[0]
        track = check_tracking_authority(law, SetPoint([1.0, 2.0, -3.0]), vehicle, [0.0, 5.0], mass_ratio=rho).level
        assert track.needed == pytest.approx(hover.needed, abs=1e-12)
        assert track.available == pytest.approx(hover.available)
    with pytest.raises(vp.HoverAuthorityError):
        vp.check_hover_authority(law, vehicle, 1.6)
    _raises(
        r"component 3 \(M3\) must supply 5\.886 m/s\^2",
        check_tracking_authority,
        law,
        SetPoint(),
        vehicle,
        [0.0],
        mass_ratio=1.6,
    )


def test_a_reference_too_fast_for_the_saturation_is_rejected_naming_time_and_authority():
    law, vehicle = vp.NestedSaturation(), vp.Vehicle.paper()  # M = 5 m/s^2 per component
    ref = Lemniscate([0.0, 0.0, -2.0], 4.0, 6.0, half_width=3.0)  # y-acceleration peaks 3 (4 pi/6)^2 = 13.2 m/s^2
    grid = np.linspace(0.0, 6.0, 241)
    with pytest.raises(TrackingAuthorityError) as info:
        check_tracking_authority(law, ref, vehicle, grid)
    message, result = str(info.value), info.value.result
    accel = np.asarray(jax.vmap(lambda t: ref.jet(t, 2).position[2])(jnp.asarray(grid)))
    assert result.time == grid[np.argmax(np.abs(accel[:, 1]))]
    assert result.level.needed == pytest.approx(np.max(np.abs(accel[:, 1])), rel=1e-12)
    assert f"at t = {result.time:.6g} s" in message and "component 2 (M2)" in message
    assert "authority is 5 m/s^2" in message and "\n" not in message
    # the thrust it names: |x*'' - g e3| at that time, and that times the true mass m rho, in N
    a = np.asarray(ref.jet(jnp.asarray(result.time), 2).position[2]) - [0.0, 0.0, float(vehicle.gravity)]
    need = np.linalg.norm(a)
    assert f"(|.| = {need:.4g} m/s^2, {need * float(vehicle.mass) * result.mass_ratio:.4g} N)" in message
    slow = Lemniscate([0.0, 0.0, -2.0], 4.0, 30.0, half_width=3.0)
    ok = check_tracking_authority(law, slow, vehicle, np.linspace(0.0, 30.0, 241), mass_ratio=(0.9, 1.1), reserve=1.0)
    assert ok.ok and ok.level.available == 4.0
    said = ok.describe()
    assert (
        f"within its authority 4 m/s^2 (margin {4.0 - ok.level.needed:.4g} m/s^2)" in said and "shortfall" not in said
    )


def test_tracking_authority_input_checks():
    law, vehicle, ref = vp.NestedSaturation(), vp.Vehicle.paper(), SetPoint()
    with pytest.raises(TypeError, match="LinearPD has no outer saturation"):
        check_tracking_authority(vp.LinearPD(), ref, vehicle, [0.0])
    _raises(
        "mass_ratio must be m_true/m_nominal > 0", check_tracking_authority, law, ref, vehicle, [0.0], mass_ratio=-1.0
    )
    _raises("reserve must be a finite number >= 0", check_tracking_authority, law, ref, vehicle, [0.0], reserve=-1.0)
    _raises("t_grid must be a non-empty 1-D array", required_acceleration, ref, [])
    with pytest.raises(TypeError, match="nominal must be a Vehicle .*, got str"):
        check_tracking_authority(law, ref, "paper", [0.0])
    with pytest.raises(TypeError, match="reference must be an AbstractReference"):
        required_acceleration(lambda t: t, [0.0])
    assert isinstance(ref, AbstractReference) and isinstance(ref.heading_rule, ConstantHeading)


def test_the_documented_example_runs():
    doc = pathlib.Path(__file__).resolve().parents[1] / "docs" / "references.md"
    (block,) = re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.DOTALL)
    namespace: dict = {}
    exec(compile(block, str(doc), "exec"), namespace)
    assert namespace["jets"].position.shape == (101, ORDER + 1, 3)


def test_required_acceleration_of_a_set_point_is_standard_gravity():
    """A set point needs no acceleration: the thrust per unit mass is ``-g e3`` with the default
    ``g = 9.81`` m/s^2, its peak ``g`` at the grid's first time (the first of equal values)."""
    req = required_acceleration(SetPoint([1.0, 2.0, -3.0]), [0.0, 1.0, 2.5])
    assert req.gravity == 9.81
    np.testing.assert_array_equal(req.acceleration, 0.0)
    np.testing.assert_array_equal(req.specific_thrust, [[0.0, 0.0, -9.81]] * 3)
    assert req.peak == 9.81 and req.time == 0.0 and req.index == 0
    assert required_acceleration(SetPoint(), [0.0], gravity=3.7).peak == 3.7


def test_authority_reports_are_immutable_records():
    """What the hover and tracking authority checks return cannot be changed after the fact: a
    report read later (or cached) says what the check found."""
    import dataclasses

    law, vehicle = vp.NestedSaturation(), vp.Vehicle.paper()
    hover = law.hover_equilibrium(1.0, vehicle)
    track = check_tracking_authority(law, SetPoint(), vehicle, [0.0, 1.0])
    req = required_acceleration(SetPoint(), [0.0, 1.0])
    for record, field in ((hover, "mass_ratio"), (hover.levels[0], "needed"), (track, "time"), (req, "gravity")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(record, field, 0.0)

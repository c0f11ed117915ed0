"""Integral action and anti-windup: the PMPC laws (9), (10), (11) under a mass error.

Three layers:

* the point mass ``x' = v, m v' = m g e3 + Td(x, v, z)``, ``z' = phi`` (integrated here by a
  small RK4, jitted once per law structure; the law only sees its nominal mass ``m_hat``):
  global convergence from random initial conditions, convergence to the analytic hover
  equilibrium under a mass error, the linearisation (erratum in eq. 11);
* the hover-authority analysis (:func:`vtolpc.check_hover_authority`), checked against the laws
  themselves and against simulation;
* the full vehicle (``@pytest.mark.slow``): the ``mass-mismatch`` scenario (paper case 1, plant
  2 kg) with a 10 % and a 20 % light nominal mass, and the error dynamics of eq. (8).
"""

from __future__ import annotations

import functools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vtolpc
from _support import pid_tanh_offset, static_offset, tanh_level_inverse
from vtolpc.analysis import compare_position_laws, position_law_metrics, settling_time, simulate_position_laws
from vtolpc.control.pmpc.authority import HoverAuthorityError, check_hover_authority, hover_deficit
from vtolpc.control.pmpc.paper import NestedSaturation, NestedSaturationIntegral, SaturatedPID
from vtolpc.control.registry import PMPC_LAWS, SATURATIONS, UnknownLaw, build_pmpc, build_saturation
from vtolpc.control.saturation import LinearZoneSaturation, TanhSaturation
from vtolpc.control.state import ControllerState
from vtolpc.plots import plot_position_error_overlay
from vtolpc.sim.spec import Timing

G = 9.81
J_PAPER = 1.2416 * np.eye(3)
E3 = np.array([0.0, 0.0, 1.0])


def vehicle(mass):
    return vtolpc.Vehicle(mass, J_PAPER, G)


NOMINAL = vehicle(1.8)  # the mass-mismatch scenario's controller model; the plant is 2 kg


def _d(rho):
    """The hover deficit ``g (rho - 1)`` (m/s^2) for ``rho = m_true / m_nominal``."""
    return G * (rho - 1.0)


LAWS = {
    "nested-saturation": NestedSaturation(),  # eq. (9), paper gains
    "nested-integral": NestedSaturationIntegral(),  # eq. (10), default gains
    "pid-tanh": SaturatedPID(),  # eq. (11), M tanh(s/M)
    "pid-linear-zone": SaturatedPID(saturation=LinearZoneSaturation(5.0, 3.0)),  # eq. (11), exact linear zone
}
INTEGRAL_ZERO_OFFSET = ("nested-integral", "pid-linear-zone")


# ----------------------------------------------------------------------------- point mass
def _field(law, nominal, m_true, y):
    x, v, z = y
    Td = law.thrust(x, v, z, nominal)
    return v, G * E3 + Td / m_true, law.integral_rate(x, v, z, nominal)


@functools.partial(jax.jit, static_argnames=("n_steps",))
def _point_mass(law, nominal, m_true, x0, v0, z0, dt, n_steps):
    """Classical RK4 of the point mass under ``law`` (x* = 0); returns the final (x, v, z) and max |x|."""

    def step(y, _):
        def axpy(a, k, h):
            return jax.tree_util.tree_map(lambda p, q: p + h * q, a, k)

        k1 = _field(law, nominal, m_true, y)
        k2 = _field(law, nominal, m_true, axpy(y, k1, dt / 2))
        k3 = _field(law, nominal, m_true, axpy(y, k2, dt / 2))
        k4 = _field(law, nominal, m_true, axpy(y, k3, dt))
        y1 = jax.tree_util.tree_map(lambda p, a, b, c, d: p + dt / 6 * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4)
        return y1, jnp.sqrt(jnp.sum(y[0] ** 2))

    y, norms = jax.lax.scan(step, (x0, v0, z0), None, length=n_steps)
    return y, jnp.max(norms)


PM_DT, PM_STEPS = 0.02, 15000  # 300 s: every law settles from 50 m away within ~110 s


def run_point_mass(law, x0, v0, *, m_true=None, nominal=NOMINAL, z0=None, dt=PM_DT, n_steps=PM_STEPS):
    m_true = float(nominal.mass) if m_true is None else m_true
    z0 = law.initial_integral_state() if z0 is None else jnp.asarray(z0)
    (x, v, z), peak = _point_mass(law, nominal, m_true, jnp.asarray(x0, float), jnp.asarray(v0, float), z0, dt, n_steps)
    return np.asarray(x), np.asarray(v), np.asarray(z), float(peak)


@st.composite
def initial_conditions(draw):
    """Positions up to 50 m per axis, speeds up to 10 m/s."""
    x0 = np.array(draw(st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3)))
    v0 = np.array(draw(st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3)))
    speed = np.linalg.norm(v0)
    return x0, (v0 if speed <= 10.0 else v0 * (10.0 / speed))


@pytest.mark.parametrize("name", list(LAWS))
@settings(max_examples=12)
@given(ic=initial_conditions())
def test_point_mass_reaches_set_point_from_anywhere(name, ic):
    """Def. 4.1 (ii): with the true mass known every law brings the point mass to x* (and z*)."""
    law = LAWS[name]
    x, v, z, _ = run_point_mass(law, *ic)
    assert np.linalg.norm(x) < 1e-4
    assert np.linalg.norm(v) < 1e-4
    np.testing.assert_allclose(z, law.hover_equilibrium(1.0, NOMINAL).integral_state, atol=1e-4)


# mass ratios rho = m_true / m_hat where each law has a hover equilibrium. The static law's inner
# level runs out of authority at rho ~ 0.81 and 1.19; near those ends the saturated levels leave
# almost no restoring stiffness (from 50 m away it is still 2-10 cm off after 300 s at 0.85 and
# 1.15), so its range stops at 12 %
RATIO_RANGE = {
    "nested-saturation": (0.88, 1.12),
    "nested-integral": (0.8, 1.25),
    "pid-tanh": (0.8, 1.25),
    "pid-linear-zone": (0.8, 1.25),
}


@pytest.mark.parametrize("name", list(LAWS))
@settings(max_examples=10)
@given(ic=initial_conditions(), fraction=st.floats(0.0, 1.0))
def test_point_mass_under_mass_error_settles_at_the_analytic_equilibrium(name, ic, fraction):
    """The simulated steady state equals ``hover_equilibrium``: zero offset for (10) and (11) with
    a linear zone, the analytic offsets for (9) and for (11) with tanh."""
    law = LAWS[name]
    lo, hi = RATIO_RANGE[name]
    rho = lo + fraction * (hi - lo)
    eq = law.hover_equilibrium(rho, NOMINAL)
    assert eq.exists
    x, v, z, _ = run_point_mass(law, *ic, m_true=rho * float(NOMINAL.mass))
    np.testing.assert_allclose(x, eq.offset, atol=1e-4)
    np.testing.assert_allclose(v, 0.0, atol=1e-4)
    np.testing.assert_allclose(z, eq.integral_state, atol=1e-3)
    if name in INTEGRAL_ZERO_OFFSET:
        assert np.all(eq.offset == 0.0)


def test_point_mass_with_state_dependent_damping():
    """A callable ``Kqd(qe, qe')`` (smooth, positive, constant to 4th order at 0) is accepted and works."""
    law = SaturatedPID(Kqd=lambda qe, qd: 2.0 + jnp.tanh(qd**4) + 0.0 * qe, saturation=LinearZoneSaturation(5.0, 3.0))
    np.testing.assert_array_equal(np.asarray(law.Kqd), [2.0, 2.0, 2.0])
    x, v, z, _ = run_point_mass(law, [30.0, -20.0, 10.0], [5.0, 5.0, -5.0], m_true=2.0)
    assert np.linalg.norm(x) < 1e-4 and np.linalg.norm(v) < 1e-4


# ----------------------------------------------------------------------------- linearisation, erratum
def _linearisation_eigenvalues(law, nominal=NOMINAL):
    """Eigenvalues of the point-mass closed loop linearised at the set point (mass known)."""
    p = law.integral_dim

    def f(y):
        x, v, z = y[:3], y[3:6], y[6:]
        dx, dv, dz = _field(law, nominal, nominal.mass, (x, v, z))
        return jnp.concatenate([dx, dv, dz])

    A = jax.jacfwd(f)(jnp.zeros(6 + p))
    return np.linalg.eigvals(np.asarray(A))


def _repeat3(roots):
    return np.tile(np.asarray(roots, complex), 3)


def assert_same_spectrum(actual, expected, atol=1e-6):
    """Equal multisets of eigenvalues (order by rounded real part, then imaginary part)."""

    def order(a):
        a = np.asarray(a, complex)
        return a[np.lexsort((a.imag, np.round(a.real, 4)))]

    np.testing.assert_allclose(order(actual), order(expected), atol=atol)


PID_GAINS = dict(KP=2.0, KD=3.0, KI=0.5, Kq=2.0, Kqd=3.0)  # distinct poles, so eigenvalues are well conditioned


@pytest.mark.parametrize("saturation", [TanhSaturation(5.0), LinearZoneSaturation(5.0, 3.0)])
def test_pid_linearisation_is_pid_loop_plus_stable_antiwindup(saturation):
    """Corrected sign: e = xt - qe follows s^3 + KD s^2 + KP s + KI, qe follows s^2 + Kqd s + Kq."""
    eig = _linearisation_eigenvalues(SaturatedPID(saturation=saturation, **PID_GAINS))
    expected = _repeat3(np.concatenate([np.roots([1, 3.0, 2.0, 0.5]), np.roots([1, 3.0, 2.0])]))
    assert_same_spectrum(eig, expected)
    assert eig.real.max() < 0


def test_printed_sign_of_eq_11_is_unstable():
    """Erratum: the paper's qe'' = sigma(sigma(yc) + v1) - yc gives qe'' = +Kq qe + Kqd qe' near 0,
    an unstable pole (Kqd + sqrt(Kqd^2 + 4 Kq)) / 2, and the point mass diverges."""
    printed = SaturatedPID(printed_sign=True, **PID_GAINS)
    eig = _linearisation_eigenvalues(printed)
    expected = _repeat3(np.concatenate([np.roots([1, 3.0, 2.0, 0.5]), np.roots([1, -3.0, -2.0])]))
    assert_same_spectrum(eig, expected)
    assert eig.real.max() == pytest.approx((3.0 + math.sqrt(17.0)) / 2.0, rel=1e-9)
    # the defaults: 1 + sqrt(2) per second, as the docstring says
    assert _linearisation_eigenvalues(SaturatedPID(printed_sign=True)).real.max() == pytest.approx(
        1 + math.sqrt(2), rel=1e-6
    )
    # nonlinear: from the paper's x0 = (1, 1, 1) m the corrected law converges, the printed one runs away
    x_ok, *_ = run_point_mass(SaturatedPID(), [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], n_steps=1500)
    x_bad, _, z_bad, peak = run_point_mass(
        SaturatedPID(printed_sign=True), [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], n_steps=1500
    )
    assert np.linalg.norm(x_ok) < 1e-2
    assert peak > 1e3 and np.linalg.norm(z_bad[3:6]) > 1e3


def test_nested_integral_linearisation():
    """(10) linearised: s^3 + (K11+K22+K33) s^2 + (K12+K23) s + K13 per axis (docstring poles)."""
    eig = _linearisation_eigenvalues(NestedSaturationIntegral())
    assert_same_spectrum(eig, _repeat3(np.roots([1, 3.4, 1.6, 0.2])))
    np.testing.assert_allclose(np.sort(np.roots([1, 3.4, 1.6, 0.2]).real), [-2.866, -0.305, -0.228], atol=1e-3)


# ----------------------------------------------------------------------------- hover equilibria
@st.composite
def random_laws(draw):
    """One of the three laws with random gains and saturation (M3 < g)."""
    M = draw(st.floats(2.0, 9.0))
    sat = TanhSaturation(M) if draw(st.booleans()) else LinearZoneSaturation(M, draw(st.floats(0.1, 0.9)) * M)
    gain = functools.partial(draw, st.floats(0.1, 3.0))
    kind = draw(st.sampled_from(["9", "10", "11"]))
    if kind == "9":
        return NestedSaturation(gain(), gain(), gain(), lam=gain(), saturation=sat)
    if kind == "10":
        K11, K12, K22, K23, K33 = (gain() for _ in range(5))
        K13 = 0.5 * (K11 + K22 + K33) * (K12 + K23) * draw(st.floats(0.01, 0.99))  # Hurwitz
        return NestedSaturationIntegral(K11, K12, K22, K13, K23, K33, lam1=gain(), lam2=gain(), saturation=sat)
    KP, KD = gain(), gain()
    return SaturatedPID(
        KP=KP,
        KD=KD,
        KI=KP * KD * draw(st.floats(0.01, 0.99)),
        Kq=gain(),
        Kg=draw(st.floats(0.05, 0.95)),
        Kqd=gain(),
        saturation=sat,
    )


@settings(max_examples=60)
@given(law=random_laws(), rho=st.floats(0.6, 1.5))
def test_hover_equilibrium_is_an_equilibrium(law, rho):
    """Where the analysis says an equilibrium exists, the law there gives Td = -m_true g e3 and z' = 0;
    where it says none exists, the failing level's need is at least its authority."""
    eq = law.hover_equilibrium(rho, NOMINAL)
    assert eq.deficit == pytest.approx(G * (rho - 1.0))
    if not eq.exists:
        bad = eq.failing_level
        assert (
            bad is eq.levels[-1]
            and bad.needed >= bad.available
            and bad.shortfall == pytest.approx(bad.needed - bad.available)
        )
        assert eq.offset is None and eq.integral_state is None
        return
    xt, z = jnp.asarray(eq.offset), jnp.asarray(eq.integral_state)
    Td = np.asarray(law.thrust(xt, jnp.zeros(3), z, NOMINAL))
    np.testing.assert_allclose(Td, -rho * float(NOMINAL.mass) * G * E3, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(law.integral_rate(xt, jnp.zeros(3), z, NOMINAL)), 0.0, atol=1e-9)


def test_static_law_offset_formula():
    """(9), paper gains, 10 % light nominal: the ~3 m offset, from the closed form."""
    eq = NestedSaturation().hover_equilibrium(10 / 9, NOMINAL)
    assert eq.exists
    assert eq.offset[2] == pytest.approx(static_offset(G / 9), rel=1e-12)
    assert eq.offset[2] > 3.0  # the ~3 m of the scenario's description
    assert eq.offset[:2].tolist() == [0.0, 0.0]
    # lighter than believed: it hovers above the set point (e3 is down)
    assert NestedSaturation().hover_equilibrium(0.9, NOMINAL).offset[2] < 0


def test_pid_tanh_offset_and_linear_zone_removes_it():
    """With tanh sigma(yc) != yc, so qe (= the offset) is 3.47 cm at 10 %; a linear zone gives 0."""
    tanh = SaturatedPID().hover_equilibrium(10 / 9, NOMINAL)
    assert tanh.offset[2] == pytest.approx(pid_tanh_offset(_d(10 / 9)), rel=1e-12)
    assert SaturatedPID().hover_equilibrium(1.25, NOMINAL).offset[2] == pytest.approx(
        pid_tanh_offset(_d(1.25)), rel=1e-12
    )
    lz = SaturatedPID(saturation=LinearZoneSaturation(5.0, 3.0)).hover_equilibrium(1.25, NOMINAL)
    assert lz.offset.tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(lz.integral_state[:3], [0, 0, hover_deficit(1.25, G) / 1.0])


# ----------------------------------------------------------------------------- gain validation
def test_static_law_cannot_hold_hover_at_20_percent():
    """(9), paper gains: at rho = 1.25 the inner level lam sigma would have to output
    sigma^-1(2.45) = 2.68 m/s^2 but saturates at lam M3 = 2: no equilibrium."""
    with pytest.raises(HoverAuthorityError) as info:
        check_hover_authority(NestedSaturation(), NOMINAL, (0.8, 1.25))
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    needed = tanh_level_inverse(_d(1.25))  # sigma^-1(d): what the inner level must output
    short = needed - 2.0
    for part in (
        "NestedSaturation",
        "m_true/m_nominal = 1.25",
        "level 'lam sigma (lam*M3)'",
        f"must supply {needed:.4g} m/s^2",
        "authority is 2 m/s^2",
        f"shortfall of {short:.4g} m/s^2",
        f"({short * 1.8:.4g} N)",
    ):
        assert part in msg, (part, msg)
    assert info.value.equilibrium.failing_level.name == "lam sigma (lam*M3)"
    # the lighter end fails too, by less
    low = NestedSaturation().hover_equilibrium(0.8, NOMINAL)
    # the inner level must output sigma^-1(|d|) but supplies at most lam M3 = 2
    assert not low.exists and low.failing_level.shortfall == pytest.approx(tanh_level_inverse(-_d(0.8)) - 2.0, rel=1e-9)


def test_integral_laws_pass_the_default_range():
    for name in ("nested-integral", "pid-tanh", "pid-linear-zone"):
        eqs = LAWS[name].check_hover_authority(NOMINAL)  # default (0.8, 1.25)
        assert (
            [e.mass_ratio for e in eqs][0] == 0.8 and eqs[-1].mass_ratio == 1.25 and 1.0 in [e.mass_ratio for e in eqs]
        )
        assert all(e.exists for e in eqs)
    check_hover_authority(LAWS["pid-linear-zone"], NOMINAL, max_offset=0.0)


def test_max_offset_rejects_the_tanh_pid_and_the_static_law():
    worst = pid_tanh_offset(_d(1.25))  # the larger offset of the default range (0.8, 1.25)
    with pytest.raises(
        HoverAuthorityError,
        match=rf"steady position offset {worst:.4g} m, more than max_offset = 0.01 m by {worst - 0.01:.4g} m",
    ):
        check_hover_authority(SaturatedPID(), NOMINAL, max_offset=0.01)
    with pytest.raises(HoverAuthorityError, match=rf"offset {static_offset(_d(10 / 9)):.3g} m"):
        check_hover_authority(NestedSaturation(), NOMINAL, 10 / 9, max_offset=1.0)
    (eq,) = check_hover_authority(NestedSaturation(), NOMINAL, 10 / 9)
    assert eq.offset_norm == pytest.approx(static_offset(G / 9), rel=1e-12)


@pytest.mark.parametrize(
    "law, rho, level, needed, available",
    [  # needed: what the failing level must output, from the chain of level inverses (sigma = 5 tanh(s/5))
        (
            NestedSaturationIntegral(lam2=0.5),
            1.25,
            "lam2 sigma (lam2*M3)",
            tanh_level_inverse(tanh_level_inverse(_d(1.25)), 2.0),
            2.5,
        ),
        (NestedSaturationIntegral(lam1=0.25), 1.25, "lam1 sigma (lam1*M3)", tanh_level_inverse(_d(1.25)), 1.25),
        (
            SaturatedPID(Kg=0.05),
            1.25,
            "anti-windup Kg sigma(Kg^-1 Kq qe) (Kg3*M3)",
            tanh_level_inverse(_d(1.25)) - 5.0 * math.tanh(_d(1.25) / 5.0),
            0.25,
        ),
        (
            SaturatedPID(saturation=LinearZoneSaturation(5.0, 3.0)),
            1.6,
            "outer sigma(sigma(yc) + v1) (M3)",
            _d(1.6),
            5.0,
        ),
        (NestedSaturationIntegral(), 0.45, "outer sigma (M3)", -_d(0.45), 5.0),
    ],
)
def test_rejects_designs_that_cannot_hold_hover(law, rho, level, needed, available):
    with pytest.raises(HoverAuthorityError) as info:
        law.check_hover_authority(NOMINAL, rho)
    bad = info.value.equilibrium.failing_level
    assert bad.name == level
    assert bad.needed == pytest.approx(needed, rel=1e-9) and bad.available == pytest.approx(available)
    assert f"shortfall of {bad.shortfall:.4g} m/s^2" in str(info.value) and level in str(info.value)
    m = float(NOMINAL.mass)  # each acceleration also in newtons, times the nominal mass
    for accel in (bad.needed, bad.available, bad.shortfall):
        assert f"{accel:.4g} m/s^2 ({accel * m:.4g} N)" in str(info.value)
    assert not law.check_hover_authority(NOMINAL, rho, raise_on_failure=False)[0].exists


def test_rejected_design_fails_in_simulation_by_the_predicted_shortfall():
    """(10) with lam2 = 0.5 at rho = 1.25: level 2 saturates, z winds up without bound and the
    position sags by shortfall / K12 (level 1 must then make up the shortfall from K12 xt)."""
    law = NestedSaturationIntegral(lam2=0.5)
    bad = law.hover_equilibrium(1.25, NOMINAL).failing_level
    x, v, z, _ = run_point_mass(law, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], m_true=1.25 * 1.8)
    assert x[2] == pytest.approx(bad.shortfall / float(law.K12[2]), rel=1e-2)
    assert z[2] > 50.0  # the integrator winds up
    # and (9) at 20 %: no equilibrium at all; once the inner level saturates at lam M3 the outer
    # argument K1 v + lam M3 must still reach sigma^-1(d): the vehicle sinks at shortfall / K1
    static = NestedSaturation()
    short = static.hover_equilibrium(1.25, NOMINAL).failing_level.shortfall
    x9, v9, _, _ = run_point_mass(static, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], m_true=1.25 * 1.8, n_steps=5000)
    assert x9[2] > 30.0
    assert v9[2] == pytest.approx(short / float(static.K1[2]), rel=2e-2)


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: NestedSaturationIntegral(K13=10.0),
            r"not Hurwitz in component 1 .* a2\*a1 = 5.44 <= a0 = 10, short by 4.56",
        ),
        (
            lambda: SaturatedPID(KP=3.0, KD=3.0, KI=10.0),
            r"s\^3 \+ KD s\^2 \+ KP s \+ KI, is not Hurwitz .* a2\*a1 = 9 <= a0 = 10",
        ),
        (lambda: SaturatedPID(Kg=1.0), r"Kg must have every diagonal entry in \(0, 1\).*component 1 is 1"),
        (lambda: SaturatedPID(Kg=[0.5, 0.5, 2.75]), r"component 3 is 2.75, above the limit by 1.75"),
        (lambda: SaturatedPID(Kqd=lambda qe, qd: jnp.ones(2)), r"Kqd\(qe, qe_dot\) must return shape \(3,\)"),
        (lambda: SaturatedPID(Kqd=lambda qe, qd: -jnp.ones(3)), r"Kqd\(0, 0\) must be positive definite"),
        (lambda: SaturatedPID(KI=0.0), r"SaturatedPID KI must be positive definite"),
        (lambda: NestedSaturationIntegral(lam2=-1.0), r"NestedSaturationIntegral lam2 must be a finite number > 0"),
    ],
)
def test_gain_validation(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("cls", [NestedSaturationIntegral, SaturatedPID])
def test_vertical_bound_below_gravity(cls):
    law = cls(saturation=TanhSaturation([5.0, 5.0, 10.0]))
    with pytest.raises(ValueError, match=r"M3 = 10 must be < g = 9.81 .* by at least 0.19"):
        vtolpc.PositionController(law, vtolpc.FixedHeadingExtraction(), vtolpc.ChaturvediAttitude(), NOMINAL)


@pytest.mark.parametrize("bad", [-1.0, (0.8, 1.0, 1.2), float("nan")])
def test_mass_ratio_validation(bad):
    with pytest.raises(ValueError, match="mass_ratio must be m_true/m_nominal > 0"):
        check_hover_authority(NestedSaturationIntegral(), NOMINAL, bad)


# ----------------------------------------------------------------------------- registry, metrics, plot
def test_registry_builds_every_law_with_every_saturation():
    assert set(PMPC_LAWS) == {"nested-saturation", "nested-integral", "pid-antiwindup"}
    assert set(SATURATIONS) == {"tanh", "linear-zone"}
    for name in PMPC_LAWS:
        for sat in SATURATIONS:
            law = build_pmpc(name, sat)
            assert isinstance(law, vtolpc.AbstractPMPC) and isinstance(law.saturation, SATURATIONS[sat])
    assert float(build_saturation("linear-zone").linear[0]) == 3.0
    assert float(build_pmpc("pid-antiwindup", KI=0.5).KI[0]) == 0.5
    with pytest.raises(
        UnknownLaw, match="unknown position law 'pid'; known: nested-saturation, nested-integral, pid-antiwindup"
    ):
        build_pmpc("pid")
    with pytest.raises(UnknownLaw, match="unknown saturation 'atan'; known: tanh, linear-zone"):
        build_pmpc("nested-integral", "atan")


def test_mass_mismatch_scenario():
    sc = vtolpc.get_scenario("mass-mismatch")
    case1 = vtolpc.get_scenario("paper-case1")
    assert float(sc.vehicle.mass) == 2.0 and float(sc.nominal.mass) == 1.8 and sc.t_final >= 60.0
    for a, b in zip(sc.initial, case1.initial):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sc.target.attitude, case1.target.attitude)
    assert float(sc.build_controller(pmpc=build_pmpc("nested-integral")).vehicle.mass) == 1.8


def _synthetic(error, R=None, u=None):
    n = len(error)
    t = np.linspace(0.0, n - 1.0, n)
    x = np.zeros((n, 3))
    x[:, 0] = error
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy() if R is None else R
    return vtolpc.Trajectory(
        t=t,
        x=x,
        v=np.zeros((n, 3)),
        R=R,
        w=np.zeros((n, 3)),
        z=ControllerState(
            {"pmpc": np.zeros((n, 0)), "extraction": np.zeros((n, 0))}, {}, np.zeros((n, 0)), np.zeros(n)
        ),
        u=np.full(n, 19.62) if u is None else u,
        tau=np.zeros((n, 3)),
        diagnostics={},
    )


def test_settling_time_and_metrics():
    err = np.array([1.0, 0.5, 0.005, 0.02, 0.009, 0.001, 0.0])
    assert settling_time(np.arange(7.0), err, 0.01) == 4.0
    assert settling_time(np.arange(3.0), np.array([1.0, 1.0, 0.5]), 0.01) is None
    assert settling_time(np.arange(3.0), np.zeros(3), 0.01) == 0.0
    tilt = np.deg2rad(30.0)
    R = np.broadcast_to(np.eye(3), (7, 3, 3)).copy()
    R[3] = [[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]]
    u = np.linspace(10.0, 25.0, 7)
    m = position_law_metrics(_synthetic(err, R, u), tolerance=0.01)
    assert m["final_error"] == 0.0 and m["settle_time"] == 4.0
    assert m["peak_tilt_deg"] == pytest.approx(30.0) and m["peak_thrust"] == 25.0
    with pytest.raises(ValueError, match="tolerance must be a distance > 0"):
        position_law_metrics(_synthetic(err), tolerance=0.0)


def test_compare_position_laws_from_given_trajectories():
    """Laws by name with one saturation; the rows carry the hover prediction (no simulation here)."""
    runs = {"nested-saturation": _synthetic(np.full(20, 2.7)), "pid-antiwindup": _synthetic(np.linspace(1.0, 0.0, 20))}
    rows = compare_position_laws(
        "mass-mismatch", ["nested-saturation", "pid-antiwindup"], "linear-zone", trajectories=runs
    )
    static, pid = rows
    assert [static["law"], pid["law"]] == ["nested-saturation", "pid-antiwindup"]
    assert static["saturation"] == pid["saturation"] == "LinearZoneSaturation"
    # (9) with a linear zone at rho = 10/9: both levels linear, so K2 xt3 = d, xt3 = (g/9)/0.4
    assert static["predicted_offset"] == pytest.approx(G / 9 / 0.4, rel=1e-12)
    assert pid["predicted_offset"] == 0.0 and pid["settle_time"] == 19.0  # the last sample reaches 0
    with pytest.raises(ValueError, match="trajectories has no run for law 'nested-integral'"):
        compare_position_laws("mass-mismatch", ["nested-integral"], trajectories=runs)


def test_position_error_overlay(tmp_path):
    trajs = {"a": _synthetic(np.exp(-np.arange(50.0) / 5)), "b": _synthetic(np.full(50, 0.03))}
    out = plot_position_error_overlay(trajs, tmp_path / "sub" / "overlay.png")
    assert out.exists() and out.stat().st_size > 1000
    with pytest.raises(ValueError, match="unsupported figure format '.jpg'"):
        plot_position_error_overlay(trajs, tmp_path / "overlay.jpg")
    with pytest.raises(ValueError, match="at least one trajectory"):
        plot_position_error_overlay({}, tmp_path / "overlay.png")


# ----------------------------------------------------------------------------- full vehicle (slow)
FULL_T, FULL_DT = 60.0, 0.01  # one compile per law structure, shared by every run below


@pytest.fixture(scope="module")
def mismatch():
    """mass-mismatch (plant 2 kg) with a 10 % and a 20 % light nominal mass, every law."""
    sc = vtolpc.get_scenario("mass-mismatch")
    out = {}
    for label, nominal in (("10%", vehicle(1.8)), ("20%", vehicle(1.6))):
        scenario = sc.replace(nominal=nominal)
        out[label] = (scenario, simulate_position_laws(scenario, LAWS, timing=Timing(t_final=FULL_T, dt=FULL_DT)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("error", ["10%", "20%"])
@pytest.mark.parametrize("name", INTEGRAL_ZERO_OFFSET)
def test_full_vehicle_integral_laws_remove_the_offset(mismatch, name, error):
    """(10) and (11) with a linear zone: |x - x*| < 1 mm at 60 s, attitude at R*."""
    traj = mismatch[error][1][name]
    assert traj.position_error()[-1] < 1e-3
    assert traj.attitude_error_deg()[-1] < 0.01


@pytest.mark.slow
def test_full_vehicle_static_law_offset(mismatch):
    """(9): about 3 m at 10 %, equal to the analytic offset; at 20 % no hover equilibrium exists
    (inner level lam M3 = 2 < sigma^-1(2.45) = 2.68 m/s^2), so the vehicle keeps sinking."""
    sc10, runs10 = mismatch["10%"]
    traj = runs10["nested-saturation"]
    predicted = NestedSaturation().hover_equilibrium(2.0 / 1.8, sc10.nominal).offset
    np.testing.assert_allclose(traj.x[-1], predicted, atol=2e-3)
    assert 3.0 < traj.position_error()[-1] < 3.2
    sc20, runs20 = mismatch["20%"]
    assert not NestedSaturation().hover_equilibrium(2.0 / 1.6, sc20.nominal).exists
    sink = runs20["nested-saturation"]
    assert sink.x[-1, 2] > 20.0 and sink.v[-1, 2] > 0.2  # still going down (e3 is down)


@pytest.mark.slow
@pytest.mark.parametrize(
    "error, offset", [("10%", pid_tanh_offset(_d(2.0 / 1.8))), ("20%", pid_tanh_offset(_d(2.0 / 1.6)))]
)
def test_full_vehicle_tanh_pid_keeps_the_spec_offset(mismatch, error, offset):
    """(11) with tanh: sigma(yc) != yc, so the equilibrium has qe = xt != 0."""
    sc, runs = mismatch[error]
    traj = runs["pid-tanh"]
    eq = SaturatedPID().hover_equilibrium(float(sc.vehicle.mass / sc.nominal.mass), sc.nominal)
    np.testing.assert_allclose(traj.x[-1], eq.offset, atol=1e-4)
    assert traj.position_error()[-1] == pytest.approx(offset, abs=1e-3)
    np.testing.assert_allclose(traj.z.feedback["pmpc"][-1], eq.integral_state, atol=1e-3)


@pytest.mark.slow
def test_compare_position_laws(mismatch, tmp_path):
    sc, runs = mismatch["10%"]
    rows = {r["law"]: r for r in compare_position_laws(sc, LAWS, trajectories=runs)}
    assert list(rows) == list(LAWS)
    for name in INTEGRAL_ZERO_OFFSET:
        r = rows[name]
        assert r["status"] == "ok" and r["final_error"] < 1e-3 and r["predicted_offset"] == 0.0 and r["holds_hover"]
        assert 5.0 < r["settle_time"] < 40.0
    static = rows["nested-saturation"]
    assert (
        static["holds_hover"]
        and static["settle_time"] is None
        and static["final_error"] == pytest.approx(static["predicted_offset"], abs=2e-3)
    )
    for r in rows.values():
        assert r["mass_ratio"] == pytest.approx(2.0 / 1.8)
        assert 19.0 < r["peak_thrust"] < 30.0 and 0.0 < r["peak_tilt_deg"] < 30.0
    json.dumps(list(rows.values()), allow_nan=False)  # the CLI can print it as JSON
    out = plot_position_error_overlay(runs, tmp_path / "overlay.svg")
    assert out.exists()
    # 20 %: the static law has no hover equilibrium, so nothing to predict
    sc20, runs20 = mismatch["20%"]
    row20 = compare_position_laws(sc20, {"nested-saturation": LAWS["nested-saturation"]}, trajectories=runs20)[0]
    assert row20["holds_hover"] is False and row20["predicted_offset"] is None and row20["settle_time"] is None


@pytest.mark.slow
def test_full_vehicle_printed_sign_diverges():
    """Erratum of eq. (11) on the full vehicle: the printed sign sends qe (and the vehicle) away."""
    sc = vtolpc.get_scenario("paper-case1")
    ctl = sc.build_controller(pmpc=SaturatedPID(printed_sign=True))
    try:
        traj = vtolpc.simulate(ctl, sc.initial, timing=Timing(t_final=FULL_T, dt=FULL_DT))
    except vtolpc.SimulationDiverged as exc:
        assert exc.time < FULL_T
    else:
        assert traj.position_error()[-1] > 1e3


def _d5(a, dt):
    """Fourth-order central difference along axis 0 (samples 2..N-3)."""
    return (a[:-4] - 8 * a[1:-3] + 8 * a[3:-1] - a[4:]) / (12 * dt)


def _eq8_residuals(traj, inertia):
    """``Rt' - Rt hat(wt)`` and ``J wt' + wt x J wt - tau_d`` from the logged diagnostics."""
    D, dt = traj.diagnostics, traj.t[1] - traj.t[0]
    Rt, wt, tau_d = D["Rt"], D["wt"], D["tau_d"]
    mid = slice(2, -2)
    w = wt[mid]
    hat = np.zeros(w.shape + (3,))
    hat[:, 0, 1], hat[:, 0, 2], hat[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    hat -= np.swapaxes(hat, 1, 2)
    res_R = _d5(Rt, dt) - Rt[mid] @ hat
    res_w = _d5(wt, dt) @ inertia.T + np.cross(w, w @ inertia.T) - tau_d[mid]
    return traj.t[mid], np.abs(res_R).max(axis=(1, 2)), np.linalg.norm(res_w, axis=1), np.abs(tau_d).max()


@pytest.mark.slow
@pytest.mark.parametrize("name", INTEGRAL_ZERO_OFFSET)
def test_error_dynamics_eq8_hold_with_dynamic_laws(mismatch, name):
    """Eq. (8) with the dynamic laws (p = 3 and 9): the reference jet includes z' and z''.

    With the nominal model exact (plant = nominal = 2 kg) the logged ``Rt, wt, tau_d`` satisfy
    ``Rt' = Rt hat(wt)`` and ``J wt' + wt x J wt = tau_d`` to the accuracy of a fourth-order
    difference at dt = 10 ms (worst in the first second, where |wt| reaches 18 rad/s). With the
    10 % mass error eq. (8) no longer holds exactly -- the controller's v' model is wrong -- and
    the late residual is orders of magnitude larger: the check is not vacuous.
    """
    sc = vtolpc.get_scenario("paper-case1")
    matched = vtolpc.simulate(
        sc.build_controller(pmpc=LAWS[name]), sc.initial, timing=Timing(t_final=FULL_T, dt=FULL_DT)
    )
    J = np.asarray(sc.vehicle.inertia)
    t, res_R, res_w, tau_scale = _eq8_residuals(matched, J)
    late = t > 3.0
    assert res_w.max() < 3e-4 * tau_scale and res_R.max() < 2e-2
    assert res_w[late].max() < 1e-5 and res_R[late].max() < 1e-6
    _, res_R_bad, res_w_bad, _ = _eq8_residuals(mismatch["10%"][1][name], J)
    assert res_w_bad[late].max() > 100 * res_w[late].max()


def test_hover_authority_options_validation():
    """``samples`` must be an integer >= 2 and ``max_offset`` a finite distance >= 0; an offset
    within ``max_offset`` passes, and the equilibria come back in increasing mass ratio."""
    for bad in (1, 2.5, "9"):
        with pytest.raises(ValueError, match=rf"samples must be an integer >= 2 .*got {bad!r}"):
            check_hover_authority(NestedSaturationIntegral(), NOMINAL, samples=bad)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"max_offset must be a finite distance >= 0 \(m\)"):
            check_hover_authority(NestedSaturation(), NOMINAL, 10 / 9, max_offset=bad)
    offset = static_offset(G / 9)
    (eq,) = check_hover_authority(NestedSaturation(), NOMINAL, 10 / 9, max_offset=offset * 1.001)
    assert eq.offset_norm == pytest.approx(offset, rel=1e-12)
    two = [e.mass_ratio for e in check_hover_authority(NestedSaturationIntegral(), NOMINAL, (0.9, 1.2), samples=2)]
    assert two == [0.9, 1.0, 1.2]  # the ends and rho = 1, always
    heavy = [e.mass_ratio for e in check_hover_authority(NestedSaturationIntegral(), NOMINAL, (1.1, 1.2), samples=2)]
    assert heavy == [1.1, 1.2]


@pytest.mark.parametrize("cls", [NestedSaturation, NestedSaturationIntegral, SaturatedPID, vtolpc.SaturatedPD])
def test_a_saturation_that_is_not_one_is_refused(cls):
    with pytest.raises(TypeError, match=rf"{cls.__name__} saturation must be an AbstractSaturation, got str"):
        cls(saturation="tanh")


def test_a_single_mass_ratio_is_checked_alone_whatever_the_grid_size():
    """``samples`` sets the grid over a range; one ratio is one check (even with ``samples=1``)."""
    (eq,) = check_hover_authority(NestedSaturationIntegral(), NOMINAL, 1.1, samples=1)
    assert eq.mass_ratio == 1.1

"""Caps of eq. (9)'s saturation levels (:mod:`vtolpc.tuning.caps`): every unconstrained vector
gives gains whose desired thrust, evaluated by the law itself on any state, stays below the
thrust cap and tilts less than the tilt cap; the start is projected onto the caps; a cap no gains
can meet is refused. No simulation: these tests are fast.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc
from vtolpc.tuning.caps import LevelCaps, check_thrust_cap, thrust_bound, tilt_bound_deg
from vtolpc.tuning.parametrisation import PROJECTED, controller_gains

SC = vtolpc.get_scenario("paper-case2")
PAPER = SC.build_controller()
MASS, G = float(PAPER.vehicle.mass), float(PAPER.vehicle.gravity)
CAPS = LevelCaps(MASS, G, max_thrust=31.0, max_tilt_deg=40.0)
GAINS = controller_gains(PAPER, caps=CAPS)

thetas = st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=GAINS.size, max_size=GAINS.size)
vectors = st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=3, max_size=3)


@given(thetas, vectors, vectors)
def test_the_law_itself_never_exceeds_the_caps(theta, xt, v):
    """The thrust ``|Td|`` and the tilt of ``Td`` from vertical, computed by eq. (9) of the built
    (validated) controller at an arbitrary state, stay below the caps: the bound is the law's,
    not a formula of the parametrisation checked against itself."""
    ctl = GAINS.build(PAPER, np.asarray(theta))
    Td = np.asarray(ctl.pmpc.thrust(jnp.asarray(xt, float), jnp.asarray(v, float), jnp.zeros(0), ctl.vehicle))
    assert np.linalg.norm(Td) < CAPS.max_thrust
    tilt = math.degrees(math.atan2(np.hypot(Td[0], Td[1]), -Td[2]))
    assert tilt < CAPS.max_tilt_deg
    assert float(ctl.pmpc.saturation.bound[2]) < G


def test_the_box_corner_is_the_supremum():
    """The bounds are tight: deep in saturation, with the horizontal and vertical parts at their
    ends, eq. (9) comes within 1e-9 of both (so a cap on them is no more conservative than needed)."""
    ctl = PAPER
    big = jnp.asarray([1e6, 1e6, -1e6])  # sigma -> (M_h, M_h, -M_3): the least vertical thrust
    Td = np.asarray(ctl.pmpc.thrust(jnp.zeros(3), big, jnp.zeros(0), ctl.vehicle))
    tilt = math.degrees(math.atan2(np.hypot(Td[0], Td[1]), -Td[2]))
    assert tilt == pytest.approx(float(tilt_bound_deg(5.0, 5.0, G)), abs=1e-9)
    Td = np.asarray(ctl.pmpc.thrust(jnp.zeros(3), -big, jnp.zeros(0), ctl.vehicle))  # the most thrust
    assert np.linalg.norm(Td) == pytest.approx(float(thrust_bound(5.0, 5.0, MASS, G)), rel=1e-12)


@given(st.lists(st.floats(-4.0, 4.0), min_size=GAINS.size, max_size=GAINS.size))
def test_round_trip_inside_the_caps(theta):
    theta = np.asarray(theta)
    np.testing.assert_allclose(GAINS.encode(GAINS.build(PAPER, theta)), theta, atol=1e-6)


def test_a_start_above_the_caps_is_projected_onto_them():
    """The paper's levels (M = 5: bound 32.8 N, 55.8 deg) are above both caps: the start keeps every
    other gain and its M_3 (inside its range), and M_h moves below the binding cap, to
    ``PROJECTED`` of its range (where a gradient step can still move it)."""
    table = GAINS.table(GAINS.encode(PAPER))
    assert table["K1_h"] == pytest.approx(2.0, rel=1e-12) and table["K_R"] == pytest.approx(200.0, rel=1e-12)
    assert table["M_v"] == pytest.approx(5.0, rel=1e-9)
    by_thrust = math.sqrt(((31.0 / MASS) ** 2 - (G + 5.0) ** 2) / 2)
    by_tilt = math.tan(math.radians(40.0)) * (G - 5.0) / math.sqrt(2)
    assert table["M_h"] == pytest.approx(PROJECTED * min(by_thrust, by_tilt), rel=2e-3)


def test_without_caps_the_paper_gains_are_the_start():
    free = controller_gains(PAPER, caps=LevelCaps(MASS, G))
    assert free.table(free.encode(PAPER))["M_h"] == pytest.approx(5.0, rel=1e-12)


@pytest.mark.parametrize("cap", [19.62, 10.0, 0.0])
def test_a_thrust_cap_at_or_below_hover_is_refused(cap):
    with pytest.raises(ValueError, match=r"max_thrust = .* N cannot be met by any gains.*m g = 19.62 N") as err:
        check_thrust_cap(cap, MASS, G)
    assert isinstance(err.value, vtolpc.SpecError) and err.value.field == "max_thrust"  # the CLI names its option
    with pytest.raises(ValueError, match="hover thrust"):
        LevelCaps(MASS, G, max_thrust=cap)


@pytest.mark.parametrize("tilt", [0.0, 90.0, 120.0])
def test_a_tilt_cap_of_Td_outside_0_90_is_refused(tilt):
    with pytest.raises(ValueError, match=r"tilt cap of Td must be in \(0, 90\)"):
        LevelCaps(MASS, G, max_tilt_deg=tilt)

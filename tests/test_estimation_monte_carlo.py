"""The Monte Carlo from wrong initial estimates: the draws are what they claim (Haar-uniform
attitudes, offsets of the given length), and a sample counts as converged exactly when both the
vehicle and the estimate are within their tolerances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vtolpc
from vtolpc.model.vehicle import State
from vtolpc.verify.estimation import estimator_monte_carlo, sample_wrong_estimates

TRUTH = State(np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.0, 0.0]), np.eye(3), np.array([0.0, 0.0, 0.2]))


@settings(max_examples=5, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.0, 3.0), st.integers(0, 2**32 - 1))
def test_wrong_estimates_are_off_by_the_given_distances(dx, dv, seed):
    est = sample_wrong_estimates(TRUTH, 16, position_offset=dx, velocity_offset=dv, seed=seed)
    np.testing.assert_allclose(np.linalg.norm(est.x - TRUTH.x, axis=1), dx, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(est.v - TRUTH.v, axis=1), dv, atol=1e-12)
    R = np.asarray(est.R)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(est.w, np.tile(TRUTH.w, (16, 1)))


def test_wrong_attitudes_are_haar_uniform():
    """Under the Haar measure every entry of R has mean 0 and variance 1/3 (E[R R^T] = I, by
    symmetry spread equally): the sample moments of 4,000 draws are within 5 standard errors."""
    R = np.asarray(sample_wrong_estimates(TRUTH, 4000, seed=7).R)
    se = np.sqrt(1.0 / 3.0 / 4000)
    assert np.max(np.abs(R.mean(axis=0))) < 5 * se
    assert np.max(np.abs((R**2).mean(axis=0) - 1.0 / 3.0)) < 5 * 0.3 / np.sqrt(4000)


@pytest.fixture(scope="module")
def mocap():
    return vtolpc.get_scenario("observer-mocap")


@pytest.mark.slow
def test_converged_needs_both_the_vehicle_and_the_estimate(mocap):
    """After 20 ms from uniformly random attitude estimates nothing has converged; with
    tolerances that everything meets, everything has; with the vehicle's met and the estimate's
    not, nothing has (the estimate's criterion counts)."""
    kw = dict(t_final=0.02, engine="xla")
    loose = dict(eps_x=1e9, eps_R_deg=181.0, eps_estimate_x=1e9, eps_estimate_deg=181.0)
    every = estimator_monte_carlo(mocap, 6, **kw, **loose)
    assert every["converged"] == every["vehicle"] == every["estimate"] == 6
    assert every["interval"][0] < 1.0 == every["interval"][1]
    strict_estimate = estimator_monte_carlo(mocap, 6, **kw, **(loose | dict(eps_estimate_deg=1e-6)))
    assert strict_estimate["vehicle"] == 6 and strict_estimate["converged"] == 0
    assert np.all(strict_estimate["estimate_angle_deg"] > 1.0)  # 20 ms cannot turn a random attitude round


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(n=0), "samples must be an integer >= 1"),
        (dict(position_offset=-1.0), "position_offset must be a finite number >= 0"),
        (dict(eps_estimate_deg=float("nan")), "eps_estimate_deg must be a finite number >= 0"),
    ],
)
def test_bad_monte_carlo_settings_are_refused(mocap, kw, match):
    args = dict(n=4, t_final=0.02) | kw
    with pytest.raises(ValueError, match=match):
        estimator_monte_carlo(mocap, **args)


def test_a_scenario_without_an_estimator_is_refused():
    with pytest.raises(ValueError, match="flies on no estimator: choose one with sensors and an estimator"):
        estimator_monte_carlo(vtolpc.get_scenario("paper-case1"), 4, t_final=0.02)

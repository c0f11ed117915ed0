"""SO(3) helpers: algebraic identities, round trips, agreement with SciPy's independent
implementation, uniform sampling and validation messages."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
from _support import hat_np, rodrigues_np

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
batch_shapes = st.sampled_from([(), (1,), (4,), (2, 3)])


@st.composite
def batched_vector_pairs(draw):
    shape = draw(batch_shapes) + (3,)
    return draw(arrays(np.float64, shape, elements=finite)), draw(arrays(np.float64, shape, elements=finite))


@st.composite
def rotation_vectors(draw, max_angle=np.pi - 1e-3):
    """Axis times angle with angle in [0, max_angle]."""
    axis = draw(arrays(np.float64, 3, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 1e-3))
    angle = draw(st.floats(0.0, max_angle))
    return axis / np.linalg.norm(axis) * angle


@st.composite
def quaternions(draw):
    q = draw(arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 1e-2))
    return q / np.linalg.norm(q)


def rotations():
    return quaternions().map(lambda q: SciRot.from_quat(np.r_[q[1:], q[0]]).as_matrix())


# ----------------------------------------------------------------------------- hat / vee
@given(batched_vector_pairs())
def test_hat_is_cross_product_and_vee_inverts_it(wy):
    w, y = wy
    shape = w.shape
    W = np.asarray(v.hat(w))
    assert W.shape == shape[:-1] + (3, 3)
    np.testing.assert_allclose(W, -np.swapaxes(W, -1, -2), atol=0)  # skew
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", W, y), np.cross(w, y), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(v.vee(W)), w)


@given(vec3)
def test_hat_matches_independent_formula(w):
    np.testing.assert_array_equal(np.asarray(v.hat(w)), hat_np(w))


# ----------------------------------------------------------------------------- exp / log
@given(rotation_vectors())
def test_exp_log_round_trip(phi):
    R = np.asarray(v.exp_so3(phi))
    assert v.is_rotation(R, tol=1e-12)
    np.testing.assert_allclose(R, rodrigues_np(phi), atol=1e-12)
    np.testing.assert_allclose(R @ phi, phi, atol=1e-12)  # the axis is fixed
    np.testing.assert_allclose(np.asarray(v.log_so3(R)), phi, atol=1e-8)


@given(rotations())
def test_log_exp_round_trip_and_angle_range(R):
    phi = np.asarray(v.log_so3(R))
    assert np.linalg.norm(phi) <= np.pi + 1e-12
    np.testing.assert_allclose(np.asarray(v.exp_so3(phi)), R, atol=1e-9)


def test_exp_log_batched():
    phis = np.random.default_rng(0).uniform(-1.5, 1.5, size=(2, 5, 3))
    Rs = np.asarray(v.exp_so3(phis))
    assert Rs.shape == (2, 5, 3, 3)
    for idx in np.ndindex(2, 5):
        np.testing.assert_allclose(Rs[idx], rodrigues_np(phis[idx]), atol=1e-12)
    np.testing.assert_allclose(np.asarray(v.log_so3(Rs)), phis, atol=1e-10)


@given(rotation_vectors(max_angle=np.pi))
def test_geodesic_angle_is_norm_of_log(phi):
    R = rodrigues_np(phi)
    assert float(v.geodesic_angle(R)) == pytest.approx(np.linalg.norm(phi), abs=1e-9)
    # the log's norm agrees as well (log may flip the axis at exactly pi)
    assert np.linalg.norm(np.asarray(v.log_so3(R))) == pytest.approx(np.linalg.norm(phi), abs=1e-7)


@given(rotations(), rotations())
def test_geodesic_angle_two_arguments(R1, R2):
    d = float(v.geodesic_angle(R1, R2))
    assert d == pytest.approx(SciRot.from_matrix(R1.T @ R2).magnitude(), abs=1e-9)
    assert d == pytest.approx(float(v.geodesic_angle(R2, R1)), abs=1e-12)  # symmetric
    assert 0.0 <= d <= np.pi


def test_geodesic_angle_accurate_near_0_and_pi():
    for angle in (1e-9, 1e-6, np.pi - 1e-6, np.pi - 1e-9):
        R = rodrigues_np(np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]) * angle)
        assert float(v.geodesic_angle(R)) == pytest.approx(angle, abs=1e-12 + 1e-9 * (angle > 1))
    assert float(v.geodesic_angle(np.diag([1.0, -1.0, -1.0]))) == pytest.approx(np.pi, abs=1e-15)


# ----------------------------------------------------------------------------- quaternions (scalar-first)
@given(quaternions())
def test_quaternion_is_scalar_first_and_round_trips(q):
    R = np.asarray(v.rotation_from_quaternion(q))
    np.testing.assert_allclose(R, SciRot.from_quat(np.r_[q[1:], q[0]]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(np.asarray(v.rotation_from_quaternion(-q)), R, atol=1e-12)  # q ~ -q
    q2 = np.asarray(v.quaternion_from_rotation(R))
    assert np.linalg.norm(q2) == pytest.approx(1.0, abs=1e-12)
    assert q2[0] >= 0.0
    # the same rotation: q2 = +-q (the sign is fixed by w >= 0, ambiguous only when w = 0)
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-9
    if abs(q[0]) > 1e-6:
        np.testing.assert_allclose(q2, np.sign(q[0]) * q, atol=1e-9)


@given(quaternions(), st.floats(0.1, 10.0))
def test_quaternion_is_normalised_first(q, scale):
    np.testing.assert_allclose(
        np.asarray(v.rotation_from_quaternion(scale * q)), np.asarray(v.rotation_from_quaternion(q)), atol=1e-12
    )


def test_quaternion_known_values_and_batch():
    h = np.sqrt(0.5)
    np.testing.assert_allclose(np.asarray(v.rotation_from_quaternion([1.0, 0, 0, 0])), np.eye(3), atol=1e-15)
    # 90 degrees about z, (w, x, y, z) = (cos 45, 0, 0, sin 45): e1 -> e2
    Rz = np.asarray(v.rotation_from_quaternion([h, 0, 0, h]))
    np.testing.assert_allclose(Rz @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-15)
    qs = np.random.default_rng(1).normal(size=(3, 2, 4))
    Rs = np.asarray(v.rotation_from_quaternion(qs))
    assert Rs.shape == (3, 2, 3, 3)
    back = np.asarray(v.quaternion_from_rotation(Rs))
    qn = qs / np.linalg.norm(qs, axis=-1, keepdims=True)
    qn = np.where(qn[..., :1] < 0, -qn, qn)
    np.testing.assert_allclose(back, qn, atol=1e-10)


# ----------------------------------------------------------------------------- roll-pitch-yaw (ZYX)
angles_rp = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
pitches = st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3)


@given(angles_rp, pitches, angles_rp)
def test_rpy_is_zyx_and_round_trips(roll, pitch, yaw):
    R = np.asarray(v.rotation_from_rpy(roll, pitch, yaw))
    c, s = np.cos, np.sin
    Rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    Ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    Rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)
    np.testing.assert_allclose(np.asarray(v.rpy_from_rotation(R)), [roll, pitch, yaw], atol=1e-7)


def test_rpy_batched():
    rng = np.random.default_rng(2)
    r, p, y = rng.uniform(-3, 3, 6), rng.uniform(-1.5, 1.5, 6), rng.uniform(-3, 3, 6)
    Rs = np.asarray(v.rotation_from_rpy(r, p, y))
    assert Rs.shape == (6, 3, 3)
    np.testing.assert_allclose(Rs, SciRot.from_euler("ZYX", np.c_[y, p, r]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(np.asarray(v.rpy_from_rotation(Rs)), np.c_[r, p, y], atol=1e-9)
    # scalars broadcast against arrays
    assert np.asarray(v.rotation_from_rpy(0.0, 0.0, y)).shape == (6, 3, 3)


# ----------------------------------------------------------------------------- uniform sampling
def test_random_rotation_shapes_orthogonal_and_reproducible():
    key = jax.random.PRNGKey(0)
    Rs = np.asarray(v.random_rotation(key, (4, 5)))
    assert Rs.shape == (4, 5, 3, 3)
    assert v.orthogonality_error(Rs) < 1e-12
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)
    assert v.is_rotation(Rs)
    assert np.asarray(v.random_rotation(key)).shape == (3, 3)
    np.testing.assert_array_equal(np.asarray(v.random_rotation(key, (4, 5))), Rs)
    other = np.asarray(v.random_rotation(jax.random.PRNGKey(1), (4, 5)))
    assert np.abs(other - Rs).max() > 0.1


def test_random_rotation_is_haar_uniform():
    n = 20000
    Rs = np.asarray(v.random_rotation(jax.random.PRNGKey(42), (n,)))
    # E[R] = 0 under the Haar measure; each entry has variance 1/3, so the mean's standard error is
    # sqrt(1/3/n) ~ 0.004: 6 sigma is 0.025
    assert np.abs(Rs.mean(axis=0)).max() < 0.025
    # E[R_ij R_kl] = delta_ik delta_jl / 3 (second moments)
    np.testing.assert_allclose(np.einsum("nij,nij->ij", Rs, Rs) / n, np.full((3, 3), 1 / 3), atol=0.02)
    # the rotation angle has density (1 - cos t)/pi on [0, pi]: CDF (t - sin t)/pi
    angles = np.asarray(v.geodesic_angle(Rs))
    ks = stats.kstest(angles, lambda t: (t - np.sin(t)) / np.pi)
    assert ks.pvalue > 1e-3, ks
    # the axis is uniform on the sphere: its mean vanishes
    axes = np.asarray(v.log_so3(Rs)) / angles[:, None]
    assert np.abs(axes.mean(axis=0)).max() < 0.05


# ----------------------------------------------------------------------------- validation
def test_check_rotation_accepts_rotations_and_returns_float_array():
    R = np.asarray(v.rotation_from_rpy(0.1, 0.2, 0.3))
    out = v.check_rotation(R.tolist())
    assert isinstance(out, np.ndarray) and out.dtype == float
    np.testing.assert_array_equal(out, R)
    assert v.is_rotation(R)


@pytest.mark.parametrize(
    "bad, words",
    [
        (np.eye(3) * 1.01, ["not a rotation", "R^T R - I"]),
        (np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]), ["not a rotation"]),
        (np.diag([1.0, 1.0, -1.0]), ["reflection", "determinant"]),
        (-np.eye(3), ["reflection"]),
        (np.array([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]), ["NaN"]),
        (np.array([[np.inf, 0, 0], [0, 1, 0], [0, 0, 1]]), ["infinity"]),
        (np.eye(2), ["3x3", "(2, 2)"]),
        (np.zeros(9), ["3x3"]),
    ],
)
def test_check_rotation_rejects_with_clear_message(bad, words):
    with pytest.raises(ValueError) as err:
        v.check_rotation(bad, name="my_attitude")
    msg = str(err.value)
    assert "my_attitude" in msg
    for word in words:
        assert word in msg, msg
    assert not v.is_rotation(bad)


def test_check_rotation_tolerance():
    R = np.asarray(v.rotation_from_rpy(0.3, -0.2, 1.0))
    R_noisy = R + 1e-7
    assert v.orthogonality_error(R_noisy) > 1e-9
    with pytest.raises(ValueError):
        v.check_rotation(R_noisy)
    v.check_rotation(R_noisy, tol=1e-5)
    assert v.is_rotation(R_noisy, tol=1e-5) and not v.is_rotation(R_noisy)


def test_orthogonality_error_value():
    assert v.orthogonality_error(np.eye(3)) == 0.0
    assert v.orthogonality_error(2 * np.eye(3)) == pytest.approx(3.0)
    assert v.orthogonality_error(np.stack([np.eye(3), 2 * np.eye(3)])) == pytest.approx(3.0)  # max over a batch

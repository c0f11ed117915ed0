"""Trajectory files: the .npz round trip is exact for every array and the metadata; the .csv has
the documented header and columns and parses back to the same numbers. Derived signals (speed,
position and attitude errors) agree with independent computations."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v

DIAG = ("Td", "Rr", "wr", "wr_dot", "Rt", "wt", "tau_d")


def _synthetic(n=57, p=2, seed=3):
    """A trajectory with awkward numbers (tiny, huge, negative zero, many digits) and p = 2."""
    rng = np.random.default_rng(seed)
    R = SciRot.random(n, random_state=seed).as_matrix()
    x = rng.normal(size=(n, 3)) * np.logspace(-300, 300, n)[:, None]
    x[0] = [-0.0, 1e-320, np.pi]  # negative zero and a subnormal
    return v.Trajectory(
        t=np.arange(n) * 1e-3,
        x=x,
        v=rng.normal(size=(n, 3)),
        R=R,
        w=rng.normal(size=(n, 3)),
        z=rng.normal(size=(n, p)),
        u=rng.uniform(10, 30, n),
        tau=rng.normal(size=(n, 3)),
        diagnostics={k: rng.normal(size=(n, 3, 3) if k in ("Rr", "Rt") else (n, 3)) for k in DIAG},
        meta={"scenario": "syn", "nested": {"list": [1, 2.5, None], "flag": True}, "unicode": "\u03c9 = 1 rad/s"},
    )


@pytest.fixture(scope="module")
def short_paper(traj1):
    """The first 500 samples of the paper's case 1 run (p = 0)."""
    k = 500
    return dataclasses.replace(
        traj1,
        **{f: getattr(traj1, f)[:k] for f in ("t", "x", "v", "R", "w", "z", "u", "tau")},
        diagnostics={key: val[:k] for key, val in traj1.diagnostics.items()},
    )


@pytest.fixture(params=["synthetic", "paper"])
def trajectory(request):
    return _synthetic() if request.param == "synthetic" else request.getfixturevalue("short_paper")


def _assert_same(a, b):
    for f in ("t", "x", "v", "R", "w", "z", "u", "tau"):
        A, B = getattr(a, f), getattr(b, f)
        assert A.shape == B.shape and A.dtype == B.dtype, f
        np.testing.assert_array_equal(A, B, err_msg=f)
        assert np.array_equal(np.signbit(A), np.signbit(B)), f  # bit-exact, including -0.0
    assert set(a.diagnostics) == set(b.diagnostics)
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k], err_msg=k)
        assert a.diagnostics[k].shape == b.diagnostics[k].shape
    assert a.meta == b.meta


def test_npz_round_trip_is_exact(trajectory, tmp_path):
    path = trajectory.save(tmp_path / "run.npz")
    assert path == tmp_path / "run.npz" and path.exists()
    back = v.Trajectory.load(path)
    _assert_same(trajectory, back)
    # the file holds the documented names
    with np.load(path) as data:
        assert {"t", "x", "v", "R", "omega", "z", "thrust", "torque", "meta", *DIAG} == set(data.files)
        assert json.loads(str(data["meta"])) == trajectory.meta


def test_npz_round_trip_without_diagnostics(tmp_path):
    tr = dataclasses.replace(_synthetic(), diagnostics={}, meta={})
    back = v.Trajectory.load(tr.save(tmp_path / "bare.npz"))
    _assert_same(tr, back)


def test_csv_header_columns_and_values(trajectory, tmp_path):
    path = trajectory.save(tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# meta: ")
    assert json.loads(lines[0][len("# meta: ") :]) == trajectory.meta
    p = trajectory.z.shape[1]
    expected = (
        ["t", "x", "y", "z", "vx", "vy", "vz"]
        + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
        + ["wx", "wy", "wz", "thrust", "tau1", "tau2", "tau3"]
        + [f"z{i}" for i in range(1, p + 1)]
    )
    assert lines[1].split(",") == expected
    assert len(lines) == 2 + len(trajectory)
    data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
    assert data.shape == (len(trajectory), len(expected))
    col = {name: data[:, i] for i, name in enumerate(expected)}
    np.testing.assert_array_equal(col["t"], trajectory.t)
    np.testing.assert_array_equal(np.c_[col["x"], col["y"], col["z"]], trajectory.x)
    np.testing.assert_array_equal(np.c_[col["vx"], col["vy"], col["vz"]], trajectory.v)
    # R in row-major order: R_ij is row i, column j
    R = np.stack([np.c_[[col[f"R{i}{j}"] for j in range(1, 4)]].T for i in range(1, 4)], axis=1)
    np.testing.assert_array_equal(R, trajectory.R)
    np.testing.assert_array_equal(np.c_[col["wx"], col["wy"], col["wz"]], trajectory.w)
    np.testing.assert_array_equal(col["thrust"], trajectory.u)
    np.testing.assert_array_equal(np.c_[col["tau1"], col["tau2"], col["tau3"]], trajectory.tau)
    if p:
        np.testing.assert_array_equal(np.c_[[col[f"z{i}"] for i in range(1, p + 1)]].T, trajectory.z)


def test_csv_is_readable_by_the_csv_module(tmp_path):
    import csv

    tr = _synthetic(n=5)
    with open(tr.save(tmp_path / "a.csv"), newline="") as fh:
        fh.readline()  # meta comment
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5
    assert float(rows[3]["R23"]) == tr.R[3, 1, 2]
    assert float(rows[4]["z2"]) == tr.z[4, 1]


def test_bad_file_types(tmp_path):
    tr = _synthetic(n=3)
    with pytest.raises(ValueError, match="use .npz or .csv"):
        tr.save(tmp_path / "run.txt")
    path = tr.save(tmp_path / "run.csv")
    with pytest.raises(ValueError, match=".npz"):
        v.Trajectory.load(path)


def test_derived_signals(traj2):
    tr = traj2
    np.testing.assert_allclose(tr.speed, np.sqrt((tr.v**2).sum(axis=1)), rtol=1e-15)
    np.testing.assert_allclose(tr.position_error(), np.sqrt((tr.x**2).sum(axis=1)), rtol=1e-15)
    idx = np.arange(0, len(tr), 500)
    Rs = np.asarray(tr.meta["target"]["attitude"])
    ref = np.degrees(SciRot.from_matrix(np.einsum("ji,njk->nik", Rs, tr.R[idx])).magnitude())
    np.testing.assert_allclose(tr.attitude_error_deg()[idx], ref, atol=1e-9)
    # explicit targets override the meta
    other = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(tr.position_error(other)[idx], np.linalg.norm(tr.x[idx] - other, axis=1), rtol=1e-14)
    Q = np.asarray(v.rotation_from_rpy(0.0, 0.0, 0.5))
    np.testing.assert_allclose(
        tr.attitude_error_deg(Q)[idx], np.degrees(np.asarray(v.geodesic_angle(Q, tr.R[idx]))), atol=1e-9
    )

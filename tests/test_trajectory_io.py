"""Trajectory files: the .npz round trip is exact for every array and the metadata; the .csv has
the documented header and columns and parses back to the same numbers. Derived signals (speed,
position and attitude errors) agree with independent computations."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
from vtolpc.control.state import ControllerState

DIAG = ("Td", "Rr", "wr", "wr_dot", "Rt", "wt", "tau_d")

# The synthetic run's controller state: every kind of part (a vector, an empty one, a scalar goal
# state, a hybrid law's logic and jump count), its layout, and the file names and CSV columns of its parts.
SYNTHETIC_LAYOUT = {"feedback": {"pmpc": [2], "extraction": [0]}, "goal": {"clock": []}, "logic": [1], "jumps": []}
SYNTHETIC_NPZ_Z = {"z.pmpc", "z.extraction", "z.clock", "z.logic", "z.jumps"}
SYNTHETIC_CSV_Z = ["z.pmpc1", "z.pmpc2", "z.clock", "z.logic1", "z.jumps"]
# The paper's composition (eq. 9, 12, 13) is static: its two parts are empty, saved but left out of the CSV.
PAPER_NPZ_Z = {"z.pmpc", "z.extraction"}


def _synthetic(n=57, p=2, seed=3):
    """A trajectory with awkward numbers (tiny, huge, negative zero, many digits), p = 2, a clock and a hybrid logic."""
    rng = np.random.default_rng(seed)
    R = SciRot.random(n, random_state=seed).as_matrix()
    x = rng.normal(size=(n, 3)) * np.logspace(-300, 300, n)[:, None]
    x[0] = [-0.0, 1e-320, np.pi]  # negative zero and a subnormal
    pmpc = rng.normal(size=(n, p))
    pmpc[1, 0] = -0.0
    z = ControllerState(
        feedback={"pmpc": pmpc, "extraction": np.zeros((n, 0))},
        goal={"clock": np.arange(n) * 1e-3 + 1e-17},
        logic=rng.choice([-1.0, 1.0], size=(n, 1)),
        jumps=np.cumsum(rng.integers(0, 2, n)).astype(float),
    )
    return v.Trajectory(
        t=np.arange(n) * 1e-3,
        x=x,
        v=rng.normal(size=(n, 3)),
        R=R,
        w=rng.normal(size=(n, 3)),
        z=z,
        u=rng.uniform(10, 30, n),
        tau=rng.normal(size=(n, 3)),
        diagnostics={k: rng.normal(size=(n, 3, 3) if k in ("Rr", "Rt") else (n, 3)) for k in DIAG},
        meta={
            "scenario": "syn",
            "nested": {"list": [1, 2.5, None], "flag": True},
            "unicode": "\u03c9 = 1 rad/s",
            "controller_state": SYNTHETIC_LAYOUT,
        },
    )


@pytest.fixture(scope="module")
def short_paper(traj1):
    """The first 500 samples of the paper's case 1 run (p = 0)."""
    k = 500
    return dataclasses.replace(
        traj1,
        **{f: getattr(traj1, f)[:k] for f in ("t", "x", "v", "R", "w", "u", "tau")},
        z=jax.tree_util.tree_map(lambda a: a[:k], traj1.z),
        diagnostics={key: val[:k] for key, val in traj1.diagnostics.items()},
    )


@pytest.fixture(params=["synthetic", "paper"])
def case(request):
    """``(trajectory, the z.* names of its .npz, its CSV's z columns)``."""
    if request.param == "synthetic":
        return _synthetic(), SYNTHETIC_NPZ_Z, SYNTHETIC_CSV_Z
    return request.getfixturevalue("short_paper"), PAPER_NPZ_Z, []


@pytest.fixture
def trajectory(case):
    return case[0]


def _assert_bits(A, B, name):
    A, B = np.asarray(A), np.asarray(B)
    assert A.shape == B.shape and A.dtype == B.dtype, name
    np.testing.assert_array_equal(A, B, err_msg=name)
    assert np.array_equal(np.signbit(A), np.signbit(B)), name  # bit-exact, including -0.0


def _assert_same(a, b):
    for f in ("t", "x", "v", "R", "w", "u", "tau"):
        _assert_bits(getattr(a, f), getattr(b, f), f)
    for group in ("feedback", "goal"):
        A, B = getattr(a.z, group), getattr(b.z, group)
        assert list(A) == list(B), group
        for k in A:
            _assert_bits(A[k], B[k], f"z.{group}.{k}")
    _assert_bits(a.z.logic, b.z.logic, "z.logic")
    _assert_bits(a.z.jumps, b.z.jumps, "z.jumps")
    assert set(a.diagnostics) == set(b.diagnostics)
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k], err_msg=k)
        assert a.diagnostics[k].shape == b.diagnostics[k].shape
    assert a.meta == b.meta


def test_npz_round_trip_is_exact(case, tmp_path):
    trajectory, z_names, _ = case
    path = trajectory.save(tmp_path / "run.npz")
    assert path == tmp_path / "run.npz" and path.exists()
    back = v.Trajectory.load(path)
    _assert_same(trajectory, back)
    # the file holds the documented names, the controller state one array per part
    with np.load(path) as data:
        assert {"t", "x", "v", "R", "omega", "thrust", "torque", "meta", *DIAG, *z_names} == set(data.files)
        assert json.loads(str(data["meta"])) == trajectory.meta


def test_state_layout_names_every_part():
    """The layout a run records (``meta['controller_state']``) and the jump count of each sample."""
    tr = _synthetic()
    assert tr.state_layout() == SYNTHETIC_LAYOUT
    np.testing.assert_array_equal(tr.jumps, tr.z.jumps)


def test_state_layout_of_a_smooth_run(traj1):
    """The paper's composition: two empty feedback parts, no goal state, no logic, zero jumps."""
    assert traj1.meta["controller_state"] == {
        "feedback": {"pmpc": [0], "extraction": [0]},
        "goal": {},
        "logic": [0],
        "jumps": [],
    }
    assert traj1.jumps.shape == (len(traj1),) and not np.any(traj1.jumps)


def test_a_file_without_a_state_layout_is_refused(tmp_path):
    """An .npz whose meta has no controller_state (an older file) is refused, saying why."""
    path = _synthetic(n=4).save(tmp_path / "old.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
    np.savez(path, meta=np.array(json.dumps({"scenario": "old"})), **arrays)
    with pytest.raises(ValueError, match="controller_state"):
        v.Trajectory.load(path)


def test_a_trajectory_built_without_a_layout_saves_one(tmp_path):
    """A Trajectory made by hand (its meta without ``controller_state``) is written with the
    layout of its ``z``, so the file loads again, part by part."""
    tr = dataclasses.replace(_synthetic(n=6), meta={"scenario": "by hand"})
    back = v.Trajectory.load(tr.save(tmp_path / "hand.npz"))
    assert back.meta == {"scenario": "by hand", "controller_state": SYNTHETIC_LAYOUT}
    _assert_same(dataclasses.replace(tr, meta=back.meta), back)


def test_npz_round_trip_without_diagnostics(tmp_path):
    tr = dataclasses.replace(_synthetic(), diagnostics={}, meta={"controller_state": SYNTHETIC_LAYOUT})
    back = v.Trajectory.load(tr.save(tmp_path / "bare.npz"))
    _assert_same(tr, back)


def test_csv_header_columns_and_values(case, tmp_path):
    trajectory, _, z_columns = case
    path = trajectory.save(tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# meta: ")
    assert json.loads(lines[0][len("# meta: ") :]) == trajectory.meta
    expected = (
        ["t", "x", "y", "z", "vx", "vy", "vz"]
        + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
        + ["wx", "wy", "wz", "thrust", "tau1", "tau2", "tau3"]
        + z_columns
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
    if z_columns:  # the synthetic state, part by part
        z = trajectory.z
        np.testing.assert_array_equal(np.c_[col["z.pmpc1"], col["z.pmpc2"]], z.feedback["pmpc"])
        np.testing.assert_array_equal(col["z.clock"], z.goal["clock"])
        np.testing.assert_array_equal(col["z.logic1"], z.logic[:, 0])
        np.testing.assert_array_equal(col["z.jumps"], z.jumps)


def test_csv_is_readable_by_the_csv_module(tmp_path):
    import csv

    tr = _synthetic(n=5)
    with open(tr.save(tmp_path / "a.csv"), newline="") as fh:
        fh.readline()  # meta comment
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5
    assert float(rows[3]["R23"]) == tr.R[3, 1, 2]
    assert float(rows[4]["z.pmpc2"]) == tr.z.feedback["pmpc"][4, 1]
    assert float(rows[2]["z.clock"]) == tr.z.goal["clock"][2] and float(rows[3]["z.jumps"]) == tr.z.jumps[3]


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

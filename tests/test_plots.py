"""Tests of the figure writers (paper Fig. 3 and the run summary), on a hand-built trajectory."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import matplotlib
import numpy as np
import pytest

from vtolpc import Trajectory
from vtolpc.control.state import ControllerState
from vtolpc.plots.trajectory import (
    ALLOWED_FORMATS,
    _decimation_indices,
    _figure3_combined,
    _prepare,
    _slug,
    plot_trajectory,
    write_figure3,
)

# R* of the paper's case 1: columns [e2, -e1, e3].
HEADING_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
LABELS = ("Case 1 (upright)", "Case 2 (upside-down)")


def _rotation(axis, angle) -> np.ndarray:
    """Rodrigues' formula, vectorised over ``angle``: (n,) -> (n, 3, 3)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angle)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def synthetic_trajectory(n=401, t_final=2.0, R0=np.eye(3), target_attitude=HEADING_90, manoeuvre=1.0, meta=True):  # noqa: B008  (never mutated)
    """A smooth run from x0 = (1, 1, 1) to 0 whose attitude turns from ``R0`` to ``target_attitude``.

    The rotation is complete after the fraction ``manoeuvre`` of the run (then holds).
    """
    t = np.linspace(0.0, t_final, n)
    x0 = np.ones(3)
    x = x0 * np.exp(-3 * t)[:, None]
    v = -3 * x
    rel = R0.T @ target_attitude  # R(t) = R0 exp(s(t) log(R0^T R*)), about a fixed body axis
    angle = np.arccos(np.clip(0.5 * (np.trace(rel) - 1), -1, 1))
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    if np.linalg.norm(axis) < 1e-9:  # angle 0 or pi: any eigenvector of rel for eigenvalue 1
        w, V = np.linalg.eigh(rel + rel.T)
        axis = V[:, np.argmax(w)]
    s = np.clip(t / (manoeuvre * t_final), 0.0, 1.0)
    R = R0 @ _rotation(axis, angle * s)
    return Trajectory(
        t=t,
        x=x,
        v=v,
        R=R,
        w=np.zeros((n, 3)),
        z=ControllerState(
            feedback={"pmpc": np.zeros((n, 3)), "extraction": np.zeros((n, 0))},
            goal={},
            logic=np.zeros((n, 0)),
            jumps=np.zeros(n),
        ),
        u=np.full(n, 19.62) + np.exp(-t),
        tau=np.column_stack([np.sin(5 * t), np.cos(5 * t), t]) * np.exp(-t)[:, None],
        diagnostics={},
        meta={"target": {"position": [0.0, 0.0, 0.0], "attitude": target_attitude.tolist()}} if meta else {},
    )


@pytest.fixture(scope="module")
def cases():
    return {
        LABELS[0]: synthetic_trajectory(),
        LABELS[1]: synthetic_trajectory(R0=np.diag([1.0, -1.0, -1.0]), target_attitude=np.eye(3)),
    }


@pytest.fixture(scope="module")
def written(cases, tmp_path_factory):
    """Figure 3 in every allowed format, into a folder that does not exist yet."""
    out = tmp_path_factory.mktemp("fig") / "nested" / "out"
    return out, write_figure3(cases, out, formats=ALLOWED_FORMATS)


@pytest.fixture(scope="module")
def one_case(cases, tmp_path_factory):
    """Figure 3 of one case (formats given loosely) and a run summary, watching pyplot's state."""
    import matplotlib.pyplot as plt

    before = matplotlib.get_backend(), plt.get_fignums()
    out = tmp_path_factory.mktemp("one")
    paths = write_figure3({LABELS[0]: cases[LABELS[0]]}, out, formats=[".PNG", "png"])
    run = plot_trajectory(cases[LABELS[0]], out / "run.png")
    return paths, run, before


def _assert_valid(path):
    data = path.read_bytes()
    assert len(data) > 1000, path
    fmt = path.suffix[1:]
    if fmt == "png":
        assert data.startswith(b"\x89PNG\r\n\x1a\n")
    elif fmt == "pdf":
        assert data.startswith(b"%PDF-") and b"%%EOF" in data[-64:]
    else:
        assert ET.fromstring(data).tag == "{http://www.w3.org/2000/svg}svg"
    return True


# ----------------------------------------------------------------------------- write_figure3
def test_figure3_writes_per_case_and_combined_files_for_each_format(written):
    out, paths = written
    expected = {
        out / f"{stem}.{fmt}"
        for fmt in ALLOWED_FORMATS
        for stem in ("figure3_case-1-upright", "figure3_case-2-upside-down", "figure3")
    }
    assert set(paths) == expected and len(paths) == len(expected)
    assert set(out.iterdir()) == expected  # exactly the returned files, nothing else


@pytest.mark.parametrize("fmt", ALLOWED_FORMATS)
def test_figure3_files_are_valid(written, fmt):
    _, paths = written
    assert all(_assert_valid(p) for p in paths if p.suffix == f".{fmt}")


def test_combined_figure_has_one_column_per_case(written, one_case):
    from PIL import Image

    out, _ = written
    single = Image.open(out / "figure3_case-1-upright.png").size
    combined = Image.open(out / "figure3.png").size
    one_column = Image.open(one_case[0][-1]).size
    assert combined[1] == one_column[1] and combined[0] > 1.8 * one_column[0]
    assert single[0] > single[1]  # per-case page is landscape; combined is a tall column layout
    assert combined[1] > combined[0]


@pytest.mark.parametrize("bad", ["jpg", ("png", "eps"), (), "tiff"])
def test_bad_format_raises_and_writes_nothing(cases, tmp_path, bad):
    with pytest.raises(ValueError, match="png, pdf, svg"):
        write_figure3(cases, tmp_path / "out", formats=bad)
    assert not (tmp_path / "out").exists()


def test_formats_are_normalised(one_case):
    paths, _, _ = one_case
    assert [p.name for p in paths] == ["figure3_case-1-upright.png", "figure3.png"]
    assert all(_assert_valid(p) for p in paths)


def test_empty_and_clashing_labels_raise(cases, tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        write_figure3({}, tmp_path)
    traj = cases[LABELS[0]]
    with pytest.raises(ValueError, match="clashing"):
        write_figure3({"Case 1": traj, "case-1": traj}, tmp_path)


@pytest.mark.parametrize(
    "label, slug",
    [("Case 1 (upright)", "case-1-upright"), ("Disturbed case 1!", "disturbed-case-1"), ("A_b  C", "a-b-c")],
)
def test_slug(label, slug):
    assert _slug(label) == slug


def test_every_figure3_axis_is_labelled_with_units(cases):
    fig = _figure3_combined({label: _prepare(traj) for label, traj in cases.items()})
    axes = fig.get_axes()
    assert len(axes) == 5 * len(cases)  # x-y, y-z, x-z, speed, sphere per column
    spheres = [ax for ax in axes if ax.name == "3d"]
    assert len(spheres) == len(cases)
    for ax in axes:
        assert ax.get_title()
        if ax.name == "3d":
            assert ax.get_legend() is not None
            assert "up" in ax.get_zlabel()
            assert {t.get_text() for t in ax.get_legend().get_texts()} >= {"$b_1$", "$b_2$", "$b_3$"}
        else:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert "(m)" in label or "(s)" in label or "(m/s)" in label, label
    vertical = [ax.get_ylabel() for ax in axes if ax.get_title() in ("y-z plane", "x-z plane")]
    assert vertical and all("−z" in label for label in vertical)  # altitude, e3 points down


def test_writers_leave_pyplot_alone(one_case):
    import matplotlib.pyplot as plt

    _, _, (backend, figures) = one_case
    assert matplotlib.get_backend() == backend
    assert plt.get_fignums() == figures


# ----------------------------------------------------------------------------- data preparation
def test_prepared_data_is_what_the_panels_claim(cases):
    traj = cases[LABELS[1]]
    case = _prepare(traj)
    np.testing.assert_allclose(case.pos["h"], -traj.x[case.idx, 2])  # altitude = -z
    np.testing.assert_allclose(case.speed, np.linalg.norm(traj.v[case.idx], axis=1))
    np.testing.assert_allclose(np.linalg.norm(case.axes, axis=1), 1.0)  # body axes on the unit sphere
    flip = np.diag([1.0, 1.0, -1.0])
    np.testing.assert_allclose(case.axes[0], flip @ np.diag([1.0, -1.0, -1.0]), atol=1e-12)  # columns of R0
    np.testing.assert_allclose(case.axes[-1], case.target_axes, atol=1e-9)  # ends at R*


def test_missing_target_defaults_to_origin_and_identity(tmp_path):
    traj = synthetic_trajectory(meta=False)
    case = _prepare(traj)
    assert case.target_pos == {"x": 0.0, "y": 0.0, "h": 0.0}
    np.testing.assert_array_equal(case.target_axes, np.diag([1.0, 1.0, -1.0]))
    assert _assert_valid(plot_trajectory(traj, tmp_path / "run.svg"))


@pytest.mark.parametrize("n", [10, 2500, 2501, 45001])
def test_decimation_keeps_ends_and_bounds_the_count(n):
    idx = _decimation_indices(synthetic_trajectory(n=n))
    assert idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)
    assert len(idx) <= min(n, 2500)
    assert len(idx) == n or len(idx) > 1500  # few duplicates lost


def test_decimation_follows_fast_manoeuvres():
    """A flip in the first 1 % of the run keeps far more than 1 % of the samples."""
    traj = synthetic_trajectory(
        n=45001, t_final=45.0, R0=np.diag([1.0, -1.0, -1.0]), target_attitude=np.eye(3), manoeuvre=0.01
    )
    idx = _decimation_indices(traj)
    in_flip = np.count_nonzero(traj.t[idx] <= 0.45)
    assert in_flip > 0.2 * len(idx)
    assert np.max(np.diff(traj.t[idx])) < 0.1  # and no gap of more than ~2 uniform strides elsewhere


# ----------------------------------------------------------------------------- plot_trajectory
def test_plot_trajectory_writes_png(one_case):
    _, run, _ = one_case
    assert run.name == "run.png" and _assert_valid(run)


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_plot_trajectory_writes_its_file(cases, tmp_path, fmt):
    path = tmp_path / "sub" / f"run.{fmt}"
    assert plot_trajectory(cases[LABELS[0]], path) == path
    assert _assert_valid(path)


@pytest.mark.parametrize("name", ["run.jpg", "run"])
def test_plot_trajectory_rejects_unknown_suffix(cases, tmp_path, name):
    with pytest.raises(ValueError, match="png, pdf, svg"):
        plot_trajectory(cases[LABELS[0]], tmp_path / name)
    assert not (tmp_path / name).exists()

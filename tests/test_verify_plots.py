"""Tests of the Monte Carlo report figures (vtolpc.plots.verify), on synthetic per-sample tables.

No simulation: the tables are built by hand (or written by ``vtolpc.verify.report.write_report`` and read
back), and the figures are checked through their matplotlib artists against the inputs.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc.verify.report as _report
from vtolpc.geometry.rotations import rotation_from_quaternion
from vtolpc.plots.verify import (
    FIGURE_NAMES,
    attitude_error_deg,
    read_samples_csv,
    samples_table,
    tilt_deg,
    verify_figures,
    write_verify_plots,
)
from vtolpc.verify.sampling import INITIAL_COLUMNS, SPECIAL_ATTITUDES, InitialConditions

# ----------------------------------------------------------------------------- helpers
angles = st.floats(0.0, 180.0)
unit_axes = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda a: np.linalg.norm(a) > 1e-3)


def quat(axis, theta_deg):
    """Scalar-first quaternion of the rotation by ``theta_deg`` about ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(theta_deg) / 2
    return np.concatenate([[math.cos(h)], math.sin(h) * k])


def qmul(a, b):
    """Hamilton product ``a b`` of scalar-first quaternions (rotation ``R(a) R(b)``)."""
    w1, v1, w2, v2 = a[0], np.asarray(a[1:]), b[0], np.asarray(b[1:])
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def random_quats(n, rng):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def synthetic_table(n=40, seed=0, q=None, z=None, frac=0.75):
    """A per-sample table with the columns of samples.csv; some NaNs in settle_time and max_z."""
    rng = np.random.default_rng(seed)
    q = random_quats(n, np.random.default_rng(123)) if q is None else q
    z = np.random.default_rng(7).uniform(-1, 1, n) if z is None else z
    converged = rng.random(n) < frac
    diverged = ~converged & (rng.random(n) < 0.5)
    table = {
        "index": np.arange(n),
        "label": np.array([""] * n),
        "converged": converged,
        "diverged": diverged,
        "diverge_time": np.where(diverged, rng.uniform(0, 5, n), np.nan),
        "settle_time": np.where(converged, rng.uniform(0.5, 20.0, n), np.nan),
        "max_tilt_deg": rng.uniform(0, 180, n),
        "max_z": z + rng.uniform(-0.3, 3.0, n),  # some below z0: fall clipped to 0
        "max_thrust": rng.uniform(10, 40, n),
        "min_thrust": rng.uniform(0, 10, n),
        "max_torque": rng.uniform(0, 3, n),
        "final_error": rng.uniform(0, 1, n),
        "final_attitude_error_deg": rng.uniform(0, 10, n),
    }
    for c in ("x", "y", "vx", "vy", "vz", "wx", "wy", "wz"):
        table[c] = np.zeros(n)
    table["z"] = z
    table.update(qw=q[:, 0], qx=q[:, 1], qy=q[:, 2], qz=q[:, 3])
    return table


def by_gid(ax, gid):
    found = [a for a in (*ax.collections, *ax.patches, *ax.lines) if a.get_gid() == gid]
    assert len(found) == 1, (gid, len(found))
    return found[0]


def legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def all_texts(fig):
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text") and hasattr(a, "get_fontsize"))]


def offsets(coll):
    return np.asarray(coll.get_offsets(), float).reshape(-1, 2)


# ----------------------------------------------------------------------------- angles
@given(theta=angles, axis=unit_axes, flip=st.booleans())
def test_attitude_error_of_a_rotation_is_its_angle(theta, axis, flip):
    q = quat(axis, theta) * (-1.0 if flip else 1.0)  # q and -q: the same rotation
    assert attitude_error_deg(q[None])[0] == pytest.approx(theta, abs=1e-9)
    assert attitude_error_deg(3.7 * q).shape == ()  # unnormalised (4,) -> scalar, same angle
    assert attitude_error_deg(3.7 * q) == pytest.approx(theta, abs=1e-9)


@given(theta=angles, axis=unit_axes, target_axis=unit_axes, target_angle=angles)
def test_attitude_error_is_measured_from_the_target(theta, axis, target_axis, target_angle):
    qt = quat(target_axis, target_angle)
    q0 = qmul(qt, quat(axis, theta))  # R0 = R* Rot(axis, theta): R*^T R0 = Rot(axis, theta)
    R_star = rotation_from_quaternion(qt[None])[0]
    assert attitude_error_deg(q0[None], R_star)[0] == pytest.approx(theta, abs=1e-9)
    assert attitude_error_deg(q0[None], qt)[0] == pytest.approx(theta, abs=1e-9)  # target as a quaternion
    assert attitude_error_deg(qt[None], R_star)[0] == pytest.approx(0.0, abs=1e-9)


def test_special_attitudes_and_bad_quaternions():
    q = np.array([qq for _, qq in SPECIAL_ATTITUDES] + [[0, 0, 0, 0], [np.nan, 0, 0, 1]], float)
    err, tilt = attitude_error_deg(q), tilt_deg(q)
    np.testing.assert_array_equal(err[:4], [0.0, 180.0, 180.0, 180.0])
    np.testing.assert_array_equal(tilt[:4], [0.0, 180.0, 180.0, 0.0])  # pi about e3: a heading flip, level
    assert np.isnan(err[4:]).all() and np.isnan(tilt[4:]).all()
    assert attitude_error_deg(q[:4].reshape(2, 2, 4)).shape == (2, 2)  # vectorised over (..., 4)
    # the upside-down attitude is the target: no error
    assert attitude_error_deg(np.array([[0.0, 1, 0, 0]]), np.diag([1.0, -1, -1]))[0] == 0.0
    with pytest.raises(ValueError, match="shape"):
        attitude_error_deg(np.zeros((3, 3)))
    for bad in (np.diag([1.0, 1, -1]), 2 * np.eye(3), np.eye(2)):
        with pytest.raises(ValueError, match="target_attitude"):
            attitude_error_deg(q[:1], bad)


@given(psi=st.floats(-360.0, 360.0), theta=angles)
def test_tilt_of_heading_is_zero_and_of_roll_is_the_roll(psi, theta):
    assert tilt_deg(quat([0, 0, 1], psi)) == pytest.approx(0.0, abs=1e-9)
    assert tilt_deg(quat([1, 0, 0], theta)) == pytest.approx(theta, abs=1e-9)


@given(theta=angles, phi=st.floats(0.0, 360.0), psi1=st.floats(0, 360.0), psi2=st.floats(0, 360.0))
def test_tilt_about_a_horizontal_axis_is_the_angle_and_ignores_heading(theta, phi, psi1, psi2):
    horizontal = [math.cos(math.radians(phi)), math.sin(math.radians(phi)), 0.0]
    q = quat(horizontal, theta)
    assert tilt_deg(q) == pytest.approx(theta, abs=1e-9)
    # yaw before (inertial) or after (body) does not change b3's angle to e3
    q_yawed = qmul(quat([0, 0, 1], psi1), qmul(q, quat([0, 0, 1], psi2)))
    assert tilt_deg(q_yawed) == pytest.approx(theta, abs=1e-9)
    # tilt never exceeds the full attitude error from the identity
    assert tilt_deg(q_yawed) <= attitude_error_deg(q_yawed) + 1e-9


# ----------------------------------------------------------------------------- samples.csv
def _write_run(tmp_path, n=7):
    """A tiny run directory written by write_report (special labels, NaNs, bools)."""
    rng = np.random.default_rng(3)
    special = np.array([qq for _, qq in SPECIAL_ATTITUDES[:2]])
    q = np.concatenate([special, random_quats(n - 2, rng)])
    ic = InitialConditions(
        x=rng.normal(size=(n, 3)),
        v=rng.normal(size=(n, 3)),
        q=q,
        w=rng.normal(size=(n, 3)),
        labels=(SPECIAL_ATTITUDES[0][0], SPECIAL_ATTITUDES[1][0]) + ("",) * (n - 2),
    )
    t = synthetic_table(n, seed=5, q=q, z=ic.x[:, 2])
    m = {c: t[c] for c in _report._METRIC_COLUMNS}
    m["reason"] = np.where(
        m["converged"], "converged", np.where(m["diverged"], "diverged at 1 s", "settled outside the tolerance")
    )
    m["max_z"] = m["max_z"].copy()
    m["max_z"][-1] = np.nan  # no healthy sample observed -> empty cell
    m["max_torque"] = m["max_torque"].copy()
    m["max_torque"][0] = np.inf  # written as an empty cell too, read back as NaN
    _report.write_report(tmp_path, {}, ic, m, worst=3)
    return ic, m


def test_read_samples_csv_round_trips_write_report(tmp_path):
    ic, m = _write_run(tmp_path)
    back = read_samples_csv(tmp_path / "samples.csv")
    assert list(back) == ["index", "label", *_report._METRIC_COLUMNS, "reason", *INITIAL_COLUMNS]
    assert back["reason"].tolist() == list(m["reason"])
    np.testing.assert_array_equal(back["index"], np.arange(len(ic)))
    assert back["label"].tolist() == list(ic.labels)
    for c in ("converged", "diverged"):
        assert back[c].dtype == bool
        np.testing.assert_array_equal(back[c], m[c])
    for c in _report._METRIC_COLUMNS:
        if c in ("converged", "diverged"):
            continue
        expected = np.where(np.isfinite(m[c]), m[c], np.nan)  # every non-finite value -> empty -> NaN
        assert back[c].dtype == float
        np.testing.assert_array_equal(np.isnan(back[c]), np.isnan(expected), err_msg=c)
        np.testing.assert_array_equal(back[c], expected, err_msg=c)  # exact: repr() round-trips floats
    np.testing.assert_array_equal(np.column_stack([back[c] for c in INITIAL_COLUMNS]), ic.table())
    assert np.isnan(back["max_z"][-1]) and np.isnan(back["max_torque"][0])


def test_samples_table_in_memory_equals_the_csv_read_back(tmp_path):
    ic, m = _write_run(tmp_path)
    back = read_samples_csv(tmp_path / "samples.csv")
    mem = samples_table(ic, m)
    assert list(mem) == list(back)
    for c in back:
        assert mem[c].dtype.kind == back[c].dtype.kind, c
        np.testing.assert_array_equal(mem[c], back[c], err_msg=c)
    with pytest.raises(ValueError, match="settle_time"):
        samples_table(ic, {"settle_time": np.zeros(len(ic) + 1)})


def test_plots_regenerate_from_a_run_directory(tmp_path):
    ic, m = _write_run(tmp_path)
    table = read_samples_csv(tmp_path / "samples.csv")
    paths = write_verify_plots(tmp_path, {"paper": table})
    assert [p.name for p in paths] == [f"{s}.png" for s in FIGURE_NAMES]
    ax = verify_figures({"paper": table})["settle_vs_attitude"].axes[0]
    ok = m["converged"] & np.isfinite(m["settle_time"])
    np.testing.assert_allclose(
        offsets(by_gid(ax, "paper/converged")), np.column_stack([attitude_error_deg(ic.q)[ok], m["settle_time"][ok]])
    )


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("index,converged,settle_time\n0,1,abc\n", r"line 2: column settle_time"),
        ("index,converged,settle_time\n0,1,2.0\n1,maybe,\n", r"line 3: column converged must be 0 or 1"),
        ("index,converged\n0,1,5\n", r"line 2: 3 cells"),
        ("index,index\n", "repeats"),
    ],
)
def test_read_samples_csv_rejects_bad_files(tmp_path, text, match):
    p = tmp_path / "samples.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_samples_csv(p)
    with pytest.raises(ValueError, match="cannot read"):
        read_samples_csv(tmp_path / "missing.csv")


# ----------------------------------------------------------------------------- figure contents
def test_settle_vs_attitude_plots_the_inputs():
    t = synthetic_table(60, seed=1)
    t["settle_time"][np.flatnonzero(t["converged"])[0]] = np.nan  # converged without a settling time: left out
    fig = verify_figures({"paper": t})["settle_vs_attitude"]
    ax = fig.axes[0]
    angle = attitude_error_deg(np.column_stack([t[c] for c in ("qw", "qx", "qy", "qz")]))
    ok = t["converged"] & np.isfinite(t["settle_time"])
    np.testing.assert_array_equal(
        offsets(by_gid(ax, "paper/converged")), np.column_stack([angle[ok], t["settle_time"][ok]])
    )
    fail = offsets(by_gid(ax, "paper/not_converged"))
    np.testing.assert_array_equal(fail[:, 0], angle[~t["converged"]])
    # failures all in one row above every settling time, inside the axes
    assert len(set(fail[:, 1])) == 1 and t["settle_time"][ok].max() < fail[0, 1] < ax.get_ylim()[1]
    assert ax.get_xlim() == (0.0, 180.0) and ax.get_ylim()[0] == 0.0
    assert legend_texts(ax) == [f"converged ({ok.sum()})", f"not converged ({(~t['converged']).sum()})"]
    assert by_gid(ax, "paper/not_converged").get_facecolor()[0][:3] == pytest.approx(
        (0.839, 0.153, 0.157), abs=1e-3
    )  # red
    assert "(deg)" in ax.get_xlabel() and "(s)" in ax.get_ylabel() and "attitude error" in ax.get_title()
    assert ax.get_title().endswith("(paper)")  # a lone controller is named in the title
    assert any("left out" in s and "1" in s for s in all_texts(fig))


def test_fall_vs_tilt_plots_clipped_fall_heights():
    t = synthetic_table(50, seed=2)
    t["max_z"][3] = np.nan
    t["max_z"][4] = -np.inf  # never observed: not a fall of 0
    t["qw"][5] = np.nan
    fig = verify_figures({"paper": t})["fall_vs_tilt"]
    ax = fig.axes[0]
    tilt = tilt_deg(np.column_stack([t[c] for c in ("qw", "qx", "qy", "qz")]))
    fall = t["max_z"] - t["z"]
    keep = np.isfinite(tilt) & np.isfinite(fall)
    assert keep.sum() == 47
    pts = offsets(by_gid(ax, "paper/fall"))
    np.testing.assert_array_equal(pts, np.column_stack([tilt[keep], np.maximum(fall[keep], 0.0)]))
    assert (fall[keep] < 0).any() and (pts[:, 1] >= 0).all()  # z down: rising gives no fall
    assert legend_texts(ax) == ["paper (47 samples)"]
    assert "(m" in ax.get_ylabel() and "(deg)" in ax.get_xlabel() and "Fall height" in ax.get_title()
    assert any("left out" in s and "3" in s for s in all_texts(fig))


def test_histogram_uses_common_bins_and_counts_failures():
    tables = {f"c{i}": synthetic_table(80, seed=i, frac=0.5 + 0.1 * i) for i in range(3)}
    ax = verify_figures(tables)["settle_histogram"].axes[0]
    edges = None
    for name, t in tables.items():
        data = by_gid(ax, f"{name}/histogram").get_data()
        settled = t["settle_time"][t["converged"]]
        edges = data.edges if edges is None else edges
        np.testing.assert_array_equal(data.edges, edges)  # common bins
        np.testing.assert_array_equal(data.values, np.histogram(settled, bins=edges)[0])
        assert data.values.sum() == t["converged"].sum()
    pooled = np.concatenate([t["settle_time"][t["converged"]] for t in tables.values()])
    assert edges[0] <= pooled.min() and edges[-1] >= pooled.max()
    assert legend_texts(ax) == [
        f"{name}: {t['converged'].sum()} converged, {(~t['converged']).sum()} not converged"
        for name, t in tables.items()
    ]
    assert ax.get_xlabel() == "settling time (s)"


@pytest.mark.parametrize("k", [1, 2, 3, 6])
def test_each_controller_gets_its_own_style_and_legend_entries(k):
    tables = {f"ctrl {i}": synthetic_table(30, seed=i) for i in range(k)}
    figs = verify_figures(tables)
    ax = figs["settle_vs_attitude"].axes[0]
    texts = legend_texts(ax)
    assert len(texts) == 2 * k
    for name, t in tables.items():
        n_fail = (~t["converged"]).sum()
        expected = f"not converged ({n_fail})" if k == 1 else f"{name}: not converged ({n_fail})"
        assert expected in texts
        assert offsets(by_gid(ax, f"{name}/not_converged")).shape == (n_fail, 2)
    conv = [by_gid(ax, f"{name}/converged") for name in tables]
    colours = {tuple(np.round(c.get_facecolor()[0], 6)) for c in conv}
    assert len(colours) == k  # distinct colours
    assert len({c.get_paths()[0].vertices.tobytes() for c in conv}) == k  # distinct markers
    if k > 1:  # failure rows do not overlap
        assert len({offsets(by_gid(ax, f"{n}/not_converged"))[0, 1] for n in tables}) == k
    assert len(legend_texts(figs["fall_vs_tilt"].axes[0])) == k
    assert len(legend_texts(figs["settle_histogram"].axes[0])) == k


def test_all_samples_failed_still_draws_with_a_note(tmp_path):
    t = synthetic_table(20)
    t["converged"][:] = False
    t["settle_time"][:] = np.nan
    paths = write_verify_plots(tmp_path, {"a": t, "b": t})
    assert all(p.exists() for p in paths)
    figs = verify_figures({"a": t, "b": t})
    for stem in ("settle_vs_attitude", "settle_histogram"):
        assert any("no sample converged" in s for s in all_texts(figs[stem])), stem
    hist = figs["settle_histogram"].axes[0]
    assert not hist.patches and legend_texts(hist) == [
        "a: 0 converged, 20 not converged",
        "b: 0 converged, 20 not converged",
    ]
    assert offsets(by_gid(figs["settle_vs_attitude"].axes[0], "a/converged")).shape == (0, 2)


def test_a_single_sample(tmp_path):
    t = {k: v[:1] for k, v in synthetic_table(5, frac=1.0).items()}
    assert t["converged"][0]
    write_verify_plots(tmp_path, {"only": t})
    figs = verify_figures({"only": t})
    ax = figs["settle_vs_attitude"].axes[0]
    assert offsets(by_gid(ax, "only/converged")).shape == (1, 2)
    assert by_gid(figs["settle_histogram"].axes[0], "only/histogram").get_data().values.tolist() == [1]


def test_converged_as_floats_with_nan_is_not_converged():
    t = synthetic_table(10)
    t["converged"] = np.where(t["converged"], 1.0, np.nan)  # e.g. a column of 1.0 / NaN
    ax = verify_figures({"x": t})["settle_vs_attitude"].axes[0]
    assert offsets(by_gid(ax, "x/not_converged")).shape[0] == np.isnan(t["converged"]).sum()


# ----------------------------------------------------------------------------- files
def _png_size(data: bytes):
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and data[12:16] == b"IHDR"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_files_are_valid_and_deterministic(tmp_path):
    import xml.etree.ElementTree as ET

    tables = {"a": synthetic_table(30, seed=1), "b": synthetic_table(30, seed=2)}
    formats = ("png", "pdf", "svg")
    first = write_verify_plots(tmp_path / "one" / "nested", tables, formats=formats)
    second = write_verify_plots(tmp_path / "two", tables, formats=[".PNG", "pdf", "svg"])
    assert [p.name for p in first] == [f"{s}.{f}" for f in formats for s in FIGURE_NAMES]
    assert set((tmp_path / "one" / "nested").iterdir()) == set(first)
    for p, q in zip(first, second):
        data = p.read_bytes()
        assert data == q.read_bytes(), p.name  # no timestamps, no random ids
        if p.suffix == ".png":
            w, h = _png_size(data)
            assert w > 800 and h > 500
            from PIL import Image

            Image.open(p).verify()
        elif p.suffix == ".pdf":
            assert data.startswith(b"%PDF-") and b"CreationDate" not in data
        else:
            assert ET.fromstring(data).tag == "{http://www.w3.org/2000/svg}svg"
            assert not re.search(rb"<dc:date>", data)


def test_writer_leaves_pyplot_alone(tmp_path):
    import matplotlib
    import matplotlib.pyplot as plt

    before = matplotlib.get_backend(), plt.get_fignums()
    write_verify_plots(tmp_path, {"a": synthetic_table(10)})
    assert (matplotlib.get_backend(), plt.get_fignums()) == before


def test_bad_inputs_raise_and_write_nothing(tmp_path):
    t = synthetic_table(10)
    out = tmp_path / "out"
    shorter = {k: v[:9] for k, v in t.items()}
    other_ic = {**t, "qw": -t["qw"]}
    missing = {k: v for k, v in t.items() if k != "max_z"}
    cases = [
        ({}, {}, "at least one"),
        ({"a": t, "b": shorter}, {}, "same samples"),
        ({"a": t, "b": other_ic}, {}, "initial conditions"),
        ({"a": missing}, {}, "max_z"),
        ({"": t}, {}, "non-empty"),
        ({"a": t}, {"formats": ("jpg",)}, "format"),
        ({"a": t}, {"target_attitude": np.ones((3, 3))}, "target_attitude"),
    ]
    for results, kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            write_verify_plots(out, results, **kwargs)
    assert not out.exists()


def test_target_attitude_shifts_the_attitude_error():
    t = synthetic_table(20, frac=1.0)
    q = np.column_stack([t[c] for c in ("qw", "qx", "qy", "qz")])
    R_star = np.diag([1.0, -1.0, -1.0])  # upside-down target
    ax = verify_figures({"a": t}, target_attitude=R_star)["settle_vs_attitude"].axes[0]
    np.testing.assert_array_equal(offsets(by_gid(ax, "a/converged"))[:, 0], attitude_error_deg(q, R_star))
    assert not np.allclose(attitude_error_deg(q, R_star), attitude_error_deg(q))

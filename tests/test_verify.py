"""Monte Carlo verification of almost-global stability (Theorem 4.6): vtolpc.verify.run, vtolpc.sim.batch.

Settings: digital control at 500 Hz with dt = 2 ms, 8 samples in chunks of 4 (one compiled shape
shared by every test here), t_final = 40 s with the default tolerances (0.05 m, 2 deg, held for the
last 5 s): paper case 2 (upside-down) enters 5 cm at about 30 s, so a 40 s horizon fits (it needs
about 38 s to reach 1 cm, which these tolerances do not ask for).
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

import vtolpc
from _support import fast_subset
from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.model.vehicle import State
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.spec import Perturbations, SpecError, Timing
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan, VerifyResult
from vtolpc.verify.run import run_verify
from vtolpc.verify.sampling import (
    INITIAL_COLUMNS,
    InitialConditions,
    read_initial_csv,
    sample_initial_conditions,
)
from vtolpc.verify.statistics import mcnemar_p, wilson_interval

T_FINAL, DT, RATE, CHUNK, N = 40.0, 2e-3, 500.0, 4, 8
TIMING = Timing(T_FINAL, DT, "digital", RATE)
VCFG = VerifyConfig(TIMING, chunk=CHUNK)
SAMPLING = dict(radius=1.0, max_speed=0.5, max_rate=1.0, seed=3)


def _verify(controllers, plant, ic, config, out, *, perturbations=None, seed=0, describe=None, **kw):
    """``run_verify`` of the plan of these arguments; its summary dict (``None`` while chunks remain)."""
    pert = Perturbations() if perturbations is None else perturbations
    plan = VerifyPlan(controllers, plant, ic, config, pert, seed, describe=describe or {})
    result = run_verify(plan, out, **kw)
    return None if result is None else result.summary


class HemisphereAC(AbstractAC):
    """Only locally stable: the paper's stabiliser while the thrust axis is within 90 deg of its
    reference (``Rt[2, 2] > 0``), pure damping otherwise, so an upside-down vehicle stays upside
    down (and, thrusting along -b3 = +e3, falls)."""

    inner: ChaturvediAttitude

    def __init__(self):
        self.inner = ChaturvediAttitude()

    def torque(self, R, w, vehicle):
        return jnp.where(R[2, 2] > 0, self.inner.torque(R, w, vehicle), -self.inner.K_w @ w)


def _hemisphere(sc):
    """The paper's composition with the only locally stable :class:`HemisphereAC`."""
    return vtolpc.PositionController(
        vtolpc.NestedSaturation(), vtolpc.FixedHeadingExtraction(), HemisphereAC(), sc.vehicle, sc.target
    )


@pytest.fixture(scope="module")
def case2():
    sc = vtolpc.get_scenario("paper-case2")
    return sc, sc.build_controller()


@pytest.fixture(scope="module")
def ic(case2):
    return sample_initial_conditions(N, np.asarray(case2[0].initial.x), **SAMPLING)


@pytest.fixture(scope="module")
def report(case2, ic, tmp_path_factory):
    sc, ctl = case2
    out = tmp_path_factory.mktemp("verify")
    result = run_verify(VerifyPlan(ctl, sc.vehicle, ic, VCFG, describe={"scenario": sc.name}), out)
    assert isinstance(result, VerifyResult) and result.out_dir == out
    return out, result.summary


def _rows(out):
    import csv

    with open(out / "samples.csv") as f:
        return list(csv.DictReader(f))


def _files(out):
    return (out / "summary.json").read_bytes(), (out / "samples.csv").read_bytes()


# ----------------------------------------------------------------------------- sampling
def test_sampling_special_attitudes_and_bounds(ic):
    R = ic.rotations()
    np.testing.assert_array_equal(R[0], np.eye(3))
    np.testing.assert_array_equal(R[1], np.diag([1.0, -1.0, -1.0]))  # upside-down = pi about e1
    np.testing.assert_array_equal(R[2], np.diag([-1.0, 1.0, -1.0]))
    np.testing.assert_array_equal(R[3], np.diag([-1.0, -1.0, 1.0]))
    assert ic.labels[1].startswith("upside-down") and ic.labels[4:] == ("",) * (N - 4)
    np.testing.assert_array_equal(ic.x[:4], np.ones((4, 3)))
    assert np.all(np.linalg.norm(ic.x - 1.0, axis=1) <= 1.0)
    assert np.all(np.linalg.norm(ic.v, axis=1) <= 0.5) and np.all(np.linalg.norm(ic.w, axis=1) <= 1.0)
    np.testing.assert_allclose(np.linalg.norm(ic.q, axis=1), 1.0, atol=1e-12)
    for M in R:
        assert vtolpc.is_rotation(M)


def test_sampling_is_seeded_and_uniform():
    a = sample_initial_conditions(2000, np.zeros(3), seed=1)
    b = sample_initial_conditions(2000, np.zeros(3), seed=1)
    c = sample_initial_conditions(2000, np.zeros(3), seed=2)
    np.testing.assert_array_equal(a.table(), b.table())
    assert not np.array_equal(a.table(), c.table())
    # Haar measure: E[R] = 0 and the rotation angle has density (1 - cos t) / pi, mean pi/2 + 2/pi
    R = a.rotations()[4:]
    assert np.max(np.abs(R.mean(axis=0))) < 0.06
    angle = np.asarray(vtolpc.geodesic_angle(R))
    assert abs(angle.mean() - (np.pi / 2 + 2 / np.pi)) < 0.05
    # positions uniform in the unit ball: E|x|^2 = 3/5
    assert abs(np.mean(np.sum(a.x[4:] ** 2, axis=1)) - 0.6) < 0.03
    s = sample_initial_conditions(64, np.zeros(3), seed=1, sobol=True)
    assert np.all(np.linalg.norm(s.x, axis=1) <= 1.0) and len(s) == 64


def test_initial_csv_round_trip(report, ic, tmp_path):
    out, _ = report
    back = read_initial_csv(out / "samples.csv")  # extra columns are ignored
    np.testing.assert_array_equal(back.table(), ic.table())
    bad = tmp_path / "bad.csv"
    bad.write_text(",".join(INITIAL_COLUMNS[:-1]) + "\n")
    with pytest.raises(ValueError, match="lacks the column"):
        read_initial_csv(bad)
    bad.write_text(",".join(INITIAL_COLUMNS) + "\n" + ",".join(["0"] * 12 + ["oops"]) + "\n")
    with pytest.raises(ValueError, match="line 2: column wz"):
        read_initial_csv(bad)


def test_wilson_interval():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(1000, 1000)
    assert hi == 1.0 and lo == pytest.approx(0.99617, abs=1e-5)


# ----------------------------------------------------------------------------- batched = single runs
@pytest.mark.parametrize("index", [1, 6])
def test_batched_summaries_equal_single_simulation(case2, ic, report, index):
    sc, ctl = case2
    out, _ = report
    row = _rows(out)[index]
    R = ic.rotations()
    traj = vtolpc.simulate(
        ctl,
        vtolpc.State(ic.x[index], ic.v[index], R[index], ic.w[index]),
        timing=Timing(t_final=T_FINAL, dt=DT, control="digital", control_rate=RATE),
    )
    err = np.linalg.norm(traj.x, axis=1)
    outside = np.flatnonzero(err >= VCFG.tolerance.eps_x)
    settle = traj.t[outside[-1] + 1]
    ang = np.degrees(np.asarray(vtolpc.geodesic_angle(traj.R)))  # R* = I
    hold = traj.t >= T_FINAL - VCFG.t_hold - 1e-9
    converged = bool(np.all(err[hold] < VCFG.tolerance.eps_x) and np.all(ang[hold] < VCFG.tolerance.eps_R_deg))
    assert row["converged"] == ("1" if converged else "0")
    assert float(row["settle_time"]) == pytest.approx(settle, abs=1e-12)
    tilt = np.degrees(np.arccos(np.clip(traj.R[:, 2, 2], -1, 1)))
    assert float(row["max_tilt_deg"]) == pytest.approx(tilt.max(), rel=1e-9, abs=1e-9)
    assert float(row["max_z"]) == pytest.approx(traj.x[:, 2].max(), rel=1e-12)
    assert float(row["max_thrust"]) == pytest.approx(traj.u.max(), rel=1e-12)
    assert float(row["min_thrust"]) == pytest.approx(traj.u.min(), rel=1e-12)
    assert float(row["max_torque"]) == pytest.approx(np.linalg.norm(traj.tau, axis=1).max(), rel=1e-12)
    assert float(row["final_error"]) == pytest.approx(err[-1], rel=1e-9)


def test_batched_continuous_mode_equals_simulate(case2, ic):
    sc, ctl = case2
    cfg = Timing(2.0, 2e-3)
    R = ic.rotations()
    idx = np.array([1, 5])
    s, _ = batch_summaries(
        ctl,
        sc.vehicle,
        State(ic.x[idx], ic.v[idx], R[idx], ic.w[idx]),
        cfg,
        tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0),
    )
    for j, i in enumerate(idx):
        traj = vtolpc.simulate(ctl, vtolpc.State(ic.x[i], ic.v[i], R[i], ic.w[i]), timing=Timing(t_final=2.0, dt=2e-3))
        assert s["max_z"][j] == pytest.approx(traj.x[:, 2].max(), rel=1e-12)
        assert s["max_thrust"][j] == pytest.approx(traj.u.max(), rel=1e-12)
        assert s["min_b3z"][j] == pytest.approx(traj.R[:, 2, 2].min(), abs=1e-12)
        assert s["final_error"][j] == pytest.approx(np.linalg.norm(traj.x[-1]), rel=1e-12)
        assert s["bad_step"][j] == -1


# ----------------------------------------------------------------------------- the report
def test_paper_controller_converges_on_every_sample(report):
    out, summary = report
    assert summary["samples"] == N and summary["converged"] == N and summary["fraction_converged"] == 1.0
    assert summary["failing_indices"] == [] and summary["diverged"] == 0
    lo, hi = summary["ci95"]
    assert 0.6 < lo < 1.0 and hi == 1.0
    assert [c["label"] for c in summary["special"]][0] == "identity"
    assert all(c["converged"] for c in summary["special"])
    q = summary["settle_time_quantiles"]
    assert 0 < q["p50"] <= q["p90"] <= q["max"] < T_FINAL - VCFG.t_hold
    assert set(summary["worst_cases"][0]["initial"]) == set(INITIAL_COLUMNS)
    rows = _rows(out)
    assert [int(r["index"]) for r in rows] == list(range(N))
    assert {"converged", "settle_time", "max_tilt_deg", "max_z", *INITIAL_COLUMNS} <= set(rows[0])
    assert float(rows[1]["max_tilt_deg"]) == pytest.approx(180.0)


def test_locally_stable_attitude_law_is_reported_failing(case2, ic, tmp_path):
    sc, _ = case2
    ctl = _hemisphere(sc)
    summary = _verify(ctl, sc.vehicle, ic, VCFG, tmp_path)
    failing = summary["failing_indices"]
    assert 1 in failing and 2 in failing  # the upside-down starts stay upside down
    assert 0 not in failing  # upright: the law is the paper's there
    assert summary["fraction_converged"] < 1.0 and summary["ci95"][0] < 1.0
    worst = summary["worst_cases"][0]
    assert not worst["converged"] and worst["index"] in failing and "initial" in worst
    rows = _rows(tmp_path)
    assert rows[1]["converged"] == "0" and rows[1]["settle_time"] == ""
    assert float(rows[1]["max_z"]) > 100.0  # it fell


def test_huge_mass_plant_fails_everywhere(case2, ic, tmp_path):
    sc, ctl = case2
    heavy = vtolpc.Vehicle(20.0, sc.vehicle.inertia, 9.81)  # the controller believes 2 kg
    summary = _verify(ctl, heavy, ic, VCFG, tmp_path)
    assert summary["converged"] == 0 and summary["failing_indices"] == list(range(N))
    assert summary["ci95"][1] < 0.5 and summary["extremes"]["max_z"] > 1000.0


def test_same_seed_same_report(case2, ic, report, tmp_path):
    sc, ctl = case2
    again = sample_initial_conditions(N, np.asarray(sc.initial.x), **SAMPLING)
    _verify(ctl, sc.vehicle, again, VCFG, tmp_path, describe={"scenario": sc.name})
    assert _files(tmp_path) == _files(report[0])


def test_resume_after_interruption_gives_identical_report(case2, ic, report, tmp_path):
    sc, ctl = case2
    kw = dict(describe={"scenario": sc.name})
    assert _verify(ctl, sc.vehicle, ic, VCFG, tmp_path, max_chunks=1, **kw) is None
    assert not (tmp_path / "summary.json").exists()
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == ["chunk_00000.npz"]
    _verify(ctl, sc.vehicle, ic, VCFG, tmp_path, resume=True, **kw)
    assert _files(tmp_path) == _files(report[0])
    (tmp_path / "chunks" / "chunk_00001.npz").unlink()  # lose the last chunk
    _verify(ctl, sc.vehicle, ic, VCFG, tmp_path, resume=True, **kw)
    assert _files(tmp_path) == _files(report[0])
    other = VCFG.replace(tolerance=Tolerance(eps_x=0.1))
    with pytest.raises(ValueError, match="other settings.*eps_x"):
        _verify(ctl, sc.vehicle, ic, other, tmp_path, resume=True, **kw)
    local = _hemisphere(sc)
    with pytest.raises(ValueError, match="controller_sha256"):
        _verify(local, sc.vehicle, ic, VCFG, tmp_path, resume=True, **kw)
    assert _files(tmp_path) == _files(report[0])  # a refused resume leaves the run as it was


def test_nan_sample_does_not_poison_its_chunk(case2, ic, report):
    sc, ctl = case2
    out, _ = report
    cfg = VCFG.timing
    R = ic.rotations()
    x = ic.x[:4].copy()
    x[2] = np.nan
    s, _ = batch_summaries(
        ctl,
        sc.vehicle,
        State(x, ic.v[:4], R[:4], ic.w[:4]),
        cfg,
        tolerance=Tolerance(eps_x=VCFG.tolerance.eps_x, eps_R_deg=VCFG.tolerance.eps_R_deg),
    )
    assert s["bad_step"][2] == 0 and np.all(s["bad_step"][[0, 1, 3]] == -1)
    with np.load(out / "chunks" / "chunk_00000.npz") as ref:
        for k in ("last_out_x", "max_z", "max_thrust", "max_torque", "min_b3z", "final_error"):
            np.testing.assert_array_equal(s[k][[0, 1, 3]], ref[k][[0, 1, 3]])
    # a sample that leaves the bounds mid-run is flagged with its step and frozen
    tight = vtolpc.DivergenceBounds(position=1.9)
    s, _ = batch_summaries(
        ctl,
        sc.vehicle,
        State(ic.x[:4], ic.v[:4], R[:4], ic.w[:4]),
        cfg,
        tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0),
        bounds=tight,
    )
    assert s["bad_step"][1] > 0 and s["bad_step"][0] == -1  # upside-down falls past |x| = 1.9 m
    assert np.all(np.isfinite(s["max_z"]))


# ----------------------------------------------------------------------------- CLI
def test_cli_verify(report, tmp_path):
    from vtolpc.cli.main import app

    runner = CliRunner()
    args = [
        "verify",
        "paper-case2",
        "--samples",
        str(N),
        "--t-final",
        str(T_FINAL),
        "--dt",
        str(DT),
        "--control-rate",
        str(RATE),
        "--chunk",
        str(CHUNK),
        "--seed",
        "3",
        "--max-speed",
        "0.5",
        "--max-rate",
        "1.0",
        "--out",
        str(tmp_path / "v"),
    ]
    res = runner.invoke(app, args + ["--max-chunks", "1"])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "v" / "summary.json").exists()
    res = runner.invoke(app, args + ["--resume"])
    assert res.exit_code == 0, res.output
    assert "converged 8/8" in res.stdout
    summary = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert summary["fraction_converged"] == 1.0
    assert (tmp_path / "v" / "samples.csv").read_text().splitlines()[1:] == (
        report[0] / "samples.csv"
    ).read_text().splitlines()[1:]
    # re-run the samples from the CSV
    res = runner.invoke(app, args[:-1] + [str(tmp_path / "w"), "--initial", str(report[0] / "samples.csv")])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "extra, message",
    [
        (["nope"], "unknown scenario"),
        (["--samples", "0"], "--samples"),
        (["--control", "analog"], "--control"),
        (["--control", "continuous", "--control-rate", "100"], "--control-rate"),
        (["--t-final", "10.0005"], "whole number"),
        (["--eps-deg", "200"], "--eps-deg"),
        (["--t-hold", "50", "--t-final", "10"], "--t-hold"),
        (["--center", "somewhere"], "--center"),
        (["--resume"], "no verify run"),
    ],
)
def test_cli_verify_bad_input(tmp_path, extra, message):
    from vtolpc.cli.main import app

    res = CliRunner().invoke(app, ["verify", "--out", str(tmp_path / "x"), *extra])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vtolpc: error: ") and message in lines[0]
    assert res.stdout == "" and "Traceback" not in res.output


def test_cli_verify_help():
    from vtolpc.cli.main import app

    res = CliRunner().invoke(app, ["verify", "--help"])
    text = " ".join(res.stdout.split())
    assert res.exit_code == 0 and "--samples" in text and "--resume" in text and "--initial" in text
    assert "--max-chunks" not in text


def test_report_of_samples_bad_from_the_start(case2, ic, tmp_path):
    """Initial states built by hand (not validated) that are non-finite: flagged diverged at t = 0."""
    sc, ctl = case2
    x = np.full((4, 3), np.nan)
    bad = InitialConditions(x, ic.v[:4], ic.q[:4], ic.w[:4], ("",) * 4)
    summary = _verify(ctl, sc.vehicle, bad, VCFG, tmp_path)
    assert summary["diverged"] == 4 and summary["converged"] == 0
    assert summary["extremes"]["max_z"] is None and summary["worst_cases"][0]["diverge_time"] == 0.0
    assert _rows(tmp_path)[0]["max_tilt_deg"] == ""


def test_threaded_chunks_give_the_same_report(case2, tmp_path):
    sc, ctl = case2
    ic12 = sample_initial_conditions(12, np.asarray(sc.initial.x), **SAMPLING)  # 3 chunks
    _verify(ctl, sc.vehicle, ic12, VCFG, tmp_path / "one", threads=1)
    _verify(ctl, sc.vehicle, ic12, VCFG, tmp_path / "two", threads=2)
    assert _files(tmp_path / "one") == _files(tmp_path / "two")


# ----------------------------------------------------------------------------- paired comparison
@pytest.fixture(scope="module")
def paired(case2, ic, tmp_path_factory):
    """The paper's controller and the locally stable one on the same samples."""
    sc, ctl = case2
    local = _hemisphere(sc)
    out = tmp_path_factory.mktemp("paired")
    summary = _verify({"paper": ctl, "hemisphere": local}, sc.vehicle, ic, VCFG, out, describe={"scenario": sc.name})
    return out, summary


def test_paired_comparison_reports_each_controller_as_alone(paired, report):
    """Each controller's rows equal its own single-controller run; the top level is the first one's."""
    out, summary = paired
    ref_out, ref = report
    assert (out / "paper" / "samples.csv").read_bytes() == (ref_out / "samples.csv").read_bytes()
    assert (out / "samples.csv").read_bytes() == (ref_out / "samples.csv").read_bytes()
    for key in (
        "samples",
        "converged",
        "fraction_converged",
        "ci95",
        "settle_time_quantiles",
        "failing_indices",
        "worst_cases",
    ):
        assert summary[key] == ref[key], key
    alone = json.loads((out / "hemisphere" / "summary.json").read_text())
    rows = {r["controller"]: r for r in summary["comparison"]["rows"]}
    assert list(rows) == ["paper", "hemisphere"]
    for name, s in (("paper", ref), ("hemisphere", alone)):
        assert rows[name]["converged"] == s["converged"] and rows[name]["ci95"] == s["ci95"]
    md = (out / "comparison.md").read_text()
    assert "| paper |" in md and "| hemisphere |" in md


def test_paired_counts_and_mcnemar(paired):
    """Paired counts from the per-controller rows; the McNemar p-value equals SciPy's exact binomial test."""
    from scipy.stats import binomtest

    out, summary = paired
    conv = {name: np.array([r["converged"] == "1" for r in _rows(out / name)]) for name in ("paper", "hemisphere")}
    (p,) = summary["comparison"]["paired"]
    a, b = conv["paper"], conv["hemisphere"]
    assert (p["both"], p["only_reference"], p["only_other"], p["neither"]) == (
        int(np.sum(a & b)),
        int(np.sum(a & ~b)),
        int(np.sum(~a & b)),
        int(np.sum(~a & ~b)),
    )
    assert p["only_reference"] >= 2 and 1 in p["only_reference_indices"] and 2 in p["only_reference_indices"]
    m = p["only_reference"] + p["only_other"]
    assert p["mcnemar_p"] == pytest.approx(binomtest(p["only_reference"], m, 0.5).pvalue, rel=1e-12)


def test_mcnemar_edge_cases():
    from scipy.stats import binomtest

    assert mcnemar_p(0, 0) == 1.0
    for a, b in ((5, 5), (0, 7), (3, 11), (40, 25)):
        assert mcnemar_p(a, b) == pytest.approx(binomtest(a, a + b, 0.5).pvalue, rel=1e-12)


def test_controller_names_are_checked(case2, ic, tmp_path):
    """Bad controller names are refused when the plan is made (naming the field); ``run_verify``
    takes only a plan; nothing is written."""
    sc, ctl = case2
    for controllers, message in (
        ({"a/b": ctl, "c": ctl}, "directory"),
        ({"chunks": ctl, "c": ctl}, "reserved"),
        ({}, "at least one"),
    ):
        with pytest.raises(SpecError, match=message) as exc:
            _verify(controllers, sc.vehicle, ic, VCFG, tmp_path)
        assert exc.value.field == "controllers"
    with pytest.raises(TypeError, match="VerifyPlan"):
        run_verify({"c": ctl}, tmp_path)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- float32, chunking, Dask
def test_float32_verdicts_agree_with_float64(case2, ic, report, paired, tmp_path):
    """The float32 loop gives the same verdicts as float64 on the same samples, for a convergent
    and a failing controller, and settling times within a few control periods."""
    sc, ctl = case2
    out64, _ = paired
    f32 = VCFG.replace(precision="float32")
    local = _hemisphere(sc)
    _verify({"paper": ctl, "hemisphere": local}, sc.vehicle, ic, f32, tmp_path)
    for name in ("paper", "hemisphere"):
        r64, r32 = _rows(out64 / name), _rows(tmp_path / name)
        assert [r["converged"] for r in r32] == [r["converged"] for r in r64], name
        assert [r["diverged"] for r in r32] == [r["diverged"] for r in r64], name
        for a, b in zip(r64, r32):
            assert (a["settle_time"] == "") == (b["settle_time"] == "")
            if a["settle_time"]:
                assert abs(float(a["settle_time"]) - float(b["settle_time"])) <= 5 * DT
            assert float(b["max_tilt_deg"]) == pytest.approx(float(a["max_tilt_deg"]), abs=0.05)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["precision"] == "float32"


@pytest.mark.slow
def test_float32_keeps_every_registered_controller_in_float32(monkeypatch):
    """Tracing the float32 loop under strict dtype promotion: no float64 constant sneaks in (it would
    silently run in float64, or fail the loop's carry types). The batch's XLA loop is traced (not
    run) with the arguments ``batch_summaries(..., precision="float32")`` gives it."""
    import functools

    import jax

    import vtolpc.sim.batch as batch
    from vtolpc.analysis.comparison import build_comparison_controller
    from vtolpc.control.registry import CONTROLLERS

    real = batch._batch
    traced = []

    def trace_only(b, *, shape):
        with jax.numpy_dtype_promotion("strict"):
            out = jax.eval_shape(functools.partial(real, shape=shape), b)
        traced.append(out)
        return jax.tree_util.tree_map(lambda leaf: np.zeros(leaf.shape, leaf.dtype), out)

    monkeypatch.setattr(batch, "_batch", trace_only)
    sc = vtolpc.get_scenario("paper-case2")
    start = State(np.zeros((2, 3)), np.zeros((2, 3)), np.stack([np.eye(3)] * 2), np.zeros((2, 3)))
    for name in CONTROLLERS:
        ctl = build_comparison_controller(name, sc)
        timings = (Timing(4e-3, 1e-3, "digital", 1e3),) + ((Timing(4e-3, 1e-3),) if name == "paper" else ())
        for timing in timings:
            traced.clear()
            batch_summaries(ctl, sc.vehicle, start, timing, precision="float32", engine="xla")
            (out,) = traced
            for key, leaf in out.items():
                assert leaf.dtype in (jnp.float32, jnp.int32), (name, timing.control, key, leaf.dtype)


@pytest.mark.parametrize("engine, loop", [("xla", "_batch"), ("native", "_run_native")])
def test_chunks_bound_memory(case2, ic, tmp_path, monkeypatch, engine, loop):
    """Every batched call holds at most ``chunk`` samples (one compiled shape), whatever N is, and
    only summaries come back (no trajectory): memory is O(chunk), not O(N); on either engine."""
    import vtolpc.sim.batch as batch

    sc, ctl = case2
    calls = []
    real = getattr(batch, loop)

    def spy(*args, **kw):
        out = real(*args, **kw)
        calls.append((args[0].state.x.shape, {k: v.shape for k, v in out.items()}))
        return out

    monkeypatch.setattr(batch, loop, spy)
    many = sample_initial_conditions(3 * CHUNK + 1, np.asarray(sc.initial.x), **SAMPLING)
    short = VerifyConfig(Timing(0.02, DT, "digital", RATE), chunk=CHUNK, t_hold=0.01)
    summary = _verify(ctl, sc.vehicle, many, short.replace(engine=engine), tmp_path, threads=1)
    assert summary["samples"] == 3 * CHUNK + 1 and summary["engine_used"] == engine
    assert len(calls) == 4 and all(shape == (CHUNK, 3) for shape, _ in calls)
    assert all(all(s == (CHUNK,) for s in outs.values()) for _, outs in calls)


def test_dask_local_cluster_gives_the_same_report(case2, ic, report, tmp_path):
    """Chunks run by two Dask worker processes: the same bytes as the local run."""
    pytest.importorskip("distributed")
    from vtolpc.verify.backends import DaskBackend

    sc, ctl = case2
    _verify(ctl, sc.vehicle, ic, VCFG, tmp_path, describe={"scenario": sc.name}, backend=DaskBackend(workers=2))
    assert _files(tmp_path) == _files(report[0])


def test_backends_validate():
    from vtolpc.verify.backends import DaskBackend, ThreadBackend

    with pytest.raises(ValueError, match="not both"):
        DaskBackend(scheduler="tcp://localhost:8786", workers=2)
    with pytest.raises(ValueError, match="workers"):
        DaskBackend(workers=0)
    with pytest.raises(ValueError, match="threads"):
        ThreadBackend(0)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--controller", "nope"], "unknown controller"),
        (["--controller", "paper", "--controller", "paper"], "twice"),
        (["--precision", "float16"], "--precision"),
        (["--attitude", "yaw"], "--attitude"),
        (["--workers", "2", "--scheduler", "tcp://localhost:1"], "not both"),
        (["--threads", "2", "--workers", "2"], "--threads"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_cli_verify_bad_controller_and_backend(tmp_path, extra, message):
    from vtolpc.cli.main import app

    res = CliRunner().invoke(app, ["verify", "--out", str(tmp_path / "x"), *extra])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines


def test_worst_case_reruns_with_simulate_initial(report, tmp_path):
    """`vtolpc simulate --initial samples.csv --row K` replays sample K: its trajectory's largest z,
    peak thrust and settling agree with the verify row."""
    from vtolpc.cli.main import app

    out, _ = report
    rows = _rows(out)
    k = 1  # upside-down: the largest fall
    traj_path = tmp_path / "k.npz"
    res = CliRunner().invoke(
        app,
        [
            "simulate",
            "paper-case2",
            "--initial",
            str(out / "samples.csv"),
            "--row",
            str(k),
            "--t-final",
            str(T_FINAL),
            "--dt",
            str(DT),
            "--control",
            "digital",
            "--control-rate",
            str(RATE),
            "--out",
            str(traj_path),
        ],
    )
    assert res.exit_code == 0, res.output
    traj = vtolpc.Trajectory.load(traj_path)
    assert np.max(traj.x[:, 2]) == pytest.approx(float(rows[k]["max_z"]), rel=1e-9, abs=1e-9)
    assert np.max(traj.u) == pytest.approx(float(rows[k]["max_thrust"]), rel=1e-9)
    np.testing.assert_allclose(traj.x[0], [float(rows[k][c]) for c in ("x", "y", "z")], rtol=0, atol=0)
    bad = CliRunner().invoke(app, ["simulate", "paper-case2", "--initial", str(out / "samples.csv")])
    assert bad.exit_code == 2 and "--row" in bad.stderr
    bad = CliRunner().invoke(app, ["simulate", "paper-case2", "--initial", str(out / "samples.csv"), "--row", "99"])
    assert bad.exit_code == 2 and "--row must be" in bad.stderr


# ----------------------------------------------------------------------------- perturbed scenarios
@pytest.mark.parametrize("control", fast_subset(["digital", "continuous"], ["digital"]))
def test_batched_perturbed_summaries_equal_simulate_with_the_samples_seed(control):
    """Disturbances, sensor noise and a mixer with rotor lag in the batch: sample i equals
    `simulate(..., seed=seeds[i])` (applied thrust and torque)."""
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    ctl = sc.build_controller()
    mixer = vtolpc.QuadrotorMixer(rotor_min=0.0, rotor_max=8.0, time_constant=0.02)
    pert = sc.perturbations.replace(actuator=mixer)
    assert pert.disturbance is not None and pert.measurement is not None
    rate = 500.0 if control == "digital" else None
    cfg = Timing(1.0, DT, control, rate)
    tol = Tolerance(eps_x=0.05, eps_R_deg=2.0)
    ic = sample_initial_conditions(3, np.asarray(sc.initial.x), radius=0.5, seed=1)
    R, seeds = ic.rotations(), np.array([7, 8, 9])
    start = State(ic.x, ic.v, R, ic.w)
    s, _ = batch_summaries(ctl, sc.vehicle, BatchStart(start, seeds=seeds), cfg, pert, tolerance=tol)
    for i in range(3):
        traj = vtolpc.simulate(
            ctl,
            vtolpc.State(ic.x[i], ic.v[i], R[i], ic.w[i]),
            timing=Timing(t_final=1.0, dt=DT, control=control, control_rate=rate),
            perturbations=pert,
            plant=sc.vehicle,
            seed=int(seeds[i]),
        )
        assert s["max_z"][i] == pytest.approx(traj.x[:, 2].max(), rel=1e-12)
        assert s["max_thrust"][i] == pytest.approx(traj.u.max(), rel=1e-12)
        assert s["min_thrust"][i] == pytest.approx(traj.u.min(), rel=1e-12)
        assert s["max_torque"][i] == pytest.approx(np.linalg.norm(traj.tau, axis=1).max(), rel=1e-12)
        assert s["min_b3z"][i] == pytest.approx(traj.R[:, 2, 2].min(), abs=1e-12)
        assert s["final_error"][i] == pytest.approx(
            np.linalg.norm(traj.x[-1] - np.asarray(sc.target.position)), rel=1e-9
        )
        assert s["bad_step"][i] == -1
    other, _ = batch_summaries(ctl, sc.vehicle, BatchStart(start, seeds=seeds + 1), cfg, pert, tolerance=tol)
    assert not np.array_equal(other["max_torque"], s["max_torque"])  # the seed matters


def test_verify_perturbed_scenario_names_each_samples_seed(tmp_path):
    """A disturbed scenario: sample i runs with seed base + i (re-runnable alone), recorded in the
    manifest and the worst cases; the same base gives the same report, another base another one."""
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    ctl = sc.build_controller()
    pert = Perturbations(disturbance=sc.perturbations.disturbance, measurement=sc.perturbations.measurement)
    ic4 = sample_initial_conditions(4, np.asarray(sc.initial.x), seed=2)
    short = VerifyConfig(
        Timing(0.5, DT, "digital", RATE), tolerance=Tolerance(eps_x=5.0, eps_R_deg=90.0), chunk=4, t_hold=0.1
    )
    a = _verify(ctl, sc.vehicle, ic4, short, tmp_path / "a", perturbations=pert, seed=41)
    _verify(ctl, sc.vehicle, ic4, short, tmp_path / "b", perturbations=pert, seed=41)
    c = _verify(ctl, sc.vehicle, ic4, short, tmp_path / "c", perturbations=pert, seed=42)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    assert _files(tmp_path / "a")[1] != _files(tmp_path / "c")[1]
    assert a["settings"]["perturbation_seed"] == 41
    recorded = a["settings"]["perturbations"]  # the two that are on, by type; the others off
    assert set(recorded) == {"disturbance", "measurement", "actuator", "delay"}
    assert recorded["disturbance"]["type"] == "vtolpc.RandomDisturbance"
    assert recorded["measurement"]["type"] == "vtolpc.MeasurementNoise"
    assert recorded["actuator"] is None and recorded["delay"] is False
    assert all(w["seed"] == 41 + w["index"] for w in a["worst_cases"])
    assert c["settings"]["perturbation_seed"] == 42
    # a perturbation that is not one is refused before anything runs
    with pytest.raises(SpecError, match="perturbations must be Perturbations") as exc:
        _verify(ctl, sc.vehicle, ic4, short, tmp_path / "d", perturbations={"wind": sc.perturbations.disturbance})
    assert exc.value.field == "perturbations"
    with pytest.raises(SpecError, match="disturbance must be an AbstractDisturbance") as exc:
        Perturbations(disturbance=sc.perturbations.measurement)
    assert exc.value.field == "disturbance"
    assert not (tmp_path / "d").exists()


def test_float32_perturbed_loop_tracks_float64():
    """A disturbance in float32: the perturbed loop's plumbing (held samples, stage times, the
    applied force and torque) follows the float64 run closely. The disturbance is a deterministic
    gust, since random draws are made in the loop's dtype (32-bit words in float32, so float32 and
    float64 runs of one seed fly different noise; ``test_native_random`` checks each stream).
    Random attitudes only: from the special ones (saddles of the attitude error, e.g. upside-down)
    the escape amplifies any rounding difference, which is physics, not an error of the float32 loop."""
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    ctl = sc.build_controller()
    cfg = Timing(2.0, DT, "digital", RATE)
    ic = sample_initial_conditions(3, np.asarray(sc.initial.x), radius=0.5, seed=4, special=False)
    R = ic.rotations()
    gust = vtolpc.SinusoidalGust(
        2.0, 0.5, direction=(1.0, 1.0, 0.0), torque_amplitude=0.05, torque_axis=(0.0, 0.0, 1.0)
    )
    start = BatchStart(State(ic.x, ic.v, R, ic.w), seeds=np.array([3, 4, 5]))
    kw = dict(tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0))
    s64, _ = batch_summaries(ctl, sc.vehicle, start, cfg, Perturbations(disturbance=gust), **kw)
    s32, _ = batch_summaries(ctl, sc.vehicle, start, cfg, Perturbations(disturbance=gust), precision="float32", **kw)
    assert np.array_equal(s32["bad_step"], s64["bad_step"])
    for key in ("max_z", "max_thrust", "min_thrust", "final_error"):
        np.testing.assert_allclose(s32[key], s64[key], rtol=2e-3, atol=2e-3, err_msg=key)


def test_tilt_criterion_for_a_heading_hold_law(tmp_path):
    """Heading hold keeps its yaw: judged against R* it 'fails' on samples that start yawed; judged on
    the thrust axis only (attitude='tilt') the same runs converge. The tilt cosine equals
    (R* e3).(R e3) of the final state of a single simulation."""
    from vtolpc.analysis.comparison import build_comparison_controller

    sc = vtolpc.get_scenario("paper-case1")
    ctl = build_comparison_controller("heading-hold", sc)
    yaw = np.radians(60.0)
    q = np.array([[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]] * 2)
    x0 = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    ic2 = vtolpc.InitialConditions(x0, np.zeros((2, 3)), q, np.zeros((2, 3)), ("", ""))
    base = VerifyConfig(Timing(20.0, DT, "digital", RATE), chunk=2, t_hold=2.0)
    full = _verify(ctl, sc.vehicle, ic2, base, tmp_path / "full")
    tilt = _verify(ctl, sc.vehicle, ic2, base.replace(tolerance=Tolerance(attitude="tilt")), tmp_path / "tilt")
    assert full["converged"] == 0 and tilt["converged"] == 2
    R = ic2.rotations()
    traj = vtolpc.simulate(
        ctl,
        vtolpc.State(x0[0], np.zeros(3), R[0], np.zeros(3)),
        timing=Timing(t_final=20.0, dt=DT, control="digital", control_rate=RATE),
        plant=sc.vehicle,
    )
    Rs = np.asarray(sc.target.attitude)  # paper case 1: R* = Rz(90 deg), so the held 60 deg is 30 deg off
    cos_tilt = float(Rs[:, 2] @ traj.R[-1][:, 2])
    cos_full = 0.5 * (float(np.trace(Rs.T @ traj.R[-1])) - 1.0)
    row = _rows(tmp_path / "tilt")[0]
    assert float(row["final_attitude_error_deg"]) == pytest.approx(np.degrees(np.arccos(min(1.0, cos_tilt))), abs=1e-6)
    full_deg = float(_rows(tmp_path / "full")[0]["final_attitude_error_deg"])
    assert full_deg == pytest.approx(np.degrees(np.arccos(cos_full)), abs=1e-6) and full_deg == pytest.approx(
        30.0, abs=0.5
    )

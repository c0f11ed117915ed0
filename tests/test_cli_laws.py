"""The CLI's position-law options (``simulate --pmpc/--saturation/--mass/--nominal-mass``) and
``vtolpc compare-laws``.

Fast tests replace the simulator with synthetic trajectories where only the CLI's wiring is under
test. The end-to-end ones simulate ``mass-mismatch`` for 1 s at dt = 10 ms (100 steps): one
compilation per law, shared through :class:`_Runs` by every test of this module, so that each test
pays at most one compilation. The acceptance check compares the numbers that
``compare-laws`` writes with :func:`vtolpc.position_law_metrics` computed on trajectories written
by separate ``vtolpc simulate --pmpc ...`` runs and loaded back from their ``.npz``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import numpy as np
import pytest

import vtolpc
import vtolpc.analysis.laws as laws_module
import vtolpc.scenarios.library as library_module
from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from _support import fast_subset, static_offset
from vtolpc import SimulationDiverged, State, Trajectory
from vtolpc.analysis.laws import position_law_metrics
from vtolpc.control.registry import PMPC_LAWS, SATURATIONS, build_pmpc
from vtolpc.control.state import ControllerState

LAWS = list(PMPC_LAWS)
SHORT = ("--t-final", "1", "--dt", "0.01")  # 100 steps: compilation dominates


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def cell(text):
    """A laws.csv cell back to its value: '' is None, true/false are booleans, else a float."""
    if text == "":
        return None
    return {"true": True, "false": False}[text] if text in ("true", "false") else float(text)


# ----------------------------------------------------------------------------- synthetic runs
def synthetic_trajectory(n=11, dt=0.1, z0=None, start=2.0, end=0.005, meta=None):
    """A trajectory whose error decays geometrically from ``start`` to ``end`` (no simulation); its
    controller state is ``z0`` (a :class:`ControllerState`, default an empty one) at every sample."""
    z0 = ControllerState.make() if z0 is None else z0
    z = jax.tree_util.tree_map(lambda a: np.repeat(np.asarray(a)[None], n, axis=0), z0)
    t = np.arange(n) * dt
    err = start * (end / start) ** (t / t[-1])
    x = np.zeros((n, 3))
    x[:, 0] = err
    R = np.tile(np.eye(3), (n, 1, 1))
    R[:, 0, 0] = R[:, 2, 2] = np.cos(np.linspace(0.2, 0.0, n))
    R[:, 0, 2] = np.sin(np.linspace(0.2, 0.0, n))
    R[:, 2, 0] = -R[:, 0, 2]
    u = 19.62 + np.sin(t)
    meta = {**(meta or {}), "target": {"position": [0.0, 0.0, 0.0], "attitude": np.eye(3).tolist()}}
    traj = Trajectory(t, x, np.zeros((n, 3)), R, np.zeros((n, 3)), z, u, np.zeros((n, 3)), {}, meta)
    meta["controller_state"] = traj.state_layout()  # what the simulator records, for Trajectory.load
    return traj


def fake_run(controller, initial, timing, meta=None):
    """The synthetic run of ``controller`` over ``timing`` (its state the controller's initial one)."""
    return synthetic_trajectory(timing.n_steps + 1, timing.dt, controller.initial_state(initial), meta=meta)


@pytest.fixture
def fake_simulate(monkeypatch):
    """Replace the simulator that ``Scenario.simulate`` (used by ``simulate``) calls and record each
    call's arguments."""
    calls = []

    def fake(controller, initial, timing, perturbations, **kwargs):
        calls.append({"controller": controller, "timing": timing, "perturbations": perturbations, **kwargs})
        return fake_run(controller, initial, timing, kwargs.get("meta"))

    monkeypatch.setattr(library_module, "simulate", fake)
    return calls


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if either command starts a simulation (bad input must be caught before)."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the CLI simulated despite bad input")

    monkeypatch.setattr(vtolpc, "simulate", forbidden)
    monkeypatch.setattr(library_module, "simulate", forbidden)  # what Scenario.simulate calls
    monkeypatch.setattr(laws_module, "simulate_position_laws", forbidden)


# ----------------------------------------------------------------------------- help
def test_compare_laws_help():
    result = invoke("compare-laws", "--help")
    assert result.exit_code == 0, result.output
    text = " ".join(result.stdout.split())
    for word in (
        "--pmpc",
        "--saturation",
        "--nominal-mass",
        "--t-final",
        "--dt",
        "--out-dir",
        "--tolerance",
        "laws.csv",
        "laws.md",
        "position_error.png",
        "mass-mismatch",
        "diverges",
        *LAWS,
    ):
        assert word in text, word


def test_simulate_help_lists_the_laws():
    text = " ".join(invoke("simulate", "--help").stdout.split())
    for word in ("--pmpc", "--saturation", "--mass", "--nominal-mass", "tanh", "linear-zone", *LAWS):
        assert word in text, word


# ----------------------------------------------------------------------------- bad input
LAW_NAMES = ["nested-saturation", "nested-integral", "pid-antiwindup"]
SAT_NAMES = ["tanh", "linear-zone"]
BAD_COMMON = [
    (["--pmpc", "nope"], ["--pmpc", "'nope'", *LAW_NAMES]),
    (["--pmpc", "NESTED-SATURATION"], ["--pmpc", *LAW_NAMES]),
    (["--saturation", "atan"], ["--saturation", "'atan'", *SAT_NAMES]),
    (["--mass", "0"], ["--mass", "> 0"]),
    (["--mass", "-2"], ["--mass", "> 0"]),
    (["--mass", "nan"], ["--mass", "> 0"]),
    (["--nominal-mass", "0"], ["--nominal-mass", "> 0"]),
    (["--nominal-mass", "-1.8"], ["--nominal-mass", "> 0"]),
    (["--nominal-mass", "inf"], ["--nominal-mass", "> 0"]),
]


@pytest.mark.parametrize("args, words", BAD_COMMON)
def test_simulate_bad_law_options(args, words, no_simulation):
    assert_one_line_error(invoke("simulate", "mass-mismatch", *args), 2, *words)


@pytest.mark.parametrize(
    "args, words",
    [
        *BAD_COMMON,
        (["--pmpc", "nested-integral,nope"], ["--pmpc", "'nope'", *LAW_NAMES]),
        (["nope"], ["unknown scenario 'nope'", "mass-mismatch"]),
        (["--tolerance", "0"], ["--tolerance", "> 0"]),
        (["--tolerance", "-0.01"], ["--tolerance", "> 0"]),
        (["--t-final", "0"], ["--t-final", "> 0"]),
        (["--dt", "-0.01"], ["--dt", "> 0"]),
        (["--t-final", "1", "--dt", "0.3"], ["--t-final", "whole number of steps"]),
    ],
)
def test_compare_laws_bad_input(args, words, no_simulation, tmp_path):
    assert_one_line_error(invoke("compare-laws", *args, "--out-dir", tmp_path / "out"), 2, *words)


def test_simulate_takes_one_law(no_simulation):
    assert_one_line_error(
        invoke("simulate", "mass-mismatch", "--pmpc", "nested-saturation,pid-antiwindup"),
        2,
        "--pmpc",
        "one position law",
        "compare-laws",
    )


def test_compare_laws_out_dir_is_a_file(no_simulation, tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    assert_one_line_error(invoke("compare-laws", "--out-dir", f), 2, "--out-dir", "not a directory")


# ----------------------------------------------------------------------------- simulate wiring
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("saturation", list(SATURATIONS))
def test_simulate_builds_the_law_and_masses(law, saturation, fake_simulate, tmp_path):
    out = tmp_path / "run.npz"
    result = invoke(
        "simulate",
        "mass-mismatch",
        "--pmpc",
        law,
        "--saturation",
        saturation,
        "--nominal-mass",
        "1.9",
        "--mass",
        "2.1",
        *SHORT,
        "--out",
        out,
    )
    assert result.exit_code == 0, result.output
    (call,) = fake_simulate
    ctl = call["controller"]
    assert type(ctl.pmpc) is PMPC_LAWS[law] and type(ctl.pmpc.saturation) is SATURATIONS[saturation]
    assert float(ctl.vehicle.mass) == 1.9 and float(call["plant"].mass) == 2.1  # controller's vs plant's mass
    assert np.allclose(call["plant"].inertia, vtolpc.get_scenario("mass-mismatch").vehicle.inertia)
    meta = Trajectory.load(out).meta
    assert meta["parameters"]["pmpc"] == law and meta["parameters"]["saturation"] == saturation
    assert meta["parameters"]["mass"] == 2.1 and meta["parameters"]["nominal_mass"] == 1.9
    assert meta["scenario"]["vehicle"]["mass"] == 2.1 and meta["scenario"]["nominal"]["mass"] == 1.9
    eq = build_pmpc(law, saturation).hover_equilibrium(2.1 / 1.9, vtolpc.Vehicle(1.9, ctl.vehicle.inertia))
    hover = meta["hover_analysis"]
    assert hover["mass_ratio"] == pytest.approx(2.1 / 1.9) and hover["holds_hover"] is True
    assert hover["predicted_offset"] == pytest.approx(eq.offset_norm, abs=1e-15)
    assert "hover analysis" in result.stdout and law in result.stdout
    if PMPC_LAWS[law]().integral_dim:
        assert "final controller state" in result.stdout and "|pmpc| = " in result.stdout
    else:
        assert "|pmpc|" not in result.stdout


def test_simulate_defaults_are_the_scenarios(fake_simulate):
    result = invoke("simulate", "mass-mismatch", *SHORT)
    assert result.exit_code == 0, result.output
    (call,) = fake_simulate
    assert type(call["controller"].pmpc) is vtolpc.NestedSaturation
    assert type(call["controller"].pmpc.saturation) is vtolpc.TanhSaturation
    assert float(call["controller"].vehicle.mass) == 1.8 and float(call["plant"].mass) == 2.0
    # eq. (9) keeps a ~3 m offset under the 10 % mass error: a warning on stderr, not an error
    offset = f"{static_offset(2.0 / 1.8 * 9.81 - 9.81):.4g} m"  # the closed form, printed as the CLI prints it
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vtolpc: warning: ")
    assert offset in lines[0] and "by design" in lines[0]
    assert f"predicted steady offset {offset}" in result.stdout


def test_simulate_saturation_alone_keeps_the_papers_law(fake_simulate, tmp_path):
    out = tmp_path / "run.npz"
    result = invoke("simulate", "mass-mismatch", "--saturation", "linear-zone", *SHORT, "--out", out)
    assert result.exit_code == 0, result.output
    pmpc = fake_simulate[0]["controller"].pmpc
    assert type(pmpc) is vtolpc.NestedSaturation and type(pmpc.saturation) is vtolpc.LinearZoneSaturation
    p = Trajectory.load(out).meta["parameters"]
    assert (p["pmpc"], p["saturation"]) == ("nested-saturation", "linear-zone")
    # eq. (9) with the linear zone: every level works in its linear part (|s| <= 3), so K2 xt3 = d
    d = 9.81 * (2.0 / 1.8 - 1.0)
    assert f"{static_offset(d, level_inverse=lambda y, lam=1.0: y):.4g} m" in result.stderr


def test_simulate_paper_case_has_no_warning(fake_simulate):
    result = invoke("simulate", "paper-case1", *SHORT)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    assert "predicted steady offset 0 m" in result.stdout
    assert float(fake_simulate[0]["controller"].vehicle.mass) == 2.0 == float(fake_simulate[0]["plant"].mass)


def test_simulate_mass_keeps_the_nominal(fake_simulate):
    """--mass changes the plant only: the controller keeps the scenario's nominal vehicle."""
    result = invoke("simulate", "paper-case1", "--mass", "2.2", *SHORT)
    assert result.exit_code == 0, result.output
    assert float(fake_simulate[0]["controller"].vehicle.mass) == 2.0 and float(fake_simulate[0]["plant"].mass) == 2.2


def test_simulate_warns_when_hover_is_impossible(fake_simulate):
    """m/m_nominal = 2.5: eq. (9) would need 14.7 m/s^2 of its 5 m/s^2 outer bound; warn and simulate."""
    result = invoke("simulate", "mass-mismatch", "--mass", "4.5", *SHORT)
    assert result.exit_code == 0, result.output
    assert len(fake_simulate) == 1
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("vtolpc: warning: ") and "cannot hold hover" in line and "shortfall" in line
    assert "cannot hold hover" in result.stdout


# ----------------------------------------------------------------------------- compare-laws wiring
def test_compare_laws_reports_a_divergence_as_a_row(monkeypatch, tmp_path):
    """A law whose run diverges is a row saying so (exit 0); the others are reported as usual."""

    def fake(controller, initial, timing, perturbations, **kwargs):
        traj = fake_run(controller, initial, timing, kwargs.get("meta"))
        if isinstance(controller.pmpc, vtolpc.NestedSaturationIntegral):
            raise SimulationDiverged(
                "simulation diverged at t = 0.5 s (the divergence bounds)",
                time=0.5,
                state=State(*initial),
                trajectory=traj,
            )
        return traj

    monkeypatch.setattr(library_module, "simulate", fake)
    out = tmp_path / "out"
    result = invoke("compare-laws", *SHORT, "--out-dir", out)
    assert result.exit_code == 0, result.output
    rows = {r["law"]: r for r in read_csv(out / "laws.csv")}
    assert list(rows) == LAWS
    bad = rows["nested-integral"]
    assert bad["status"].startswith("diverged: simulation diverged at t = 0.5 s")
    assert bad["final_error_m"] == bad["settle_time_s"] == bad["peak_thrust_N"] == ""
    assert bad["holds_hover"] == "true" and float(bad["predicted_offset_m"]) == 0.0
    good = synthetic_trajectory(101, 0.01)
    m = position_law_metrics(good)
    for law in ("nested-saturation", "pid-antiwindup"):
        assert rows[law]["status"] == "ok"
        assert float(rows[law]["final_error_m"]) == m["final_error"]
        assert float(rows[law]["settle_time_s"]) == m["settle_time"]
    assert any(
        "nested-integral (eq. 10)" in line and "diverged at t = 0.5 s" in line for line in result.stdout.splitlines()
    )
    assert "nested-integral: simulation diverged at t = 0.5 s" in result.stdout
    assert "diverged" in (out / "laws.md").read_text()
    assert (out / "position_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_laws_selected_laws_and_masses(monkeypatch, tmp_path):
    seen = []

    def fake(controller, initial, timing, perturbations, **kwargs):
        seen.append(
            (
                type(controller.pmpc),
                type(controller.pmpc.saturation),
                float(controller.vehicle.mass),
                float(kwargs["plant"].mass),
                timing.t_final,
                timing.dt,
            )
        )
        return fake_run(controller, initial, timing)

    monkeypatch.setattr(library_module, "simulate", fake)
    out = tmp_path / "out"
    result = invoke(
        "compare-laws",
        "paper-case1",
        "--pmpc",
        "pid-antiwindup",
        "--pmpc",
        "nested-saturation,pid-antiwindup",
        "--saturation",
        "linear-zone",
        "--nominal-mass",
        "1.6",
        "--t-final",
        "0.5",
        "--out-dir",
        out,
    )
    assert result.exit_code == 0, result.output
    assert seen == [
        (vtolpc.SaturatedPID, vtolpc.LinearZoneSaturation, 1.6, 2.0, 0.5, 0.01),
        (vtolpc.NestedSaturation, vtolpc.LinearZoneSaturation, 1.6, 2.0, 0.5, 0.01),
    ]
    rows = read_csv(out / "laws.csv")
    assert [r["law"] for r in rows] == ["pid-antiwindup", "nested-saturation"]
    assert all(r["saturation"] == "linear-zone" and float(r["mass_ratio"]) == 2.0 / 1.6 for r in rows)
    assert all(float(r["nominal_mass_kg"]) == 1.6 and float(r["plant_mass_kg"]) == 2.0 for r in rows)


# ----------------------------------------------------------------------------- end to end
class _Runs:
    """``vtolpc simulate mass-mismatch --pmpc LAW`` runs (1 s, dt = 10 ms), each made once."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.results = {}

    def __call__(self, law: str):
        if law not in self.results:
            out = self.folder / f"{law}.npz"
            result = invoke("simulate", "mass-mismatch", "--pmpc", law, *SHORT, "--out", out)
            self.results[law] = (result, out)
        return self.results[law]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return _Runs(tmp_path_factory.mktemp("law-runs"))


@pytest.mark.parametrize("law", fast_subset(LAWS, LAWS[:2]))
def test_simulate_each_law_end_to_end(law, runs):
    result, out = runs(law)
    assert result.exit_code == 0, result.output
    traj = Trajectory.load(out)
    assert len(traj) == 101 and np.all(np.isfinite(traj.x))
    assert traj.z.feedback["pmpc"].shape == (101, build_pmpc(law).integral_dim)
    p = traj.meta["parameters"]
    assert (p["pmpc"], p["saturation"], p["mass"], p["nominal_mass"]) == (law, "tanh", 2.0, 1.8)
    assert traj.meta["plant"]["mass"] == 2.0  # recorded by the simulator: the plant is the true vehicle
    assert traj.meta["controller"]["nominal_vehicle"]["mass"] == 1.8
    assert traj.meta["controller"]["pmpc"]["type"] == f"vtolpc.{PMPC_LAWS[law].__name__}"
    m = position_law_metrics(traj)
    assert f"{m['final_error']:.3e} m" in result.stdout and f"{m['peak_tilt_deg']:.4g} deg" in result.stdout


def test_compare_laws_equals_independent_simulate_runs(runs, tmp_path):
    """Acceptance check: compare-laws' numbers equal position_law_metrics of the
    trajectories that separate `vtolpc simulate --pmpc ...` runs wrote (loaded back from .npz),
    and its hover columns equal each law's hover analysis."""
    tolerance = 1.0  # errors are still ~1 m after 1 s: this band gives both settled and unsettled laws
    out = tmp_path / "laws"
    result = invoke("compare-laws", "mass-mismatch", *SHORT, "--tolerance", tolerance, "--out-dir", out)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    rows = read_csv(out / "laws.csv")
    assert [r["law"] for r in rows] == LAWS  # one row per law, in order
    sc = vtolpc.get_scenario("mass-mismatch")
    settled = []
    for row in rows:
        law = row["law"]
        sim, npz = runs(law)
        assert sim.exit_code == 0, sim.output
        expected = position_law_metrics(Trajectory.load(npz), tolerance=tolerance)
        got = {
            "final_error": cell(row["final_error_m"]),
            "settle_time": cell(row["settle_time_s"]),
            "peak_thrust": cell(row["peak_thrust_N"]),
            "peak_tilt_deg": cell(row["peak_tilt_deg"]),
            "final_attitude_error_deg": cell(row["final_attitude_error_deg"]),
        }
        assert got == expected, law  # exactly equal: same computation, written at full precision
        settled.append(expected["settle_time"] is not None)
        eq = build_pmpc(law).hover_equilibrium(2.0 / 1.8, sc.nominal)
        assert cell(row["predicted_offset_m"]) == eq.offset_norm and cell(row["holds_hover"]) is eq.exists
        assert row["status"] == "ok" and cell(row["tolerance_m"]) == tolerance
        assert any(
            line.lstrip("│ ").startswith(law) and f"{expected['final_error']:.3e}" in line
            for line in result.stdout.splitlines()
        ), result.stdout
    assert any(settled) and not all(settled)  # both branches of the settling column are exercised
    md = (out / "laws.md").read_text()
    assert md.count("\n| ") == 1 + len(LAWS) and "never" in md and "within 100 cm" not in md
    assert (out / "position_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [line for line in result.stdout.splitlines() if line.startswith("wrote ")] == [
        f"wrote {out / f}" for f in ("laws.csv", "laws.md", "position_error.png")
    ]

"""Tests of the command-line interface (``vtolpc``), its benchmark and the compilation cache.

Fast tests replace the simulator where only the CLI's wiring is under test; the ones that
simulate use short runs (``--t-final 1``: one compilation shared by all of them). Tests marked
``slow`` run the benchmark, the figure and the persistent cache end to end.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import vtolpc
import vtolpc.cache as _cache
from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from vtolpc import SimulationDiverged, State
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.analysis.metrics import settling_time
from vtolpc.describe import describe_module


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if the CLI starts a simulation (bad input must be caught before)."""

    import vtolpc.scenarios.library as library

    def forbidden(*args, **kwargs):
        raise AssertionError("the CLI simulated despite bad input")

    monkeypatch.setattr(vtolpc, "simulate", forbidden)
    monkeypatch.setattr(library, "simulate", forbidden)  # what Scenario.simulate calls


# ----------------------------------------------------------------------------- help
COMMANDS = [
    "simulate",
    "compare-laws",
    "figure3",
    "scenarios",
    "bench",
    "compare",
    "controllers",
    "references",
    "verify",
    "animate",
    "cache",
    "tune",
]


@pytest.mark.parametrize("command", [[], *([c] for c in COMMANDS)])
def test_help(command):
    result = invoke(*command, "--help")
    assert result.exit_code == 0, result.output
    assert "Usage" in result.stdout
    for word in ("issue", "SPEC", "GitHub"):  # help speaks of the tool, not of how its work was tracked
        assert word not in result.stdout, word


@pytest.mark.parametrize("command", [[], ["verify"], ["simulate"], ["tune"]])
def test_help_imports_no_numerical_module(command):
    """Building the command line (and its help) imports neither JAX, Equinox, Matplotlib nor NumPy."""
    code = (
        "import sys\n"
        f"sys.argv = ['vtolpc', *{command!r}, '--help']\n"
        "from vtolpc.cli.main import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('jax', 'equinox', 'matplotlib', 'numpy') if m in sys.modules), file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Usage" in proc.stdout
    assert proc.stderr.strip().splitlines()[-1] == "[]", proc.stderr


def test_simulate_help_documents_exit_codes():
    result = invoke("simulate", "--help")
    text = " ".join(result.stdout.split())
    assert "--t-final" in text and "--control-rate" in text and "--plot" in text
    assert "Exits 2 on bad input" in text and "1 if the simulation diverges" in text


# ----------------------------------------------------------------------------- scenarios
def test_scenarios_lists_each_on_one_line():
    result = invoke("scenarios")
    assert result.exit_code == 0, result.output
    for name in vtolpc.scenario_names():
        desc = vtolpc.get_scenario(name).description
        assert any(name in line and desc in line for line in result.stdout.splitlines()), result.stdout
    assert "paper-case1" in result.stdout and "paper-case2" in result.stdout


@pytest.mark.parametrize("command", ["scenarios", "controllers"])
def test_listings_plain_in_a_pipe_and_json(command):
    """Not on a terminal: a title line and one plain line per entry (no box drawing); --json: name, kind, description."""
    names = vtolpc.scenario_names() if command == "scenarios" else list(vtolpc.CONTROLLERS)
    result = invoke(command)
    assert result.exit_code == 0, result.output
    assert not set(result.stdout) & set("│┃─━┌┏╭╰└┗"), result.stdout
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"vtolpc {command} (name, kind, ")
    assert [line.split()[0] for line in lines[1:]] == names
    listed = invoke(command, "--json")
    assert listed.exit_code == 0, listed.output
    rows = json.loads(listed.stdout)
    assert [r["name"] for r in rows] == names
    assert all({"name", "kind", "description"} <= set(r) and r["description"] for r in rows)
    if command == "scenarios":
        assert {r["name"]: r["kind"] for r in rows}["paper-case1-disturbed"] == "perturbed"
        assert {r["name"]: r["kind"] for r in rows}["paper-case1"] == "nominal"
        assert all(r["t_final"] == vtolpc.get_scenario(r["name"]).t_final for r in rows)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "args, words",
    [
        (["nope"], ["unknown scenario 'nope'", "paper-case1", "paper-case2"]),
        (["paper-case1", "--dt", "0"], ["--dt", "> 0"]),
        (["paper-case1", "--dt", "-0.001"], ["--dt", "> 0"]),
        (["paper-case1", "--t-final", "0"], ["--t-final", "> 0"]),
        (["paper-case1", "--t-final", "-5"], ["--t-final", "> 0"]),
        (["paper-case1", "--t-final", "nan"], ["--t-final"]),
        (["paper-case1", "--t-final", "1", "--dt", "0.3"], ["--t-final", "whole number of steps"]),
        (["paper-case1", "--control", "digital", "--control-rate", "300"], ["--dt", "control period"]),
        (["paper-case1", "--control", "digital", "--control-rate", "0"], ["--control-rate"]),
        (["paper-case1", "--control", "digital", "--control-rate", "500", "--t-final", "1.001"], ["control periods"]),
        (["paper-case1", "--control-rate", "100"], ["--control-rate", "control='digital' only"]),
        (["paper-case1", "--control", "foo"], ["--control", "'foo'"]),
        (["paper-case1", "--control", "digital"], ["--control-rate"]),
        (["paper-case1", "--out", "run.txt"], ["--out", "'.txt'", ".npz or .csv"]),
        (["paper-case1", "--out", "run"], ["--out", "unknown file type"]),
        (["paper-case1", "--out", "no/such/dir/run.npz"], ["--out", "does not exist"]),
        (["paper-case1", "--plot", "fig.xyz"], ["--plot", "'.xyz'"]),
        (["paper-case1", "--plot", "no/such/dir/fig.png"], ["--plot", "does not exist"]),
        (
            ["paper-case1", "--plot", "fig.eps"],
            ["--plot", "'.eps'", ".png, .pdf, .svg"],
        ),  # what the plot writers accept
    ],
)
def test_simulate_bad_input(args, words, no_simulation, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(invoke("simulate", *args), 2, *words)


def test_simulate_out_is_a_directory(no_simulation, tmp_path):
    d = tmp_path / "dir.npz"
    d.mkdir()
    assert_one_line_error(invoke("simulate", "paper-case1", "--out", d), 2, "is a directory")


@pytest.mark.parametrize(
    "where, words",
    [("file.txt/run.npz", ["is not a directory"]), ("file.txt/sub/run.npz", ["does not exist"])],
)
def test_simulate_out_unwritable_location(no_simulation, tmp_path, where, words):
    """A path under a regular file can be created by no user, root included: refused before simulating."""
    (tmp_path / "file.txt").write_text("")
    assert_one_line_error(invoke("simulate", "paper-case1", "--out", tmp_path / where), 2, "--out", *words)


def test_typer_usage_errors_exit_2(no_simulation):
    assert invoke("simulate", "paper-case1", "--dt", "abc").exit_code == 2
    assert invoke("simulate").exit_code == 2
    assert invoke("bench", "--repeats", "0").exit_code == 2


def test_bad_input_in_a_real_process(tmp_path):
    """The installed entry point: exit status 2 and exactly one line on stderr, no traceback."""
    env = {**os.environ, _cache.ENV_VAR: str(tmp_path / "cache")}
    for args, word in ((["simulate", "nope"], "known scenarios"), (["simulate", "paper-case1", "--dt", "-1"], "--dt")):
        proc = subprocess.run(
            [sys.executable, "-c", "from vtolpc.cli.main import main; main()", *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vtolpc: error:") and word in lines[0], proc.stderr
        assert proc.stdout == ""


def test_simulate_diverged_exits_1(monkeypatch):
    import vtolpc.scenarios.library as library

    def diverging(controller, initial, timing=None, perturbations=None, **kwargs):
        raise SimulationDiverged(
            "simulation diverged at t = 3.5 s (the divergence bounds); last good state at t = 3 s: x = [1, 2, 3]",
            time=3.5,
            state=State(*initial),
        )

    monkeypatch.setattr(library, "simulate", diverging)  # what Scenario.simulate calls
    result = invoke("simulate", "paper-case1", "--t-final", "5")
    assert_one_line_error(result, 1, "diverged", "t = 3.5 s", "x = [1, 2, 3]")


@pytest.mark.slow
def test_simulate_really_diverges_with_a_huge_step():
    # at dt = 0.5 s the run leaves the divergence bounds at t = 6 s (it is still inside them at 5 s)
    result = invoke("simulate", "paper-case1", "--dt", "0.5", "--t-final", "10")
    assert_one_line_error(result, 1, "diverged at t =", "last good state", "x = [")


# ----------------------------------------------------------------------------- simulate
REQUIRED = {
    "t": (1001,),
    "x": (1001, 3),
    "v": (1001, 3),
    "R": (1001, 3, 3),
    "omega": (1001, 3),
    "thrust": (1001,),
    "torque": (1001, 3),
}


def test_simulate_writes_npz_with_meta(tmp_path):
    out = tmp_path / "run.npz"
    result = invoke("simulate", "paper-case1", "--t-final", "1", "--out", out)
    assert result.exit_code == 0, result.output
    for text in ("final |x - x*|", "final attitude error", "within 1 cm", "peak thrust", "wall time", str(out)):
        assert text in result.stdout, text
    with np.load(out, allow_pickle=False) as data:
        for key, shape in REQUIRED.items():
            assert data[key].shape == shape, key
        assert np.all(np.isfinite(data["x"]))
        assert data["t"][-1] == pytest.approx(1.0)
        meta = json.loads(str(data["meta"]))
    assert meta["vtolpc_version"] == vtolpc.__version__
    flown = vtolpc.get_scenario("paper-case1")  # the scenario as flown: its timing is the run's
    flown = flown.replace(timing=flown.timing.replace(t_final=1.0))
    assert meta["scenario"] == flown.to_dict()
    assert meta["scenario"]["timing"]["t_final"] == 1.0 and meta["scenario"]["timing"]["dt"] == 0.001
    assert meta["parameters"] == {
        "scenario": "paper-case1",
        "t_final": 1.0,
        "dt": 0.001,
        "control": "continuous",
        "control_rate": None,
        "n_steps": 1000,
        "pmpc": "nested-saturation",
        "saturation": "tanh",
        "mass": 2.0,
        "nominal_mass": 2.0,
        "seed": 0,
        "delay": False,
        "controller": None,  # no --controller: the scenario's composition
    }
    assert meta["hover_analysis"]["holds_hover"] is True and meta["hover_analysis"]["predicted_offset"] == 0.0
    ctl = meta["controller"]
    assert ctl["type"] == "vtolpc.PositionController"
    assert ctl["goal"]["type"] == "vtolpc.HoldSetPoint"
    assert ctl["pmpc"]["type"] == "vtolpc.NestedSaturation"
    assert ctl["pmpc"]["K1"] == [2.0, 2.0, 2.0] and ctl["pmpc"]["lam"] == 0.4
    assert ctl["attitude"]["type"] == "vtolpc.ChaturvediAttitude" and ctl["attitude"]["form"] == "gradient"
    assert ctl["attitude"]["K_R"][0][0] == 200.0
    assert ctl["extraction"]["type"] == "vtolpc.FixedHeadingExtraction"
    assert "nominal_vehicle" in ctl and "target" in ctl
    # the trajectory reads back
    traj = vtolpc.Trajectory.load(out)
    assert len(traj) == 1001


def test_simulate_writes_csv(tmp_path):
    out = tmp_path / "run.csv"
    result = invoke("simulate", "paper-case1", "--t-final", "1", "--out", out)
    assert result.exit_code == 0, result.output
    with open(out) as fh:
        meta_line = fh.readline()
        header = fh.readline().strip().split(",")
    assert meta_line.startswith("# meta: ")
    meta = json.loads(meta_line[len("# meta: ") :])
    assert meta["parameters"]["t_final"] == 1.0
    assert header[:4] == ["t", "x", "y", "z"] and "thrust" in header
    data = np.loadtxt(out, delimiter=",", skiprows=2, ndmin=2)
    assert data.shape == (1001, len(header))
    assert data[0, header.index("x")] == pytest.approx(1.0)
    assert np.all(np.isfinite(data))


@pytest.mark.parametrize("name", ["synergistic-ac", "hysteretic-ac"])
def test_simulate_a_registered_hybrid_law_saves_its_state_by_name(tmp_path, name):
    """``simulate SCENARIO --controller NAME``: a hybrid law flies a tracking goal with its logic,
    and the saved run (.npz and .csv) holds the logic, the jump count and the reference's clock
    by name, equal to the library's run of the same controller (the jump counter moving under
    noise is ``test_goals``'s)."""
    npz, csv = tmp_path / "run.npz", tmp_path / "run.csv"
    for out in (npz, csv):
        args = ("simulate", "circle-upside-down", "--t-final", "1", "--controller", name, "--out", out)
        result = invoke(*args)
        assert result.exit_code == 0, result.output
        for row in (name, "goal state clock", "hybrid logic"):
            assert row in result.stdout, row
    sc = vtolpc.get_scenario("circle-upside-down")
    ref = sc.replace(timing=sc.timing.replace(t_final=1.0)).simulate(controller=build_comparison_controller(name, sc))
    with np.load(npz, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        saved = {k: data[f"z.{k}"] for k in ("logic", "jumps", "clock")}
        t = data["t"]
    assert meta["parameters"]["controller"] == name
    assert meta["controller_state"]["goal"] == {"clock": []} and meta["controller_state"]["jumps"] == []
    np.testing.assert_array_equal(saved["logic"], ref.z.logic)
    np.testing.assert_array_equal(saved["jumps"], ref.jumps)
    np.testing.assert_array_equal(saved["clock"], ref.z.goal["clock"])
    np.testing.assert_allclose(saved["clock"], t, rtol=0, atol=1e-12)  # continuous control: the clock is t
    with open(csv) as fh:
        fh.readline()
        header = fh.readline().strip().split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=2, ndmin=2)
    logic_columns = [c for c in header if c.startswith("z.logic")]
    assert len(logic_columns) == saved["logic"].shape[1]
    np.testing.assert_array_equal(table[:, [header.index(c) for c in logic_columns]], saved["logic"])
    for column in ("clock", "jumps"):
        np.testing.assert_array_equal(table[:, header.index(f"z.{column}")], saved[column])
    np.testing.assert_array_equal(vtolpc.Trajectory.load(npz).jumps, saved["jumps"])


def test_simulate_plot(tmp_path):
    pytest.importorskip("vtolpc.plots.trajectory")
    png = tmp_path / "run.png"
    result = invoke("simulate", "paper-case1", "--t-final", "1", "--plot", png)
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_simulate_digital(tmp_path):
    out = tmp_path / "digital.npz"
    result = invoke(
        "simulate", "paper-case1", "--t-final", "1", "--control", "digital", "--control-rate", "500", "--out", out
    )
    assert result.exit_code == 0, result.output
    assert "digital, 500 Hz" in result.stdout
    with np.load(out) as data:
        meta = json.loads(str(data["meta"]))
        assert data["thrust"].shape == (1001,)
        # zero-order hold: the input changes at most every 2 steps
        assert np.all(data["thrust"][0:-1:2] == data["thrust"][1::2])
    assert meta["parameters"]["control"] == "digital" and meta["parameters"]["control_rate"] == 500.0


# ----------------------------------------------------------------------------- figure3
def test_figure3_wiring(monkeypatch, tmp_path):
    """figure3 simulates the paper's three columns (case 1, case 1 disturbed from --seed, case 2;
    continuous, dt = 1 ms, their t_final) and plots them."""
    plots = pytest.importorskip("vtolpc.plots.trajectory")
    import importlib

    library_module = importlib.import_module("vtolpc.scenarios.library")  # figure3_trajectories calls its simulate

    calls, written = [], {}

    def fake_simulate(controller, initial, timing, perturbations, **kwargs):
        calls.append(dict(kwargs, timing=timing, perturbations=perturbations))
        return f"traj-{len(calls)}"

    def fake_write(trajectories, out_dir, formats=("png",)):
        written.update(trajectories=dict(trajectories), out_dir=Path(out_dir), formats=tuple(formats))
        return [Path(out_dir) / f"figure3.{f}" for f in formats]

    monkeypatch.setattr(library_module, "simulate", fake_simulate)
    monkeypatch.setattr(plots, "write_figure3", fake_write)
    out_dir = tmp_path / "figs" / "sub"
    result = invoke("figure3", "--out-dir", out_dir, "--format", "png", "--format", "pdf,svg", "--seed", "7")
    assert result.exit_code == 0, result.output
    assert [(c["timing"].t_final, c["timing"].dt) for c in calls] == [(30.0, 1e-3), (30.0, 1e-3), (45.0, 1e-3)]
    assert all(c["timing"].control == "continuous" for c in calls)
    assert calls[0]["perturbations"].disturbance is None and calls[1]["perturbations"].disturbance is not None
    assert calls[1]["seed"] == 7
    assert list(written["trajectories"]) == ["Case 1 (upright)", "Case 1 (disturbed)", "Case 2 (upside-down)"]
    assert written["formats"] == ("png", "pdf", "svg") and written["out_dir"] == out_dir
    assert out_dir.is_dir()
    assert result.stdout.split() == [str(out_dir / f"figure3.{f}") for f in ("png", "pdf", "svg")]


def test_figure3_bad_format(no_simulation, tmp_path):
    assert_one_line_error(invoke("figure3", "--out-dir", tmp_path, "--format", "gif"), 2, "--format", "'gif'")


def test_figure3_out_dir_is_a_file(no_simulation, tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    assert_one_line_error(invoke("figure3", "--out-dir", f), 2, "--out-dir", "not a directory")


@pytest.mark.slow
def test_figure3_end_to_end(tmp_path):
    pytest.importorskip("vtolpc.plots.trajectory")
    result = invoke("figure3", "--out-dir", tmp_path, "--format", "png")
    assert result.exit_code == 0, result.output
    paths = [Path(p) for p in result.stdout.split()]
    assert paths and all(p.is_file() and p.suffix == ".png" for p in paths)


# ----------------------------------------------------------------------------- bench
BENCH_KEYS = (
    "compile_s",
    "continuous_steps_per_s",
    "digital_steps_per_s",
    "controller_call_us",
    "baseline",
    "machine",
    "targets",
)


def test_bench_prints_only_json(monkeypatch):
    import vtolpc.bench.run as bench

    seen = {}

    def fake(repeats, *, t_final, baseline, controller_calls, batch_sizes, progress):
        seen.update(repeats=repeats, t_final=t_final, batch_sizes=batch_sizes)
        progress("working")
        return {"compile_s": 1.0, "baseline": {"skipped": True}}

    monkeypatch.setattr(bench, "run_benchmark", fake)
    result = invoke("bench", "--repeats", "3")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == {"compile_s": 1.0, "baseline": {"skipped": True}}
    assert "working" in result.stderr
    # the default workload is the 30 s run, and the batched simulator for the reported batch sizes
    assert seen == {"repeats": 3, "t_final": 30.0, "batch_sizes": (1, 100, 1000, 10000)}


@pytest.mark.slow
def test_bench_schema_short_workload():
    result = invoke(
        "bench",
        "--repeats",
        "1",
        "--t-final",
        "0.2",
        "--controller-calls",
        "50",
        "--batch-size",
        "1",
        "--batch-size",
        "8",
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)  # stdout holds exactly one JSON object
    for key in BENCH_KEYS:
        assert key in data, key
    assert data["workload"]["n_steps"] == 200 and data["workload"]["default"] is False
    for key in ("compile_s", "continuous_steps_per_s", "digital_steps_per_s", "controller_call_us"):
        assert isinstance(data[key], float) and data[key] > 0
    for key in ("platform", "cpu_count", "jax_version", "device"):
        assert key in data["machine"]
    base = data["baseline"]
    if base.get("skipped"):
        assert "note" in base
    else:
        assert base["scipy_dop853_s"] > 0 and base["speedup_vs_scipy"] > 0
        assert base["final_x_difference_m"] < 1e-6  # RK4 at 1 ms and DOP853 agree
    assert set(data["targets"]) == {
        "continuous_steps_per_s",
        "digital_steps_per_s",
        "compile_s",
        "controller_call_us",
        "export_call_ns",
        "batch_vehicle_steps_per_s_at_1000",
        "batch_float32_vehicle_steps_per_s_at_1000",
        "batch_hybrid_ratio_at_1000",
        "batch_observer_fraction_of_unperturbed",
    }
    assert data["export_call_ns"] is None or data["export_call_ns"] > 0  # one C call, timed in C
    for key in ("batch", "batch_float32", "batch_xla"):
        assert [b["n"] for b in data[key]] == [1, 8] and all(b["vehicle_steps_per_s"] > 0 for b in data[key])
        assert all(b["engine"] in ("native", "xla") for b in data[key])
    assert {b["engine"] for b in data["batch_xla"]} == {"xla"}  # the baseline is XLA's scan, whatever the machine
    for control in ("continuous", "digital"):  # simulate on the default engine against engine="xla", same run
        assert data[f"{control}_engine"] in ("native", "xla") and data[f"{control}_xla_steps_per_s"] > 0
        assert data[f"{control}_speedup_vs_xla"] == pytest.approx(
            data[f"{control}_steps_per_s"] / data[f"{control}_xla_steps_per_s"]
        )

    def paired(row, baseline):  # the median over the rounds of the ratio within each round
        return {
            str(a["n"]): statistics.median(tb / ta for ta, tb in zip(a["times"], b["times"]))
            for a, b in zip(data[row], data[baseline], strict=True)
        }

    rounds = data["batch_rounds"]
    assert rounds == 3 and all(len(b["times"]) == rounds for b in data["batch"])  # max(3, --repeats)
    assert data["batch_float32_speedup"] == pytest.approx(paired("batch_float32", "batch"))
    assert {n: 1 / r for n, r in data["batch_speedup_vs_xla"].items()} == pytest.approx(paired("batch_xla", "batch"))
    for key in ("batch_perturbed", "batch_perturbed_float32"):  # perturbed rows: the same pair, each precision
        assert {b["engine"] for b in data[f"{key}_xla"]} == {"xla"}
        assert all(b["engine"] in ("native", "xla") for b in data[key])
        assert data[f"{key}_speedup_vs_xla"] == pytest.approx(paired(key, f"{key}_xla"))
    assert data["batch_observer_vs_unperturbed"] == pytest.approx(paired("batch_observer", "batch"))
    assert data["batch_observer_fraction_of_unperturbed"] == data["batch_observer_vs_unperturbed"]["8"]
    assert data["batch_tracking_vs_setpoint"] == pytest.approx(paired("batch_tracking", "batch"))
    for row in ("batch_hybrid", "batch_hybrid_quaternion"):
        assert data[f"{row}_ratio"] == pytest.approx(paired(row, "batch"))
    isa = data["batch_isa"]
    if "ratio_vs_avx2" in isa:  # an AVX-512 machine: its own width against AVX2, in the same rounds
        for key in ("batch", "batch_float32"):
            own, avx2 = isa["own"][key], isa["avx2"][key]
            assert isa["ratio_vs_avx2"][key] == pytest.approx(
                {
                    str(a["n"]): statistics.median(tb / ta for ta, tb in zip(a["times"], b["times"]))
                    for a, b in zip(own, avx2)
                }
            )
    else:
        assert isa["note"].startswith("the kernels are")


# ----------------------------------------------------------------------------- cache
def test_cache_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(_cache.ENV_VAR, str(tmp_path / "override"))
    assert _cache.cache_dir() == tmp_path / "override"
    monkeypatch.delenv(_cache.ENV_VAR)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cache.cache_dir() == tmp_path / "xdg" / "vtolpc" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert _cache.cache_dir() == Path.home() / ".cache" / "vtolpc" / "jax"
    monkeypatch.setenv(_cache.ENV_VAR, "off")
    assert _cache.cache_dir() is None
    assert _cache.enable_compilation_cache() is None


def test_jax_cache_can_be_left_off_alone(tmp_path, monkeypatch):
    """``VTOLPC_JAX_CACHE=off`` keeps JAX's cache off and the kernel cache where it was."""
    monkeypatch.setenv(_cache.ENV_VAR, str(tmp_path / "c"))
    monkeypatch.setenv(_cache.JAX_ENV_VAR, "off")
    before = jax.config.jax_compilation_cache_dir
    assert _cache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == before  # JAX's settings untouched
    assert _cache.native_cache_dir() == tmp_path / "c" / "native"
    monkeypatch.setenv(_cache.JAX_ENV_VAR, "on")
    assert _cache.enable_compilation_cache() == (tmp_path / "c").resolve()


def test_enable_compilation_cache_settings(tmp_path):
    path = _cache.enable_compilation_cache(tmp_path / "c")
    assert path == (tmp_path / "c").resolve() and path.is_dir()
    assert jax.config.jax_compilation_cache_dir == str(path)
    assert jax.config.jax_enable_compilation_cache is True
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0
    assert jax.config.jax_persistent_cache_min_entry_size_bytes <= 0
    with _cache.compilation_cache_disabled():
        assert jax.config.jax_enable_compilation_cache is False
    assert jax.config.jax_enable_compilation_cache is True


def test_enable_compilation_cache_unusable_dir(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    assert _cache.enable_compilation_cache(f / "sub") is None  # never an error


@pytest.mark.slow
def test_second_run_uses_the_persistent_cache(tmp_path):
    """The second identical run compiles nothing: it writes no cache entry and rebuilds no kernel
    (every entry keeps its modification time), so it was served from the cache."""
    cache = tmp_path / "cache"
    env = {**os.environ, _cache.ENV_VAR: str(cache)}
    env.pop(_cache.JAX_ENV_VAR, None)  # the suite keeps JAX's cache off; this test is about it
    cmd = [
        sys.executable,
        "-c",
        "from vtolpc.cli.main import main; main()",
        "simulate",
        "paper-case1",
        "--t-final",
        "0.5",
    ]
    entries = []
    for _ in range(2):
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr
        # the native engine's kernel (or, without a compiler, XLA's compiled scan) is cached
        assert list((cache / "native").glob("loop-*.so")) or list(cache.glob("jit__run-*")), "no cache entry"
        entries.append({p: _unchanged_signature(p) for p in cache.rglob("*") if p.is_file()})
    assert entries[1] == entries[0]


def _unchanged_signature(path):
    """What a rebuild or a new entry would change: a kernel's or a warm-start entry's inode (a build
    renames a new file into place; a load only touches it, for the cache's least-recently-used
    order), and every other entry's modification time. JAX's ``*-atime`` files record use, not
    content, and are left out."""
    if path.name.endswith("-atime"):
        return None
    st = path.stat()
    return st.st_ino if path.suffix == ".so" or path.parent.name == "warm" else st.st_mtime_ns


# ----------------------------------------------------------------------------- helpers
def test_settle_time():
    t = np.arange(6.0)
    assert settling_time(t, [1, 1, 0, 1, 0, 0], 0.5) == 4.0
    assert settling_time(t, [0] * 6, 0.5) == 0.0
    assert settling_time(t, [0, 0, 0, 0, 0, 1], 0.5) is None


@pytest.mark.parametrize(
    "refuse, expected",
    [
        (
            lambda: vtolpc.Timing(1.0, 1e-3, "digital"),
            "--control-rate: control='digital' needs control_rate (Hz), e.g. 1000.",
        ),
        (
            lambda: vtolpc.Timing(1.0, 1e-3, "x"),
            "--control: control must be 'continuous' or 'digital', got 'x'.",
        ),
        (
            lambda: vtolpc.Timing(1.0, 0.3),
            "--t-final: t_final = 1 s must be a whole number of steps dt = 0.3 s.",
        ),
        (
            lambda: vtolpc.Timing(1.0, 1e-3, "continuous", 100.0),
            "--control-rate: control_rate applies to control='digital' only.",
        ),
        (
            lambda: vtolpc.Perturbations(delay=True).check(vtolpc.Timing(1.0, 1e-3)),
            "--delay: delay (one-sample measurement delay) applies to control='digital' only.",
        ),
    ],
)
def test_spec_error_puts_the_option_before_the_library_message(refuse, expected):
    """A value the library refuses is reported as ``OPTION: <the library's own words>`` (exit 2)."""
    from vtolpc.cli.errors import EXIT_BAD_INPUT, CLIError, spec_error

    with pytest.raises(vtolpc.SpecError) as info:
        refuse()
    err = spec_error(info.value)
    assert isinstance(err, CLIError) and err.code == EXIT_BAD_INPUT
    assert str(err) == expected


def test_spec_error_without_an_option_keeps_the_message():
    """A field no option sets (or a plain ValueError) keeps the library's message alone; a command
    may name its own options."""
    from vtolpc.cli.errors import spec_error

    assert str(spec_error(vtolpc.SpecError("bounds must be finite.", "bounds"))) == "bounds must be finite."
    assert str(spec_error(ValueError("no field here."))) == "no field here."
    assert str(spec_error(vtolpc.SpecError("dt is bad.", "dt"), {"dt": "--step"})) == "--step: dt is bad."
    assert str(spec_error(vtolpc.SpecError("dt is bad.", "dt"), {})) == "dt is bad."


def test_describe_is_json():
    ctl = vtolpc.get_scenario("paper-case2").build_controller()
    d = describe_module(ctl)
    json.dumps(d)
    assert d["type"] == "vtolpc.PositionController"
    assert d["pmpc"]["saturation"]["bound"] == [5.0, 5.0, 5.0]


# ----------------------------------------------------------------------------- scenario files and seeds
def test_show_prints_a_file_that_loads_back(tmp_path):
    from vtolpc.scenarios.toml_file import load_scenario_file

    result = invoke("scenarios", "--show", "paper-case1-disturbed")
    assert result.exit_code == 0, result.output
    path = tmp_path / "d.toml"
    path.write_text(result.stdout)
    sc = load_scenario_file(path)
    assert sc.to_dict() == vtolpc.get_scenario("paper-case1-disturbed").to_dict()
    assert sc.timing.t_final == 30.0


def test_show_unknown_scenario(no_simulation):
    assert_one_line_error(invoke("scenarios", "--show", "nope"), 2, "nope", "paper-case1")


def test_config_with_a_bad_field_is_rejected(no_simulation, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(invoke("scenarios", "--show", "paper-case1").stdout.replace("mass = 2.0", "mass = -2.0"))
    assert_one_line_error(invoke("simulate", "--config", path), 2, "vehicle.mass")
    path.write_text('[scenario]\nname = "x"\ncolour = "red"\n')
    assert_one_line_error(invoke("simulate", path), 2, "colour")


def test_scenario_and_config_together_is_an_error(no_simulation, tmp_path):
    assert_one_line_error(invoke("simulate", "paper-case1", "--config", tmp_path / "x.toml"), 2, "exactly one")
    assert_one_line_error(invoke("simulate"), 2, "exactly one")


def test_delay_needs_digital_control(no_simulation):
    assert_one_line_error(invoke("simulate", "paper-case1-disturbed", "--delay"), 2, "--delay", "digital")


def test_same_seed_same_run_other_seed_other_run(tmp_path):
    runs = {}
    for tag, seed in (("a", 3), ("b", 3), ("c", 4)):
        out = tmp_path / f"{tag}.npz"
        result = invoke("simulate", "paper-case1-disturbed", "--t-final", "0.5", "--seed", seed, "--out", out)
        assert result.exit_code == 0, result.output
        runs[tag] = vtolpc.Trajectory.load(out)
        assert runs[tag].meta["parameters"]["seed"] == seed
    assert np.array_equal(runs["a"].x, runs["b"].x) and np.array_equal(runs["a"].R, runs["b"].R)
    assert not np.array_equal(runs["a"].x, runs["c"].x)


def test_the_command_quiets_xla_log_unless_told(monkeypatch):
    """``vtolpc`` sets ``TF_CPP_MIN_LOG_LEVEL=3`` for itself (XLA's false ``cpu_aot_loader`` alarm)
    but keeps a value the user set; the library sets nothing."""
    import vtolpc.cli.main as cli_main

    monkeypatch.setattr(jax.config, "update", lambda *a: None)  # the process's JAX settings stay as they are
    monkeypatch.setenv("TF_CPP_MIN_LOG_LEVEL", "")  # records the original state, restored after the test
    monkeypatch.delenv("TF_CPP_MIN_LOG_LEVEL")
    cli_main._configure_jax()
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == "3"
    monkeypatch.setenv("TF_CPP_MIN_LOG_LEVEL", "0")
    cli_main._configure_jax()
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == "0"

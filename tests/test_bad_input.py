"""Bad input to every command: exit status 2 and one ``vtolpc: error:`` line, never a traceback.

Each case names an option (or a scenario file) that is wrong in one way; the error must say which
and how to fix it. A hypothesis fuzz then feeds each command random values of its options (tiny
horizons, so that a valid draw runs in a moment) and asserts only the contract of the CLI: the
exit status is 0, 1 or 2 and no exception escapes (``CliRunner`` turns an escaped exception into
status 1 with ``result.exception`` set, so that is checked too).
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)

FAST_VERIFY = (
    "--samples",
    "2",
    "--chunk",
    "2",
    "--t-final",
    "0.01",
    "--t-hold",
    "0.005",
    "--no-plots",
    "--threads",
    "1",
)


@pytest.fixture
def out(tmp_path):
    return tmp_path / "out"


def _bad_initial(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("x,y,z\n1,2\nnot,a,number\n")
    return f


_HEADER = "x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz\n"
BAD_INITIAL_FILES = pytest.mark.parametrize(
    "rows, words",
    [
        ("nan,0,0,0,0,0,1,0,0,0,0,0,0\n", ["line 2", "column x", "not finite"]),
        ("0,0,0,0,0,0,0,0,0,0,0,0,0\n", ["line 2", "quaternion", "zero"]),
        ("", ["no initial conditions"]),
    ],
    ids=["nan", "zero-quaternion", "header-only"],
)


def _initial_file(tmp_path, rows):
    f = tmp_path / "initial.csv"
    f.write_text(_HEADER + rows)
    return f


# ----------------------------------------------------------------------------- verify
@pytest.mark.parametrize(
    "extra, words",
    [
        (["--chunk", "0"], ["--chunk"]),
        (["--seed", "-1"], ["--seed"]),
        (["--radius", "-1"], ["--radius"]),
        (["--max-speed", "-1"], ["--max-speed"]),
        (["--max-rate", "-1"], ["--max-rate"]),
        (["--eps-x", "0"], ["--eps-x"]),
        (["--dt", "0"], ["--dt"]),
        (["--threads", "0"], ["--threads"]),
        (["--initial", "no-such-file.csv"], ["no-such-file.csv", "cannot read"]),
        (["--samples", "-5"], ["--samples", ">= 1"]),
        (["--chunk", "-3"], ["--chunk", ">= 1"]),
        (["--t-hold", "-1"], ["--t-hold"]),
        (["--eps-deg", "0"], ["--eps-deg"]),
        (["--control-rate", "-1"], ["--control-rate"]),
        (["--radius", "nan"], ["--radius", "finite"]),
        (["--max-rate", "inf"], ["--max-rate", "finite"]),
        (["--dt", "nan"], ["--dt", "finite"]),
    ],
)
def test_verify_bad_option(out, extra, words):
    assert_one_line_error(invoke("verify", "--out", out, *FAST_VERIFY, *extra), 2, *words)


def test_verify_malformed_initial_file(out, tmp_path):
    assert_one_line_error(
        invoke("verify", "--out", out, *FAST_VERIFY, "--initial", _bad_initial(tmp_path)), 2, "bad.csv", "column"
    )


@BAD_INITIAL_FILES
def test_verify_bad_initial_rows(out, tmp_path, rows, words):
    assert_one_line_error(
        invoke("verify", "--out", out, *FAST_VERIFY, "--initial", _initial_file(tmp_path, rows)), 2, *words
    )


@BAD_INITIAL_FILES
def test_simulate_bad_initial_rows(tmp_path, rows, words):
    result = invoke("simulate", "paper-case1", "--t-final", "0.01", "--initial", _initial_file(tmp_path, rows))
    assert_one_line_error(result, 2, "--initial", *words)


# ----------------------------------------------------------------------------- simulate, compare
@pytest.mark.parametrize("extra, words", [(["--mass", "nan"], ["--mass", "finite"]), (["--seed", "-3"], ["--seed"])])
def test_simulate_bad_option(extra, words):
    assert_one_line_error(invoke("simulate", "paper-case1", "--t-final", "0.01", *extra), 2, *words)


@pytest.mark.parametrize(
    "extra, words",
    [(["--t-final", "-1"], ["--t-final"]), (["-s", "nope"], ["unknown scenario 'nope'"])],
)
def test_compare_bad_option(out, extra, words):
    assert_one_line_error(invoke("compare", "--out", out, "--t-final", "0.01", "--no-plots", *extra), 2, *words)


def test_compare_bad_dt_names_the_option(out):
    assert_one_line_error(invoke("compare", "--out", out, "--t-final", "0.01", "--no-plots", "--dt", "nan"), 2, "--dt")


def test_simulate_row_without_initial():
    assert_one_line_error(invoke("simulate", "paper-case1", "--t-final", "0.01", "--row", "0"), 2, "--row", "--initial")


def test_simulate_missing_config(tmp_path):
    assert_one_line_error(invoke("simulate", "--config", tmp_path / "nope.toml", "--t-final", "0.01"), 2, "nope.toml")


def test_compare_control_rate_zero(out):
    args = ("compare", "--out", out, "--t-final", "0.01", "--no-plots", "--control", "digital", "--control-rate", "0")
    assert_one_line_error(invoke(*args), 2, "--control-rate")


# ----------------------------------------------------------------------------- scenario files
_GOOD = """[scenario]
name = "file-case"
t_final = 0.01
[initial]
x = [1.0, 1.0, 1.0]
v = [0.0, 0.0, 0.0]
R = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
w = [0.0, 0.0, 0.0]
[target]
position = [0.0, 0.0, 0.0]
attitude = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
[vehicle]
mass = 2.0
inertia = [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
gravity = 9.81
"""


@pytest.mark.parametrize(
    "text, words",
    [
        ("", ["missing required key 'scenario'"]),
        (_GOOD.replace("mass = 2.0\n", "mass = 2.0\nmass = 3.0\n"), ["not valid TOML", "line 14"]),
        (_GOOD.replace("x = [1.0, 1.0, 1.0]", "x = [1.0, 1.0]"), ["x"]),
        (_GOOD.replace("R = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]", "R = [[1.0, 0.0], [0.0, 1.0, 0.0]"), ["R"]),
        (
            _GOOD.replace(
                "inertia = [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]",
                "inertia = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]",
            ),
            ["inertia", "positive definite"],
        ),
        (
            _GOOD.replace(
                "inertia = [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]", "inertia = [1.0, 0.0, 1.0]"
            ),
            ["inertia"],
        ),
    ],
    ids=["empty", "duplicate-key", "short-vector", "ragged-matrix", "indefinite-inertia", "singular-inertia"],
)
def test_bad_scenario_file(tmp_path, text, words):
    f = tmp_path / "case.toml"
    f.write_text(text)
    assert_one_line_error(invoke("simulate", "--config", f), 2, *words)


def test_good_scenario_file_runs(tmp_path):
    """The file the bad cases are edited from is valid: each case fails for its own edit."""
    f = tmp_path / "case.toml"
    f.write_text(_GOOD)
    result = invoke("simulate", "--config", f, "--t-final", "0.01")
    assert result.exit_code == 0, result.output


# ----------------------------------------------------------------------------- fuzz
_NUMBERS = st.sampled_from(["0", "-1", "1e-9", "nan", "inf", "-inf", "abc", "", "0.001", "2", "1e9", "0.0025"])
_WORDS = st.sampled_from(["", "nope", "digital", "continuous", "float32", "xla", "tanh", "auto", "paper"])


def _options(table):
    """A list of ``--option value`` pairs drawn from ``{option: strategy}`` (each option at most once)."""
    return st.lists(st.sampled_from(sorted(table)), unique=True, max_size=3).flatmap(
        lambda names: st.tuples(*[st.tuples(st.just(n), table[n]) for n in names])
    )


def assert_cli_contract(result):
    assert result.exit_code in (0, 1, 2), (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output, result.output


FUZZ = settings(max_examples=8, deadline=None)


@FUZZ
@given(
    opts=_options(
        {
            "--dt": _NUMBERS,
            "--control": _WORDS,
            "--control-rate": _NUMBERS,
            "--seed": _NUMBERS,
            "--mass": _NUMBERS,
            "--engine": _WORDS,
            "--pmpc": _WORDS,
            "--saturation": _WORDS,
        }
    )
)
def test_fuzz_simulate(tmp_path_factory, opts):
    args = [a for pair in opts for a in pair]
    assert_cli_contract(invoke("simulate", "paper-case1", "--t-final", "0.01", *args))


@FUZZ
@given(
    opts=_options(
        {
            "--dt": _NUMBERS,
            "--control": _WORDS,
            "--control-rate": _NUMBERS,
            "--seed": _NUMBERS,
            "--radius": _NUMBERS,
            "--max-speed": _NUMBERS,
            "--eps-x": _NUMBERS,
            "--eps-deg": _NUMBERS,
            "--precision": _WORDS,
            "--engine": _WORDS,
            "--attitude": _WORDS,
            "--center": _WORDS,
        }
    )
)
def test_fuzz_verify(tmp_path_factory, opts):
    args = [a for pair in opts for a in pair]
    out = tmp_path_factory.mktemp("fuzz-verify")
    assert_cli_contract(invoke("verify", "--out", out, *FAST_VERIFY, *args))


@FUZZ
@given(
    opts=_options(
        {"--dt": _NUMBERS, "--control": _WORDS, "--control-rate": _NUMBERS, "--seed": _NUMBERS, "--controller": _WORDS}
    )
)
def test_fuzz_compare(tmp_path_factory, opts):
    args = [a for pair in opts for a in pair]
    out = tmp_path_factory.mktemp("fuzz-compare")
    assert_cli_contract(invoke("compare", "--out", out, "--t-final", "0.01", "--no-plots", "-c", "paper", *args))


@FUZZ
@given(
    opts=_options(
        {
            "--dt": _NUMBERS,
            "--t-final": st.sampled_from(["0.01", "0", "-1", "nan", "x"]),
            "--tolerance": _NUMBERS,
            "--mass": _NUMBERS,
            "--saturation": _WORDS,
        }
    )
)
def test_fuzz_compare_laws(tmp_path_factory, opts):
    args = [a for pair in opts for a in pair]
    if "--t-final" not in args:
        args += ["--t-final", "0.01"]
    out = tmp_path_factory.mktemp("fuzz-laws")
    assert_cli_contract(invoke("compare-laws", "paper-case1", "--out-dir", out, *args))

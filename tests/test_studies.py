"""Studies from Python give the command's numbers: ``vtolpc verify`` and ``vtolpc tune`` parse their
options into the library's plan (:func:`vtolpc.plan_verify`, :func:`vtolpc.plan_tuning`) and run
it with the library's runner, so the documented examples (``examples/07_verify_python.py``,
``examples/08_tune_python.py``) and the commands their docstrings quote make the same plan, field
by field and bit for bit, and hand it to the same runner with the same arguments. The slow tests
fly both and compare the files they write.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib
import runpy
import sys
from collections.abc import Mapping

import numpy as np
import pytest

import vtolpc
import vtolpc.tuning.study
import vtolpc.verify.run
from _cli_support import cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"

VERIFY_ARGS = ("verify", "paper-case2", "--samples", "16", "--seed", "0", "--t-final", "40", "--t-hold", "5")
TUNE_ARGS = (
    "tune",
    "paper-case2",
    "--steps",
    "4",
    "--batch",
    "4",
    "--t-final",
    "4",
    "--samples",
    "8",
    "--eval-samples",
    "8",
    "--pool-samples",
    "0",
    "--no-baseline",
)


def canonical(value):
    """A comparable image of a plan: dataclasses (equinox modules included) field by field,
    arrays as their dtype and exact values, mappings by key."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return (type(value).__qualname__, fields)
    if isinstance(value, Mapping):
        return {k: canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return (type(value).__qualname__, [canonical(v) for v in value])
    if hasattr(value, "shape") and hasattr(value, "dtype"):
        a = np.asarray(value)
        return (str(a.dtype), a.shape, a.tobytes())
    return value


class Captured(Exception):
    """Raised by a stand-in runner once it has recorded its call."""


def recorder(calls: list, result=None):
    def run(plan, out, **kwargs):
        calls.append((plan, kwargs))
        if result is None:
            raise Captured
        return result

    return run


def example_call(monkeypatch, script: str, runner: str, out: pathlib.Path, result):
    """The (plan, keyword arguments) an example passes to ``vtolpc.<runner>``, not run."""
    calls: list = []
    monkeypatch.setattr(vtolpc, runner, recorder(calls, result))
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setattr(sys, "argv", [script, str(out)])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    (call,) = calls
    return call


def command_call(monkeypatch, module, runner: str, args: tuple):
    """The (plan, keyword arguments) the command passes to the library's runner, not run."""
    calls: list = []
    monkeypatch.setattr(module, runner, recorder(calls))
    invoke(*args)
    (call,) = calls
    return call


@dataclasses.dataclass
class _NoResult:
    converged: int = 0
    samples: int = 0
    fraction_converged: float = 0.0
    ci95: tuple = (0.0, 1.0)
    rows: tuple = ()


def test_the_verify_example_and_command_make_the_same_plan(monkeypatch, tmp_path):
    plan_py, kwargs_py = example_call(monkeypatch, "07_verify_python.py", "run_verify", tmp_path / "py", _NoResult())
    plan_cli, kwargs_cli = command_call(monkeypatch, vtolpc.verify.run, "run_verify", (*VERIFY_ARGS, "--out", tmp_path))
    assert canonical(plan_py) == canonical(plan_cli)
    assert len(plan_py.initial) == 16 and plan_py.config.timing.t_final == 40.0 and plan_py.config.t_hold == 5.0
    # what the command adds changes no number: resuming, overwriting, progress and the backend
    assert kwargs_py == {"overwrite": True}
    assert set(kwargs_cli) <= {"resume", "overwrite", "max_chunks", "progress", "backend"}
    assert kwargs_cli.get("max_chunks") is None and kwargs_cli.get("backend") is None


def test_the_tune_example_and_command_make_the_same_plan(monkeypatch, tmp_path):
    plan_py, kwargs_py = example_call(monkeypatch, "08_tune_python.py", "run_tuning", tmp_path / "py", _NoResult())
    plan_cli, kwargs_cli = command_call(
        monkeypatch, vtolpc.tuning.study, "run_tuning", (*TUNE_ARGS, "--out", tmp_path / "cli")
    )
    assert canonical(plan_py) == canonical(plan_cli)
    assert plan_py.settings.steps == 4 and len(plan_py.train) == 8 and len(plan_py.fresh) == 8
    assert kwargs_py == {} and set(kwargs_cli) == {"progress"}


def _rows(path: pathlib.Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_the_verify_example_gives_the_commands_numbers(monkeypatch, tmp_path):
    """Flown: the example's summary and samples equal the command's, sample by sample."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setattr(sys, "argv", ["07_verify_python.py", str(tmp_path / "py")])
    runpy.run_path(str(EXAMPLES / "07_verify_python.py"), run_name="__main__")
    result = invoke(*VERIFY_ARGS, "--out", tmp_path / "cli")
    assert result.exit_code == 0, result.output
    assert _rows(tmp_path / "py/verify_python/samples.csv") == _rows(tmp_path / "cli/samples.csv")
    py = json.loads((tmp_path / "py/verify_python/summary.json").read_text())
    cli = json.loads((tmp_path / "cli/summary.json").read_text())
    for key in ("samples", "converged", "diverged", "fraction_converged", "ci95", "settle_time_quantiles"):
        assert py[key] == cli[key], key


@pytest.mark.slow
def test_the_tune_example_gives_the_commands_numbers(monkeypatch, tmp_path):
    """Flown: the example's comparison table equals the command's, row by row."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setattr(sys, "argv", ["08_tune_python.py", str(tmp_path / "py")])
    runpy.run_path(str(EXAMPLES / "08_tune_python.py"), run_name="__main__")
    result = invoke(*TUNE_ARGS, "--out", tmp_path / "cli")
    assert result.exit_code == 0, result.output
    assert _rows(tmp_path / "py/tune_python/comparison.csv") == _rows(tmp_path / "cli/comparison.csv")

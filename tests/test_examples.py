"""The scripts in examples/ run as written (each in its own interpreter) and write their files.

The documentation includes these scripts verbatim, so a passing test means the documented code runs.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

import vtolpc

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
SRC = pathlib.Path(__file__).resolve().parents[1] / "src"

# script -> the files it writes, relative to its output directory
OUTPUTS = {
    "01_simulate.py": ["case1.npz", "case1.png"],
    "02_own_module.py": ["own_module.png"],
    "03_compare.py": ["compare/table.md", "compare/table.csv", "compare/setpoint-step.png"],
    "04_verify_small.py": [
        "verify/summary.json",
        "verify/samples.csv",
        "verify/settle_vs_attitude.png",
        "verify/fall_vs_tilt.png",
        "verify/settle_histogram.png",
    ],
    "05_animate.py": ["case2.gif"],
    "06_observers.py": ["observers/accuracy.csv", "observers/compare/table.md", "observers/estimation.png"],
    "07_verify_python.py": ["verify_python/summary.json", "verify_python/samples.csv", "verify_python/manifest.json"],
    "08_tune_python.py": [
        "tune_python/tuned.toml",
        "tune_python/convergence.csv",
        "tune_python/comparison.csv",
        "tune_python/comparison.md",
        "tune_python/tuning.json",
        "tune_python/verify/summary.json",
    ],
}
# 06: 42 runs of 30 s, about a minute; 08: a tuning study and 16 evaluation runs of 45 s, about two minutes
SLOW = {"06_observers.py", "08_tune_python.py"}


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES.glob("[0-9]*.py")) == sorted(OUTPUTS)


@pytest.mark.parametrize(
    "script", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in sorted(OUTPUTS)]
)
def test_example_runs_and_writes_its_files(script, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    env["VTOLPC_EXAMPLES_OUT"] = str(tmp_path)
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script)], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    for name in OUTPUTS[script]:
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, name


def test_output_directory_argument_wins_over_the_environment(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from _output import output_dir

    monkeypatch.setenv("VTOLPC_EXAMPLES_OUT", str(tmp_path / "env"))
    monkeypatch.setattr(sys, "argv", ["example.py"])
    assert output_dir() == tmp_path / "env"
    monkeypatch.setattr(sys, "argv", ["example.py", str(tmp_path / "arg")])
    assert output_dir() == tmp_path / "arg" and (tmp_path / "arg").is_dir()


DOCS = EXAMPLES.parent / "docs"


def test_every_example_is_included_in_the_docs():
    """The how-to pages include the scripts themselves (pymdownx snippets), so they cannot drift."""
    pages = "\n".join(p.read_text() for p in DOCS.rglob("*.md"))
    for script in OUTPUTS:
        assert f'--8<-- "examples/{script}"' in pages, script


def test_api_reference_documents_every_public_name():
    documented = {
        line.split()[1].rsplit(".", 1)[1]
        for p in (DOCS / "api").glob("*.md")
        for line in p.read_text().splitlines()
        if line.startswith("::: ")
    }
    assert sorted(set(vtolpc._EXPORTS) - documented) == []

"""Progress bars: shown on a terminal only, silenced by --quiet, never changing a result; and the
side-by-side animation of ``figure3 --animate``."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from PIL import Image
from rich.progress import Progress

from _cli_support import invoke
from vtolpc import Trajectory
from vtolpc.cli.output import ProgressBar, progress_bar
from vtolpc.control.state import ControllerState
from vtolpc.plots.animate import animate_side_by_side, frame_indices


def _trajectory(t_final: float, step: float = 0.1, name: str = "run") -> Trajectory:
    """A level vehicle flying a straight line to the origin in ``t_final`` seconds."""
    t = np.arange(0.0, t_final + 1e-9, step)
    n = len(t)
    x = np.stack([1.0 - t / t_final, np.zeros(n), -np.ones(n)], axis=1)
    zeros = np.zeros((n, 3))
    meta = {
        "target": {"position": [0.0, 0.0, -1.0], "attitude": np.eye(3).tolist()},
        "plant": {"mass": 2.0, "gravity": 9.81},
        "scenario": {"name": name},
        "controller_state": {"feedback": {}, "goal": {}, "logic": [0], "jumps": []},  # a static law's
    }
    return Trajectory(
        t=t,
        x=x,
        v=zeros,
        R=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(),
        w=zeros,
        z=ControllerState(feedback={}, goal={}, logic=np.zeros((n, 0)), jumps=np.zeros(n)),
        u=np.full(n, 19.62),
        tau=zeros,
        diagnostics={},
        meta=meta,
    )


# ----------------------------------------------------------------------------- the helper
def test_begin_counts_the_steps_before_it_and_finish_the_last():
    with Progress(disable=True) as bar:
        steps = ProgressBar(bar, "compare", 3)
        task = bar.tasks[0]
        steps.begin("paper on paper-case1")
        assert task.completed == 0 and task.description == "compare paper on paper-case1"
        steps.begin("lee-ac on paper-case1")
        assert task.completed == 1
        steps.finish()
        assert task.completed == 2 and task.description == "compare"
        steps.update(7, 9)
        assert (task.completed, task.total) == (7, 9)


def test_bar_on_a_terminal_with_eta_and_nothing_with_quiet(monkeypatch, capsys):
    monkeypatch.setenv("FORCE_COLOR", "1")  # Rich then takes stderr for a terminal
    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setenv("TERM", "xterm")
    with progress_bar("figure3", 3) as bar:
        for name in ("a", "b", "c"):
            bar.begin(name)
    shown = capsys.readouterr()
    assert "figure3" in shown.err and "3/3" in shown.err and shown.out == ""
    with progress_bar("figure3", 3, quiet=True) as bar:
        bar.begin("a")
    assert capsys.readouterr() == ("", "")


def test_no_bar_when_stderr_is_not_a_terminal(capsys):
    with progress_bar("verify", 10) as bar:
        bar.update(10, 10)
    assert capsys.readouterr() == ("", "")


# ----------------------------------------------------------------------------- the commands
def test_compare_prints_no_progress_off_a_terminal_and_quiet_changes_nothing(tmp_path):
    args = ["compare", "-c", "paper", "-s", "paper-case1", "--t-final", "0.5", "--no-plots"]
    plain = invoke(*args, "--out", tmp_path / "a")
    quiet = invoke(*args, "--out", tmp_path / "b", "--quiet")
    assert plain.exit_code == 0 and quiet.exit_code == 0, plain.output + quiet.output
    assert plain.stderr == "" and quiet.stderr == ""
    assert (tmp_path / "a" / "table.csv").read_bytes() == (tmp_path / "b" / "table.csv").read_bytes()
    assert plain.stdout.replace(str(tmp_path / "a"), "D") == quiet.stdout.replace(str(tmp_path / "b"), "D")


@pytest.mark.parametrize("command", ["verify", "compare", "compare-laws", "figure3", "animate"])
def test_every_long_command_takes_quiet(command):
    result = invoke(command, "--help")
    assert result.exit_code == 0 and "--quiet" in result.stdout


def test_animate_cli_writes_the_frames_without_progress_off_a_terminal(tmp_path):
    run = tmp_path / "run.npz"
    _trajectory(2.0).save(run)
    result = invoke("animate", run, "--out", tmp_path / "run.gif", "--fps", "5")
    assert result.exit_code == 0, result.output
    assert result.stderr == "" and result.stdout.strip() == str(tmp_path / "run.gif")
    with Image.open(tmp_path / "run.gif") as im:
        assert im.n_frames == len(frame_indices(np.arange(0.0, 2.0 + 1e-9, 0.1), 5.0, 1.0))


# ----------------------------------------------------------------------------- side by side
def test_side_by_side_runs_on_one_clock(tmp_path):
    calls = []
    path = animate_side_by_side(
        {"short": _trajectory(1.0), "long": _trajectory(2.0)},
        tmp_path / "two.gif",
        fps=5,
        speed=1.0,
        size_per_run=(3.0, 3.0),
        dpi=40,
        title="two runs",
        progress=lambda done, total: calls.append((done, total)),
    )
    frames = len(frame_indices(np.arange(0.0, 2.0 + 1e-9, 0.1), 5.0, 1.0))  # the longer run sets the length
    with Image.open(path) as im:
        assert im.n_frames == frames and im.size == (2 * 3 * 40, 3 * 40)
    assert calls == [(k, frames) for k in range(1, frames + 1)]
    with pytest.raises(ValueError, match="at least one trajectory"):
        animate_side_by_side({}, tmp_path / "none.gif")
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        animate_side_by_side({"a": _trajectory(1.0)}, tmp_path / "a.avi")


def test_figure3_animate_writes_the_two_cases_side_by_side(monkeypatch, tmp_path):
    """--animate adds DIR/figure3.gif of case 1 and case 2 (the disturbed column is not in it)."""
    config = importlib.import_module("vtolpc.cli.config")
    plots = importlib.import_module("vtolpc.plots.trajectory")
    cases = {label: _trajectory(t, name=label) for (label, _), t in zip(config.FIGURE3_CASES, (3.0, 6.0, 9.0))}
    shown = {}

    def fake_side_by_side(trajectories, path, **kwargs):
        shown.update(trajectories)
        path.write_bytes(b"GIF89a")
        return path

    monkeypatch.setattr(config, "figure3_runs", lambda seed, meta=None: cases)
    monkeypatch.setattr(plots, "write_figure3", lambda trajectories, out_dir, formats: [out_dir / "figure3.png"])
    monkeypatch.setattr(importlib.import_module("vtolpc.plots.animate"), "animate_side_by_side", fake_side_by_side)
    result = invoke("figure3", "--out-dir", tmp_path, "--animate")
    assert result.exit_code == 0, result.output
    assert result.stdout.split() == [str(tmp_path / "figure3.png"), str(tmp_path / "figure3.gif")]
    assert list(shown) == ["Case 1 (upright)", "Case 2 (upside-down)"]
    without = invoke("figure3", "--out-dir", tmp_path / "plain")
    assert without.stdout.split() == [str(tmp_path / "plain" / "figure3.png")]

"""The animation of a run: where the vehicle is drawn, the frames written, and the CLI's errors."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from _cli_support import assert_one_line_error, invoke
from vtolpc import Trajectory
from vtolpc.control.state import ControllerState
from vtolpc.plots.animate import animate, frame_indices, vehicle_outline

_UP = np.diag([1.0, 1.0, -1.0])


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _trajectory(x: np.ndarray, t: np.ndarray, R=None) -> Trajectory:
    """A run with positions ``x`` at times ``t`` (level, hover thrust, target at the origin)."""
    n = len(t)
    R = np.broadcast_to(np.eye(3) if R is None else R, (n, 3, 3)).copy()
    meta = {
        "target": {"position": [0.0, 0.0, 0.0], "attitude": np.eye(3).tolist()},
        "plant": {"mass": 2.0, "gravity": 9.81},
        "controller_state": {"feedback": {}, "goal": {}, "logic": [0], "jumps": []},  # a static law's
    }
    zeros = np.zeros((n, 3))
    z = ControllerState(feedback={}, goal={}, logic=np.zeros((n, 0)), jumps=np.zeros(n))
    return Trajectory(t=t, x=x, v=zeros, R=R, w=zeros, z=z, u=np.full(n, 19.62), tau=zeros, diagnostics={}, meta=meta)


def test_outline_places_arms_along_the_body_axes_with_altitude_up():
    R = _rz(0.3) @ np.array([[1.0, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]])
    x = np.array([1.0, -2.0, -3.0])  # 3 m up (e3 points down)
    body = vehicle_outline(x, R, arm_length=0.5)
    np.testing.assert_allclose(body.centre, [1.0, -2.0, 3.0])
    np.testing.assert_allclose(body.rotors.mean(axis=0), body.centre, atol=1e-12)
    np.testing.assert_allclose(body.rotors[0] - body.centre, 0.5 * _UP @ R[:, 0])  # front rotor along b1
    np.testing.assert_allclose(body.rotors[1] - body.centre, 0.5 * _UP @ R[:, 1])
    np.testing.assert_allclose(body.axes / np.linalg.norm(body.axes, axis=1, keepdims=True), (_UP @ R).T)
    # the rotor discs lie in the body plane (b1, b2), centred on the rotors
    normal = _UP @ R[:, 2]
    np.testing.assert_allclose((body.discs - body.rotors[:, None]) @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose(body.discs[:, :-1].mean(axis=1), body.rotors, atol=1e-12)


def test_thrust_points_up_when_level_and_scales_with_thrust():
    level = vehicle_outline(np.zeros(3), np.eye(3), 1.0, thrust_ratio=1.0)
    double = vehicle_outline(np.zeros(3), np.eye(3), 1.0, thrust_ratio=2.0)
    assert level.thrust[2] > 0 and np.allclose(level.thrust[:2], 0.0)
    np.testing.assert_allclose(double.thrust, 2.0 * level.thrust)
    upside_down = vehicle_outline(np.zeros(3), np.diag([1.0, -1.0, -1.0]), 1.0)
    assert upside_down.thrust[2] < 0


def test_frame_indices_follow_video_time():
    t = np.arange(45001) * 1e-3  # 45 s at 1 kHz
    idx = frame_indices(t, fps=25, speed=3)
    assert len(idx) == 376  # 45 s / (3/25 s) + 1
    np.testing.assert_allclose(t[idx], np.arange(376) * 0.12, atol=5e-4)
    assert idx[-1] == len(t) - 1
    with pytest.raises(ValueError, match="fps must be"):
        frame_indices(t, fps=0, speed=1)
    with pytest.raises(ValueError, match="speed must be"):
        frame_indices(t, fps=25, speed=-1)


def test_gif_has_the_frames_and_size_asked_for(tmp_path):
    t = np.linspace(0.0, 2.0, 201)
    x = np.stack([np.cos(t), np.sin(t), -t], axis=-1)
    path = animate(_trajectory(x, t), tmp_path / "run.gif", fps=10, speed=1, size=(3.0, 2.5), dpi=40)
    with Image.open(path) as im:
        assert im.size == (120, 100)
        assert im.n_frames == 21


def _red_centroid(frame: Image.Image) -> np.ndarray:
    """Row and column of the mean pixel of the front rotor and the b1 axis (tab:red)."""
    rgb = np.asarray(frame.convert("RGB"), dtype=float)
    red = np.linalg.norm(rgb - [214, 39, 40], axis=-1) < 60
    assert red.sum() > 5
    return np.argwhere(red).mean(axis=0)


@pytest.mark.parametrize(("step", "moves"), [((8.0, 0.0, 0.0), "right"), ((0.0, 0.0, -8.0), "up")])
def test_vehicle_is_drawn_where_the_trajectory_says(tmp_path, step, moves):
    # two frames 1 s apart, the vehicle moving 8 m along +x (screen right in the default view) or up
    t = np.array([0.0, 1.0])
    x = np.array([[-4.0, 0.0, 0.0], np.add([-4.0, 0.0, 0.0], step)])
    path = animate(_trajectory(x, t), tmp_path / "two.gif", fps=1, speed=1, size=(4.0, 4.0), dpi=60)
    with Image.open(path) as im:
        assert im.n_frames == 2
        first = _red_centroid(im)
        im.seek(1)
        second = _red_centroid(im)
    row, col = second - first
    if moves == "right":
        assert col > 40, (row, col)
    else:
        assert row < -40 and abs(col) < 10, (row, col)


def test_unknown_suffix_and_missing_ffmpeg_are_refused(tmp_path):
    traj = _trajectory(np.zeros((2, 3)), np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match=r"use \.gif or \.mp4"):
        animate(traj, tmp_path / "run.avi")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="needs ffmpeg"):
            animate(traj, tmp_path / "run.mp4")


def test_cli_animates_a_saved_run(tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    run = _trajectory(np.stack([t, t, -t], axis=-1), t).save(tmp_path / "run.npz")
    result = invoke("animate", run, "--out", tmp_path / "run.gif", "--fps", 10, "--speed", 2)
    assert result.exit_code == 0, result.output
    with Image.open(tmp_path / "run.gif") as im:
        assert im.n_frames == 6


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["missing.npz", "--out", "a.gif"], ["does not exist"]),
        (["run.txt", "--out", "a.gif"], ["not a .npz"]),
        (["run.npz", "--out", "a.png"], ["use .gif or .mp4"]),
        (["run.npz", "--out", "a.gif", "--fps", "0"], ["fps must be"]),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    _trajectory(np.zeros((2, 3)), np.array([0.0, 1.0])).save(tmp_path / "run.npz")
    assert_one_line_error(invoke("animate", *args), 2, *words)


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is installed here")
def test_cli_mp4_without_ffmpeg_says_so(tmp_path):
    run = _trajectory(np.zeros((2, 3)), np.array([0.0, 1.0])).save(tmp_path / "run.npz")
    assert_one_line_error(invoke("animate", run, "--out", tmp_path / "run.mp4"), 2, "ffmpeg")


def test_cli_help_imports_no_numerical_module():
    """``vtolpc animate --help`` answers without importing Matplotlib, NumPy or JAX."""
    code = (
        "import sys\n"
        "sys.argv = ['vtolpc', 'animate', '--help']\n"
        "from vtolpc.cli.main import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('jax', 'matplotlib', 'numpy') if m in sys.modules), file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "--speed" in proc.stdout and "--fps" in proc.stdout
    assert proc.stderr.strip().splitlines()[-1] == "[]", proc.stderr

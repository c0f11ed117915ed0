"""``verify`` never loses results: refusals, locks, checksummed chunks, kills and resumes.

vtolpc.verify.store and its use by vtolpc.verify.run.run_verify and ``vtolpc verify``. The quick
tests run in this process on a tiny run (8 samples in chunks of 4, 1 s at 100 Hz); the ``slow``
ones start real ``python -m vtolpc verify`` processes, kill them with SIGKILL after the first chunk
file appears, resume them and compare the report with an uninterrupted run's, byte for byte.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import vtolpc
from _cli_support import cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from vtolpc.plots.verify import FIGURE_NAMES, write_verify_report
from vtolpc.sim.spec import Timing
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan
from vtolpc.verify.run import run_verify
from vtolpc.verify.sampling import sample_initial_conditions
from vtolpc.verify.store import OutputDirectoryError, RunLock, chunk_sha256, load_chunk, write_atomic

VCFG = VerifyConfig(Timing(1.0, 0.01, "digital", 100.0), t_hold=0.5, chunk=4, engine="xla")
N = 8
CLI_TINY = [
    "verify",
    "paper-case2",
    "--samples",
    str(N),
    "--t-final",
    "1",
    "--t-hold",
    "0.5",
    "--dt",
    "0.01",
    "--control-rate",
    "100",
    "--chunk",
    "4",
    "--engine",
    "xla",
    "--threads",
    "1",
    "--no-plots",
]


@pytest.fixture(scope="module")
def case2():
    sc = vtolpc.get_scenario("paper-case2")
    ic = sample_initial_conditions(N, np.asarray(sc.initial.x), radius=1.0, max_speed=0.5, seed=3)
    return sc, sc.build_controller(), ic


def _plan(case2, config=VCFG):
    sc, ctl, ic = case2
    return VerifyPlan(ctl, sc.vehicle, ic, config, describe={"scenario": sc.name})


def _run(case2, out, **kw):
    return run_verify(_plan(case2), out, threads=1, **kw)


def _snapshot(out: Path) -> dict:
    """Every file under ``out`` (the lock file aside): its bytes and modification time."""
    return {
        p.relative_to(out): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


@pytest.fixture(scope="module")
def finished(case2, tmp_path_factory):
    out = tmp_path_factory.mktemp("finished")
    _run(case2, out)
    return out


def _copy(src: Path, dst: Path) -> Path:
    for p in src.rglob("*"):
        if p.is_file() and p.name != ".lock":
            (dst / p.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
            (dst / p.relative_to(src)).write_bytes(p.read_bytes())
    return dst


def _report(out: Path):
    return (out / "summary.json").read_bytes(), (out / "samples.csv").read_bytes()


# ----------------------------------------------------------------------------- refusals
def test_rerun_without_resume_or_overwrite_refuses_and_touches_nothing(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    before = _snapshot(out)
    with pytest.raises(
        OutputDirectoryError, match=r"run.* holds the results of another verify run.*--resume.*--overwrite"
    ):
        _run(case2, out)
    assert _snapshot(out) == before
    res = invoke(*CLI_TINY, "--seed", "3", "--max-speed", "0.5", "--out", out)
    assert res.exit_code == 2 and "--overwrite" in res.stderr and str(out) in res.stderr, res.output
    assert _snapshot(out) == before


def test_overwrite_replaces_the_run(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    (out / "chunks" / "chunk_00007.npz").write_bytes(b"left over by another run")
    _run(case2, out, overwrite=True)
    assert _report(out) == _report(finished)
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_00000.npz", "chunk_00001.npz"]
    with pytest.raises(OutputDirectoryError, match="give one of them"):
        _run(case2, out, resume=True, overwrite=True)


def test_resume_without_manifest_errors_and_deletes_nothing(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    (out / "manifest.json").unlink()
    before = _snapshot(out)
    with pytest.raises(OutputDirectoryError, match="holds no verify run"):
        _run(case2, out, resume=True)
    assert _snapshot(out) == before
    with pytest.raises(OutputDirectoryError, match="holds no verify run"):
        _run(case2, tmp_path / "nothing", resume=True)
    assert not (tmp_path / "nothing").exists()


def test_resume_with_other_settings_names_them(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    before = _snapshot(out)
    other = VCFG.replace(t_hold=0.25)
    with pytest.raises(ValueError, match=r"other settings \(t_hold\)"):
        run_verify(_plan(case2, other), out, resume=True)
    assert _snapshot(out) == before


def test_a_concurrent_run_is_refused(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    before = _snapshot(out)
    with RunLock(out):  # as a run in progress holds it
        for kw in ({"resume": True}, {"overwrite": True}, {}):
            with pytest.raises(OutputDirectoryError, match="in use by another verify run"):
                _run(case2, out, **kw)
        res = invoke(*CLI_TINY, "--seed", "3", "--max-speed", "0.5", "--out", out, "--resume")
        assert res.exit_code == 2 and "in use by another verify run" in res.stderr, res.output
    assert _snapshot(out) == before
    _run(case2, out, resume=True)  # released: the run goes on
    assert _report(out) == _report(finished)


def test_the_lock_is_released_on_an_exception(case2, tmp_path):
    def fail(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(case2, tmp_path, progress=fail)
    with RunLock(tmp_path):
        pass


# ----------------------------------------------------------------------------- chunks
def test_truncated_or_corrupted_chunks_are_recomputed(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    c0, c1 = out / "chunks" / "chunk_00000.npz", out / "chunks" / "chunk_00001.npz"
    c1.write_bytes(c1.read_bytes()[: c1.stat().st_size // 2])  # truncated
    with np.load(c0) as f:  # a valid file whose arrays no longer match their checksum
        arrays = {k: f[k] for k in f.files}
    arrays["max_z"] = arrays["max_z"] + 1.0
    np.savez(c0, **arrays)
    (out / "summary.json").unlink()
    with pytest.warns(RuntimeWarning) as record:
        _run(case2, out, resume=True)
    messages = " ".join(str(w.message) for w in record)
    assert "chunk_00000.npz" in messages and "checksum" in messages
    assert "chunk_00001.npz" in messages and "cannot be read" in messages
    assert _report(out) == _report(finished)
    assert load_chunk(c0, 0, 4) is not None and load_chunk(c1, 4, 8) is not None


def test_chunks_carry_their_checksum(finished):
    with np.load(finished / "chunks" / "chunk_00000.npz") as f:
        arrays = {k: f[k] for k in f.files}
    assert str(arrays.pop("sha256")) == chunk_sha256(arrays)
    with pytest.warns(RuntimeWarning, match="samples 4:8"):
        assert load_chunk(finished / "chunks" / "chunk_00000.npz", 4, 8) is None
    assert not list(finished.rglob("*.tmp"))  # every write renamed its temporary file


def test_temporaries_of_a_killed_run_are_removed_and_others_kept(case2, finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    stale = [out / "chunks" / ".chunk_00001.npz.k1ll3d.tmp", out / ".summary.json.k1ll3d.tmp"]
    mine = out / ".notes.tmp"
    for p in [*stale, mine]:
        p.write_bytes(b"partial")
    _run(case2, out, resume=True)
    assert not any(p.exists() for p in stale) and mine.read_bytes() == b"partial"


def test_an_atomic_write_that_fails_leaves_the_old_file(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")

    def fail(p):
        p.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(target, fail)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    write_atomic(target, lambda p: p.write_text("new"))
    umask = os.umask(0)
    os.umask(umask)
    assert target.read_text() == "new" and target.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() makes it


def test_the_runner_draws_nothing_and_write_verify_report_draws_a_finished_run(finished, tmp_path):
    assert not list(finished.glob("*.png"))
    out = _copy(finished, tmp_path / "run")
    assert [p.name for p in write_verify_report(out)] == [f"{s}.png" for s in FIGURE_NAMES]
    with pytest.raises(ValueError, match="no finished verify run"):
        write_verify_report(tmp_path / "empty")


def test_the_cli_draws_the_figures_unless_no_plots(tmp_path):
    res = invoke(*[a for a in CLI_TINY if a != "--no-plots"], "--out", tmp_path / "plots")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "plots").glob("*.png")) == sorted(f"{s}.png" for s in FIGURE_NAMES)
    res = invoke(*CLI_TINY, "--out", tmp_path / "none")
    assert res.exit_code == 0 and not list((tmp_path / "none").glob("*.png")), res.output


# ----------------------------------------------------------------------------- killed processes
KILL_ARGS = [
    "paper-case2",
    "--samples",
    "64",
    "--t-final",
    "60",
    "--t-hold",
    "1",
    "--dt",
    "0.01",
    "--control-rate",
    "100",
    "--chunk",
    "8",
    "--engine",
    "xla",
    "--no-plots",
    "--seed",
    "5",
]


def _cli(args, env, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "vtolpc", "verify", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        **kw,
    )


@pytest.fixture(scope="module")
def cli_env(tmp_path_factory):
    env = dict(os.environ)
    env["VTOLPC_CACHE_DIR"] = str(tmp_path_factory.mktemp("cli-cache"))  # shared: later runs reuse the compiled loop
    env["PYTHONPATH"] = os.pathsep.join([str(Path(vtolpc.__file__).parents[1]), env.get("PYTHONPATH", "")])
    return env


@pytest.fixture(scope="module")
def uninterrupted(cli_env, tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted")
    proc = _cli([*KILL_ARGS, "--threads", "2", "--out", str(out), "--overwrite"], cli_env)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err.decode()
    return out


def _kill_after_first_chunk(proc, out: Path, timeout=300.0):
    deadline = time.monotonic() + timeout
    while not list((out / "chunks").glob("chunk_*.npz")):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no chunk file appeared"
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and, with Dask, its worker processes
    proc.wait(timeout=60)


@pytest.mark.slow
@pytest.mark.parametrize("backend", [["--threads", "2"], ["--workers", "2"]], ids=["threads", "dask"])
def test_killed_run_resumes_to_the_identical_report(backend, cli_env, uninterrupted, tmp_path):
    if backend[0] == "--workers":
        pytest.importorskip("distributed")
    out = tmp_path / "run"
    proc = _cli([*KILL_ARGS, *backend, "--out", str(out)], cli_env)
    _kill_after_first_chunk(proc, out)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "summary.json").exists(), "the run finished before it was killed"
    done = len(list((out / "chunks").glob("chunk_*.npz")))
    assert 1 <= done < 8
    again = _cli([*KILL_ARGS, *backend, "--out", str(out)], cli_env)  # without --resume: refused
    _, err = again.communicate(timeout=120)
    assert again.returncode == 2 and b"--resume" in err and b"--overwrite" in err
    resumed = _cli([*KILL_ARGS, *backend, "--out", str(out), "--resume"], cli_env)
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err.decode()
    assert _report(out) == _report(uninterrupted)
    assert not list(out.rglob("*.tmp"))


@pytest.mark.slow
def test_second_process_is_refused_while_a_run_holds_the_folder(cli_env, tmp_path):
    out = tmp_path / "run"
    proc = _cli([*KILL_ARGS, "--threads", "1", "--out", str(out)], cli_env)
    try:
        while not (out / "manifest.json").exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.01)
        second = _cli([*KILL_ARGS, "--threads", "1", "--out", str(out), "--resume"], cli_env)
        _, err = second.communicate(timeout=120)
        if proc.poll() is None:  # the first still runs (it may have finished meanwhile on a fast machine)
            assert second.returncode == 2 and b"in use by another verify run" in err, err.decode()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)

"""The CLI says on stderr when ``--engine auto`` ran a loop on XLA, and why (one line per reason)."""

from __future__ import annotations

from _cli_support import cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)

NOTE = "vtolpc: note: ran on XLA: perturbed loop (random streams): run by XLA"


def test_simulate_says_a_perturbed_run_went_to_xla(tmp_path):
    result = invoke("simulate", "paper-case1-disturbed", "--t-final", "0.05", "--out", tmp_path / "run.npz")
    assert result.exit_code == 0, result.output
    assert result.stderr.count(NOTE) == 1 and NOTE not in result.stdout


def test_an_explicit_xla_engine_or_a_native_run_says_nothing(tmp_path):
    for args in (("paper-case1-disturbed", "--engine", "xla"), ("paper-case1",)):
        result = invoke("simulate", *args, "--t-final", "0.05", "--out", tmp_path / "run.npz")
        assert result.exit_code == 0, result.output
        assert "vtolpc: note:" not in result.stderr


def test_verify_says_a_perturbed_run_went_to_xla(tmp_path):
    result = invoke(
        "verify",
        "paper-case1-disturbed",
        "--samples",
        "4",
        "--t-final",
        "0.1",
        "--t-hold",
        "0.05",
        "--no-plots",
        "--out",
        tmp_path / "v",
    )
    assert result.exit_code == 0, result.output
    assert result.stderr.count(NOTE) == 1


def test_compare_says_it_once_for_all_its_perturbed_runs(tmp_path):
    result = invoke(
        "compare",
        "-c",
        "paper",
        "-c",
        "px4",
        "-s",
        "paper-case1-disturbed",
        "--t-final",
        "0.05",
        "--no-plots",
        "--out",
        tmp_path / "c",
    )
    assert result.exit_code == 0, result.output
    assert result.stderr.count(NOTE) == 1

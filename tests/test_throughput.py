"""The throughput measurement behind ``vtolpc bench``'s batch rows (:mod:`vtolpc.verify.throughput`)."""

from __future__ import annotations

import statistics

import pytest

from vtolpc.verify.throughput import Workload, batch_throughput, interleaved_throughput

T = 0.02  # 20 steps: what is tested is the bookkeeping, not the speed


@pytest.fixture(scope="module")
def paired():
    works = {"base": Workload(), "same": Workload(), "f32": Workload(precision="float32")}
    return interleaved_throughput((3, 8), works, baseline="base", t_final=T, repeats=3, workers=2)


def test_every_workload_is_timed_once_per_round(paired):
    for label in ("base", "same", "f32"):
        for row in paired[label].values():
            assert len(row["times"]) == 3 and row["seconds"] == statistics.median(row["times"])
            assert row["workers"] == 2 and row["engine"] in ("native", "xla")


def test_rates_count_the_samples_rounded_up_to_the_threads(paired):
    """N = 3 on 2 threads runs 2 + 2 samples: the rate counts the four that ran."""
    row = paired["base"][3]
    assert row["steps_per_s"] == pytest.approx(4 * round(T / 1e-3) / row["seconds"])


def test_ratios_are_medians_of_the_ratios_within_each_round(paired):
    """Paired, not the ratio of two medians: round i's ratio uses round i's baseline time."""
    assert set(paired["ratios"]) == {"same", "f32"}
    for label in ("same", "f32"):
        for n in (3, 8):
            within = [b / t for b, t in zip(paired["base"][n]["times"], paired[label][n]["times"])]
            assert paired["ratios"][label][n] == pytest.approx(statistics.median(within), rel=1e-12)


def test_batch_throughput_is_one_workload_alone():
    res = batch_throughput(ns=(1, 4), t_final=T, repeats=1)
    assert set(res) == {1, 4} and all(r["steps_per_s"] > 0 and len(r["times"]) == 1 for r in res.values())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(workloads={}), "at least one workload"),
        (dict(workloads={"a": Workload()}, baseline="b"), "baseline 'b' is not among"),
        (dict(workloads={"a": Workload()}, repeats=0), "repeats must be >= 1"),
    ],
)
def test_bad_measurements_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        interleaved_throughput((1,), **kwargs)


def test_a_workload_of_an_unknown_precision_is_refused():
    with pytest.raises(ValueError, match="precision must be one of float64, float32"):
        Workload(precision="float16")


def test_a_workload_of_an_unknown_isa_is_refused_when_made():
    with pytest.raises(ValueError, match="must be one of"):
        Workload(isa="avx1024")


def test_a_forced_isa_holds_for_the_workload_only():
    """The generic kernels (plain loops) for one workload, the machine's own for the next, in the
    same rounds: each builds its own kernel and the environment is restored after each run."""
    import os

    from vtolpc.engines.toolchain import ISA_ENV

    before = os.environ.get(ISA_ENV)
    res = interleaved_throughput(
        (4,), {"own": Workload(), "generic": Workload(isa="generic")}, baseline="own", t_final=T, repeats=2
    )
    assert os.environ.get(ISA_ENV) == before
    assert res["generic"][4]["engine"] == "native" and res["ratios"]["generic"][4] > 0

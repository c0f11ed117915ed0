r"""The honest comparison: tuned gains, the starting gains and the baseline on fresh samples.

:func:`compare_fresh` draws new initial conditions the way ``vtolpc verify`` draws them
(:func:`~vtolpc.verify.sampling.sample_initial_conditions`, attitudes uniform on SO(3), with the
special attitudes upside-down included) from a seed other than the training one, and flies every
controller on them with :func:`~vtolpc.verify.run.run_verify` (its settings, digital control at
1 kHz by default: not the training simulation's step or control mode). The table has, per
controller, the fraction converged, the median settling time (the first time after which
``|x - x*| < eps_x`` holds to the end), the peak thrust and torque (largest over the samples) and
the peak tilt (median over the samples of each run's largest tilt, and the largest of all).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan
from vtolpc.verify.run import run_verify
from vtolpc.verify.sampling import InitialConditions

__all__ = ["COMPARISON_COLUMNS", "compare_fresh", "write_comparison"]

COMPARISON_COLUMNS = (
    ("controller", "controller"),
    ("fraction_converged", "fraction converged"),
    ("settle_p50", "median settling s"),
    ("settle_p90", "p90 settling s"),
    ("max_thrust", "peak thrust N"),
    ("max_torque", "peak torque N m"),
    ("tilt_p50", "median peak tilt deg"),
    ("max_tilt_deg", "max peak tilt deg"),
)
"""``(key, heading)`` of the comparison table's columns."""


def _median_peak_tilt(samples_csv: Path) -> float:
    with open(samples_csv, newline="") as fh:
        values = [float(r["max_tilt_deg"]) for r in csv.DictReader(fh) if r["max_tilt_deg"]]
    return float(np.median(values)) if values else float("nan")


def compare_fresh(
    controllers: Mapping,
    plant,
    ic: InitialConditions,
    vcfg: VerifyConfig,
    out_dir,
    *,
    describe: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Fly ``controllers`` (``{name: controller}``) on ``ic`` with :func:`run_verify` into
    ``out_dir`` (replacing a previous run there) and return one row per controller, keyed as
    :data:`COMPARISON_COLUMNS`."""
    out_dir = Path(out_dir)
    plan = VerifyPlan(dict(controllers), plant, ic, vcfg, describe=describe or {})
    result = run_verify(plan, out_dir, overwrite=True, progress=progress)
    assert result is not None  # every chunk ran (no max_chunks)
    rows = []
    for row in result.summary["comparison"]["rows"]:
        name = row["controller"]
        rows.append(
            {key: row.get(key) for key, _ in COMPARISON_COLUMNS}
            | {"tilt_p50": _median_peak_tilt(out_dir / name / "samples.csv")}
        )
    return rows


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    return f"{float(value):.4g}"


def write_comparison(rows: list[dict], out_dir) -> tuple[Path, Path]:
    """Write ``comparison.csv`` and ``comparison.md`` (the same table) into ``out_dir``."""
    out_dir = Path(out_dir)
    keys = [k for k, _ in COMPARISON_COLUMNS]
    csv_path, md_path = out_dir / "comparison.csv", out_dir / "comparison.md"
    with open(csv_path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(keys)
        for r in rows:
            writer.writerow(["" if r[k] is None else r[k] for k in keys])
    heads = [h for _, h in COMPARISON_COLUMNS]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    lines += ["| " + " | ".join(_cell(r[k]) for k in keys) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path

"""The report of a Monte Carlo verification: per-sample verdicts, ``summary.json``,
``samples.csv`` and, for several controllers, the paired comparison.

Convergence criteria
--------------------
A sample **converged** when it never diverged and ``|x - x*| < eps_x`` and the geodesic angle of
``R*^T R`` is ``< eps_R`` at every logged instant of the last ``t_hold`` seconds (defaults
0.05 m, 2 deg, 5 s). Its **settling time** is the first time after which ``|x - x*| < eps_x``
holds to the end (``None`` if it is still outside at ``t_final``). A sample **diverged** when its
state became non-finite or left the :class:`~vtolpc.DivergenceBounds` (its time is reported).

Why a sample did not converge (``reason``)
------------------------------------------
With ``N`` the number of steps, ``H = round(t_hold / dt)`` and ``L`` the last logged instant at
which a tolerance was violated (``last_violation``), each sample gets one of :data:`REASONS`:

``converged``
    Never diverged and ``L < N - H``: both tolerances hold over the last ``t_hold``.
``diverged``
    It diverged (the cell reads ``diverged at T s``, ``T`` its ``diverge_time``).
``not settled within the horizon``
    ``N - H <= L < N``: it is within both tolerances at ``t_final`` but entered them less than
    ``t_hold`` before the end, so it was still settling. A horizon of ``t_final + t_hold`` gives
    every such sample a whole ``t_hold`` inside (if it stays there); ``summary.json`` suggests it
    (``suggested_t_final``, see :func:`suggested_horizon`) when these are the only failures.
``settled outside the tolerance``
    ``L = N``: it ends outside a tolerance, e.g. at a steady offset or at another equilibrium (the
    hover with a heading error of pi). The summaries keep no velocity, so a sample still on its
    way at ``t_final`` is counted here too; re-run it alone (``vtolpc simulate --initial
    samples.csv --row I``) to see which.

``summary.json`` counts them in ``reasons``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.sampling import INITIAL_COLUMNS, InitialConditions
from vtolpc.verify.statistics import mcnemar_p, wilson_interval
from vtolpc.verify.store import write_atomic

__all__ = [
    "REASONS",
    "SUMMARY_VERSION",
    "COMPARISON_COLUMNS",
    "per_sample",
    "suggested_horizon",
    "write_report",
    "comparison",
    "comparison_cells",
    "write_comparison",
]

SUMMARY_VERSION = 1

REASONS = ("converged", "diverged", "not settled within the horizon", "settled outside the tolerance")
"""Why a sample did (not) converge, in the order of ``summary.json``'s ``reasons`` (module docstring)."""


def per_sample(s: dict, vcfg: VerifyConfig) -> dict:
    """Turn raw step indices into the reported per-sample quantities."""
    n, dt = vcfg.timing.n_steps, vcfg.timing.dt
    hold = int(round(vcfg.t_hold / dt))
    diverged = s["bad_step"] >= 0
    converged = ~diverged & (s["last_violation"] < n - hold)
    # settle at t_{k+1} after the last sample k outside; None when still outside at t_final or diverged
    settle = np.where(diverged | (s["last_out_x"] >= n), np.nan, (s["last_out_x"] + 1) * dt)
    final_angle = np.degrees(np.arccos(np.clip(s["final_cos"], -1.0, 1.0)))
    diverge_time = np.where(diverged, s["bad_step"] * dt, np.nan)
    ends_outside = s["last_violation"] >= n
    reason = np.where(converged, REASONS[0], np.where(ends_outside, REASONS[3], REASONS[2])).astype(object)
    reason[diverged] = [f"{REASONS[1]} at {t:.6g} s" for t in diverge_time[diverged]]
    hybrid = {"switches": s["switches"]} if "switches" in s else {}  # a hybrid controller's jumps
    return {
        **hybrid,
        "converged": converged,
        "diverged": diverged,
        "diverge_time": diverge_time,
        "settle_time": settle,
        "max_tilt_deg": np.where(  # inf: no healthy sample observed (bad initial state)
            np.isfinite(s["min_b3z"]), np.degrees(np.arccos(np.clip(s["min_b3z"], -1.0, 1.0))), np.nan
        ),
        "max_z": s["max_z"],
        "max_thrust": s["max_thrust"],
        "min_thrust": s["min_thrust"],
        "max_torque": s["max_torque"],
        "final_error": s["final_error"],
        "final_attitude_error_deg": final_angle,
        "reason": reason,
    }


_METRIC_COLUMNS = (
    "converged",
    "diverged",
    "diverge_time",
    "settle_time",
    "max_tilt_deg",
    "max_z",
    "max_thrust",
    "min_thrust",
    "max_torque",
    "final_error",
    "final_attitude_error_deg",
)


_TEXT_COLUMNS = ("reason",)  # after the metrics in samples.csv


def _switch_counts(switches) -> dict:
    """A hybrid controller's jumps per sample: the largest, the mean and how many samples jumped."""
    n = np.asarray(switches, float)
    return {"max": int(n.max()), "mean": float(n.mean()), "samples_with_switches": int(np.sum(n > 0))}


def _reason_counts(reasons) -> dict:
    """``{reason: count}`` over :data:`REASONS` (a ``diverged at T s`` cell counts as ``diverged``)."""
    kinds = [REASONS[1] if r.startswith(REASONS[1]) else r for r in reasons]
    return {r: kinds.count(r) for r in REASONS}


def suggested_horizon(counts: Mapping, t_final: float, t_hold: float) -> float | None:
    """A ``t_final`` under which the samples that were still settling would be judged, or ``None``.

    Only when every failure is ``not settled within the horizon`` (``counts`` as ``summary.json``'s
    ``reasons``, with at least one): each entered both tolerances after ``t_final - t_hold`` and by
    ``t_final``, so ``t_final + t_hold`` gives each a whole ``t_hold`` inside; the suggestion adds a
    margin of 10 % and rounds up to a multiple of 5 s.
    """
    if not t_final > 0 or not counts.get(REASONS[2]) or any(counts.get(r) for r in REASONS[1:] if r != REASONS[2]):
        return None
    return 5.0 * math.ceil(1.1 * (t_final + t_hold) / 5.0)


def _num(v):
    v = float(v)
    return None if not math.isfinite(v) else v


def _extreme(a, f):
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(f(a)) if a.size else None


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    v = float(v)
    return "" if not math.isfinite(v) else repr(v)


def write_report(
    out_dir: Path, manifest: dict, ic: InitialConditions, m: dict, worst: int, extra=None, seeds=None
) -> dict:
    n = len(ic)
    k = int(np.sum(m["converged"]))
    st = m["settle_time"][m["converged"]]
    st = st[np.isfinite(st)]
    q = (0.5, 0.9, 0.95, 0.99)
    quant: dict[str, float | None] = {
        f"p{int(round(p * 100))}": float(np.quantile(st, p)) if st.size else None for p in q
    }
    quant["max"] = float(st.max()) if st.size else None
    table = ic.table()

    def case(i):
        d = {"index": int(i)}
        if ic.labels[i]:
            d["label"] = ic.labels[i]
        d["initial"] = {c: _num(table[i, j]) for j, c in enumerate(INITIAL_COLUMNS)}
        if seeds is not None:
            d["seed"] = int(seeds[i])  # re-run: vtolpc simulate SCENARIO --initial samples.csv --row i --seed S
        for c in _METRIC_COLUMNS:
            v = m[c][i]
            d[c] = bool(v) if c in ("converged", "diverged") else _num(v)
        d["reason"] = str(m["reason"][i])
        if "switches" in m:
            d["switches"] = int(m["switches"][i])
        return d

    # worst first: diverged (earliest first), then not converged (largest final error), then slowest settling
    order = sorted(
        range(n),
        key=lambda i: (
            0 if m["diverged"][i] else (1 if not m["converged"][i] else 2),
            m["diverge_time"][i] if m["diverged"][i] else 0.0,
            -m["final_error"][i]
            if not m["converged"][i]
            else -(m["settle_time"][i] if np.isfinite(m["settle_time"][i]) else np.inf),
            i,
        ),
    )
    failing = [i for i in range(n) if not m["converged"][i]]
    reasons = _reason_counts([str(r) for r in m["reason"]])
    summary = {
        "version": SUMMARY_VERSION,
        "settings": manifest,
        "samples": n,
        "converged": k,
        "not_converged": n - k,
        "diverged": int(np.sum(m["diverged"])),
        "fraction_converged": k / n,
        "ci95": wilson_interval(k, n),
        "settle_time_quantiles": quant,
        "special": [case(i) for i in range(n) if ic.labels[i]],
        "failing_indices": failing,
        "reasons": reasons,
        "suggested_t_final": suggested_horizon(
            reasons, float(manifest.get("t_final", 0.0)), float(manifest.get("t_hold", 0.0))
        ),
        "worst_cases": [case(i) for i in order[:worst]],
        "extremes": {  # over the samples' healthy parts (None when no sample has one)
            "max_tilt_deg": _extreme(m["max_tilt_deg"], np.max),
            "max_z": _extreme(m["max_z"], np.max),
            "max_thrust": _extreme(m["max_thrust"], np.max),
            "min_thrust": _extreme(m["min_thrust"], np.min),
            "max_torque": _extreme(m["max_torque"], np.max),
        },
        **({"switches": _switch_counts(m["switches"])} if "switches" in m else {}),
        **(extra or {}),
    }
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    write_atomic(out_dir / "summary.json", lambda p: p.write_text(text))
    lines = [",".join(("index", "label") + _METRIC_COLUMNS + _TEXT_COLUMNS + INITIAL_COLUMNS)]
    for i in range(n):
        lines.append(
            ",".join(
                [str(i), ic.labels[i]]
                + [_fmt(m[c][i]) for c in _METRIC_COLUMNS]
                + [str(m[c][i]) for c in _TEXT_COLUMNS]
                + [repr(float(a)) for a in table[i]]
            )
        )
    csv_text = "\n".join(lines) + "\n"
    write_atomic(out_dir / "samples.csv", lambda p: p.write_text(csv_text))
    return summary


def comparison(names, metrics, summaries, ic) -> dict:
    """Side-by-side rows (one per controller) and paired counts against the first controller."""
    z0 = ic.x[:, 2]
    rows = []
    for name in names:
        m, sm = metrics[name], summaries[name]
        fall = np.asarray(m["max_z"], float) - z0
        rows.append(
            {
                "controller": name,
                "samples": sm["samples"],
                "converged": sm["converged"],
                "fraction_converged": sm["fraction_converged"],
                "ci95": sm["ci95"],
                "diverged": sm["diverged"],
                "settle_p50": sm["settle_time_quantiles"]["p50"],
                "settle_p90": sm["settle_time_quantiles"]["p90"],
                "settle_max": sm["settle_time_quantiles"]["max"],
                "max_tilt_deg": sm["extremes"]["max_tilt_deg"],
                "max_fall": _extreme(fall, np.max),
                "max_thrust": sm["extremes"]["max_thrust"],
                "max_torque": sm["extremes"]["max_torque"],
            }
        )
    ref = names[0]
    a = np.asarray(metrics[ref]["converged"], bool)
    paired = []
    for name in names[1:]:
        b = np.asarray(metrics[name]["converged"], bool)
        only_a, only_b = int(np.sum(a & ~b)), int(np.sum(~a & b))
        paired.append(
            {
                "reference": ref,
                "other": name,
                "both": int(np.sum(a & b)),
                "only_reference": only_a,
                "only_other": only_b,
                "neither": int(np.sum(~a & ~b)),
                "mcnemar_p": mcnemar_p(only_a, only_b),
                "only_reference_indices": [int(i) for i in np.flatnonzero(a & ~b)][:100],
                "only_other_indices": [int(i) for i in np.flatnonzero(~a & b)][:100],
            }
        )
    return {"rows": rows, "paired": paired}


COMPARISON_COLUMNS = (
    ("controller", "controller"),
    ("converged", "converged"),
    ("samples", "samples"),
    ("fraction_converged", "fraction"),
    ("ci95", "95% CI"),
    ("diverged", "diverged"),
    ("settle_p50", "settle p50 s"),
    ("settle_p90", "settle p90 s"),
    ("settle_max", "settle max s"),
    ("max_tilt_deg", "max tilt deg"),
    ("max_fall", "max fall m"),
    ("max_thrust", "max u N"),
    ("max_torque", "max torque N m"),
)


def comparison_cells(row: dict) -> list:
    """The row of a side-by-side table as strings (``-`` for None)."""
    out = []
    for key, _ in COMPARISON_COLUMNS:
        v = row[key]
        if v is None:
            out.append("-")
        elif key == "ci95":
            out.append(f"[{v[0]:.4f}, {v[1]:.4f}]")
        elif key == "fraction_converged":
            out.append(f"{v:.4f}")
        elif isinstance(v, float):
            out.append(f"{v:.4g}")
        else:
            out.append(str(v))
    return out


def write_comparison(out_dir: Path, table: dict) -> None:
    heads = [h for _, h in COMPARISON_COLUMNS]
    md = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    md += ["| " + " | ".join(comparison_cells(r)) + " |" for r in table["rows"]]
    if table["paired"]:
        md += [
            "",
            "Paired against the first controller (same samples): converged by both / only the first /",
            "only the other / neither, and the exact McNemar p-value.",
            "",
            "| reference | other | both | only reference | only other | neither | McNemar p |",
            "|---|---|---|---|---|---|---|",
        ]
        md += [
            f"| {p['reference']} | {p['other']} | {p['both']} | {p['only_reference']} | {p['only_other']} | {p['neither']} | {p['mcnemar_p']:.3g} |"
            for p in table["paired"]
        ]
    text = "\n".join(md) + "\n"
    write_atomic(out_dir / "comparison.md", lambda p: p.write_text(text))
    keys = [k for k, _ in COMPARISON_COLUMNS if k != "ci95"] + ["ci95_low", "ci95_high"]
    lines = [",".join(keys)]
    for r in table["rows"]:
        vals = [r[k] for k in keys[:-2]] + list(r["ci95"])
        lines.append(",".join("" if v is None else (repr(v) if isinstance(v, float) else str(v)) for v in vals))
    csv_text = "\n".join(lines) + "\n"
    write_atomic(out_dir / "comparison.csv", lambda p: p.write_text(csv_text))

"""Monte Carlo verification of almost-global stability (Theorem 4.6): the run.

Theorem 4.6 claims that the composed feedback makes ``(x*, 0, R*, 0)`` almost globally
asymptotically stable. :func:`run_verify` checks that claim statistically: it flies the initial
conditions of a :class:`~vtolpc.verify.plan.VerifyPlan` (:mod:`vtolpc.verify.sampling`) in batches
(:mod:`vtolpc.sim.batch`, ``jax.vmap`` over a compiled loop that keeps only running summaries),
and reports the fraction that converged with a Wilson 95 % interval, settling-time quantiles and
the worst cases with their initial conditions (:mod:`vtolpc.verify.report`, whose docstring
states the convergence criteria and the reasons a sample did not converge).

Output (``out_dir``)
--------------------
``manifest.json``
    The run's settings; ``resume=True`` refuses a directory whose manifest differs.
``chunks/chunk_NNNNN.npz``
    The summaries of one chunk, written atomically as soon as it is done, with the SHA-256 of its
    arrays: a resumed run recomputes (with a warning) a chunk that is truncated or corrupted.
``summary.json``, ``samples.csv``
    The report, assembled from the chunk files once all exist: the same bytes whether the run was
    interrupted and resumed or not, and whatever the number of worker threads (no timings in it).
    ``summary.json``: ``samples, converged, not_converged, diverged, fraction_converged``, ``ci95``
    (Wilson score interval), ``settle_time_quantiles`` (p50/p90/p95/p99/max over the converged
    samples), ``special`` (the special attitudes' results), ``failing_indices``, ``worst_cases``
    (diverged first, then not converged, then the slowest to settle; each with its initial
    condition) and ``extremes``. ``samples.csv``: one row per sample in input order, the metrics
    then the initial-condition columns (re-run failing rows with ``--initial samples.csv``);
    ``None`` is an empty cell.

Several controllers, perturbations, backends
--------------------------------------------
With several controllers every one flies the same samples; each gets
``out_dir/<name>/summary.json`` and ``samples.csv`` (chunks in ``chunks/<name>/``), the top-level
report is the first controller's plus a ``comparison`` block (side by side, paired counts, exact
McNemar p-values), also written as ``comparison.md`` and ``comparison.csv``. The plan's
:class:`~vtolpc.Perturbations` (disturbance, sensor noise or sensors and estimator, actuator,
delay) run the perturbed loop of :func:`vtolpc.simulate`, sample ``i`` with the seed
``(seed + i) mod 2**32``. Chunks run in threads of this process or on a Dask cluster
(:mod:`vtolpc.verify.backends`); this process writes every chunk file, so the report does not
depend on where they ran.

Safety of the directory
-----------------------
(:mod:`vtolpc.verify.store`) Every file is written atomically (a temporary file of the same
folder renamed over it); ``DIR/.lock`` keeps a second run out of the folder while one runs; a
folder holding another run's results is refused unless ``resume`` (continue it) or ``overwrite``
(replace it). The runner writes no figures: :func:`vtolpc.plots.verify.write_verify_report` draws
them from a finished folder.

Throughput
----------
A chunk is one call of a compiled, vmapped loop, which XLA runs on one core; threads (or Dask
workers) run chunks side by side. :mod:`vtolpc.verify.throughput` measures vehicle-steps/s. Of
one step at ``N = 1000`` about 80 % is the controller (eq. 6 with its nested JVPs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from vtolpc.model.vehicle import State
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.verify.backends import Task, ThreadBackend, run_tasks
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan, VerifyResult
from vtolpc.verify.report import SUMMARY_VERSION, comparison, per_sample, write_comparison, write_report
from vtolpc.verify.store import (
    MANIFEST,
    RunLock,
    check_contents,
    check_destination,
    clear_results,
    load_chunk,
    remove_stale_temporaries,
    report_dirs,
    save_chunk,
    write_atomic,
)

__all__ = ["run_verify", "default_workers"]


def default_workers() -> int:
    """Usable CPU cores (XLA runs one vmapped call on one core; threads run chunks side by side)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _pytree_sha256(tree) -> str:
    """Fingerprint of a controller or vehicle: its structure (classes, static fields) and array values."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    h = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        a = np.asarray(leaf)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _simulate_chunk(controller, plant, x, v, R, w, vcfg: VerifyConfig, bounds, perturbations, seeds=None) -> dict:
    """Summaries of one chunk of samples, padded to ``vcfg.chunk`` (one compiled shape for all chunks).

    A pure function of its arguments (NumPy arrays and pytrees), so it can run in a thread or on a
    Dask worker alike.
    """
    n = len(x)
    pad = vcfg.chunk - n
    if pad > 0:
        idx = np.concatenate([np.arange(n), np.zeros(pad, int)])
        x, v, R, w = x[idx], v[idx], R[idx], w[idx]
        seeds = None if seeds is None else seeds[idx]
    s, report = batch_summaries(
        controller,
        plant,
        BatchStart(State(x, v, R, w), seeds=seeds),
        vcfg.timing,
        perturbations,
        tolerance=vcfg.tolerance,
        bounds=bounds,
        precision=vcfg.precision,
        engine=vcfg.engine,
    )
    out = {k: val[:n] for k, val in s.items()}
    out["engine"] = np.asarray(report.engine)  # which engine ran the chunk (reported in summary.json)
    out["engine_note"] = np.asarray(report.note or "")
    return out


def run_verify(
    plan: VerifyPlan,
    out_dir,
    *,
    resume: bool = False,
    overwrite: bool = False,
    max_chunks: int | None = None,
    worst: int = 10,
    progress: Callable[[int, int], None] | None = None,
    threads: int | None = None,
    backend=None,
) -> VerifyResult | None:
    """Verify by Monte Carlo; write the chunk files and, once all exist, the report.

    The stability claim checked is that of Theorem 4.6 for the composed feedback, eq. (6).
    The run holds ``out_dir/.lock`` while it writes (a second run into the same folder is refused)
    and writes every file atomically; it draws no figures (see
    :func:`vtolpc.plots.verify.write_verify_report`).

    Parameters
    ----------
    plan : VerifyPlan
        The controllers (several fly the same samples: a paired comparison; each gets
        ``out_dir/<name>/summary.json`` and ``samples.csv``; ``out_dir/summary.json`` and
        ``samples.csv`` are those of the first, the reference, plus a ``comparison`` block, and
        ``out_dir/comparison.md`` / ``comparison.csv`` put them side by side), the plant, the
        initial conditions, the settings, the perturbations and their seed
        (:func:`~vtolpc.verify.plan.plan_verify` makes one from a scenario).
    out_dir : directory (created).
    resume : bool
        Continue the run in ``out_dir``: its manifest must exist and match this run's (settings,
        initial conditions, fingerprints of the controllers and plant); the chunk files that pass
        their checksum are kept, the others (missing, truncated, corrupted: a warning names each)
        are run.
    overwrite : bool
        Replace the run in ``out_dir``: its manifest, chunk files and report are removed first.
        Without ``resume`` or ``overwrite`` a folder that holds a run's results is refused
        (:class:`vtolpc.verify.store.OutputDirectoryError`) and left untouched.
    max_chunks : run at most this many chunks now (the report is written only when all are done).
    worst : how many worst cases ``summary.json`` lists.
    progress : called as ``progress(samples_done, samples_total)`` after each chunk (the total
        counts every controller's samples).
    threads : chunks simulated at once in threads of this process (default
        :func:`default_workers`, the usable CPU cores); ignored when ``backend`` is given.
    backend : :class:`vtolpc.verify.backends.ThreadBackend` or :class:`~vtolpc.verify.backends.DaskBackend`.
        Every chunk is one call of the same compiled shape, so the result does not depend on it.

    Returns
    -------
    VerifyResult or None
        The summary, or ``None`` when chunks remain.

    Raises
    ------
    ValueError
        Bad settings, or a resume onto a run with other settings (naming them); its subclass
        :class:`~vtolpc.verify.store.OutputDirectoryError` when ``out_dir`` is in use by another
        run, holds another run's results, or (``resume``) holds no run. Nothing is deleted then.
    """
    if not isinstance(plan, VerifyPlan):
        raise TypeError(
            f"run_verify takes a VerifyPlan (vtolpc.verify.plan_verify makes one), got {type(plan).__name__}."
        )
    out_dir = Path(out_dir)
    manifest = _manifest(plan)
    check_destination(out_dir, resume=resume, overwrite=overwrite)  # before the folder is created
    chunks = _Chunks(plan, out_dir)
    with RunLock(out_dir):
        _open_directory(out_dir, manifest, chunks.dirs.values(), resume=resume, overwrite=overwrite)
        missing = chunks.missing()
        total = len(plan.initial) * len(plan.controllers)
        done = total - sum(hi - lo for _, (lo, hi) in missing)
        if progress:
            progress(done, total)
        todo = missing if max_chunks is None else missing[: max(0, int(max_chunks))]
        if backend is None:
            backend = ThreadBackend(default_workers() if threads is None else max(1, int(threads)))
        for key, s in run_tasks(chunks.tasks(todo), chunks.shared(), backend):
            done += chunks.save(key, s)
            if progress:
                progress(done, total)
        if len(todo) < len(missing):
            return None
        metrics, ran = chunks.collect()
        return VerifyResult(_write_reports(out_dir, manifest, plan.initial, metrics, worst, ran, plan.seeds), out_dir)


class _Chunks:
    """The chunk files of a plan's run in ``out_dir``: which are missing, their tasks, their reading."""

    def __init__(self, plan: VerifyPlan, out_dir: Path):
        self.plan, self.out_dir = plan, out_dir
        names = list(plan.controllers)
        self.dirs = {name: out_dir / "chunks" / name if len(names) > 1 else out_dir / "chunks" for name in names}
        self.n = len(plan.initial)
        self.size = plan.config.chunk
        self.count = -(-self.n // self.size)

    def span(self, i: int) -> tuple[int, int]:
        return i * self.size, min(self.n, (i + 1) * self.size)

    def path(self, name: str, i: int) -> Path:
        return self.dirs[name] / f"chunk_{i:05d}.npz"

    def missing(self) -> list:
        """``((name, i), (lo, hi))`` of every chunk whose file is missing or fails its checksum."""
        return [
            ((name, i), self.span(i))
            for name in self.dirs
            for i in range(self.count)
            if load_chunk(self.path(name, i), *self.span(i)) is None
        ]

    def shared(self) -> dict:
        return {**{f"controller:{name}": c for name, c in self.plan.controllers.items()}, "plant": self.plan.plant}

    def tasks(self, todo) -> list[Task]:
        plan, ic, seeds = self.plan, self.plan.initial, self.plan.seeds
        R = ic.rotations()
        tasks = []
        for (name, i), (lo, hi) in todo:
            args = (
                ic.x[lo:hi],
                ic.v[lo:hi],
                R[lo:hi],
                ic.w[lo:hi],
                plan.config,
                plan.bounds,
                plan.perturbations,
                None if seeds is None else seeds[lo:hi],
            )
            tasks.append(Task((name, i), _simulate_chunk, (f"controller:{name}", "plant"), args))
        return tasks

    def save(self, key, arrays) -> int:
        """Write a finished chunk; the number of samples it holds."""
        name, i = key
        lo, hi = self.span(i)
        save_chunk(self.path(name, i), {"lo": np.asarray(lo), "hi": np.asarray(hi), **arrays})
        return hi - lo

    def collect(self) -> tuple[dict, dict]:
        """Every controller's per-sample metrics from the chunk files, and which engines ran them."""
        metrics = {}
        engines, notes = set(), set()
        for name in self.dirs:
            raw: dict = {}
            for i in range(self.count):
                arrays = load_chunk(self.path(name, i), *self.span(i))
                if arrays is None:
                    raise ValueError(
                        f"{self.path(name, i)} changed while the run held {self.out_dir / '.lock'}; run again with --resume."
                    )
                for k, a in arrays.items():
                    if k in ("engine", "engine_note"):
                        (engines if k == "engine" else notes).add(str(a))
                    elif k not in ("lo", "hi"):
                        raw.setdefault(k, []).append(a)
            raw = {k: np.concatenate(v) for k, v in raw.items()}
            if len(raw["bad_step"]) != self.n:
                raise ValueError(
                    f"{self.out_dir}: the chunk files of {name} hold {len(raw['bad_step'])} samples, expected {self.n}."
                )
            metrics[name] = per_sample(raw, self.plan.config)
        ran = {"engine_used": "+".join(sorted(engines)) or None}
        if notes - {""}:
            ran["engine_note"] = "; ".join(sorted(notes - {""}))
        return metrics, ran


def _manifest(plan: VerifyPlan) -> dict:
    """The run's settings as stored in ``manifest.json`` (what a resume must match)."""
    controllers, ic = plan.controllers, plan.initial
    manifest = {
        "version": SUMMARY_VERSION,
        **plan.describe,
        **plan.config.to_dict(),
        "samples": len(ic),
        "initial_sha256": ic.sha256(),
        "controllers": list(controllers),
        "controller_sha256": {name: _pytree_sha256(c) for name, c in controllers.items()},
        "plant_sha256": _pytree_sha256(plan.plant),
        "bounds": dataclasses.asdict(plan.bounds),
    }
    pert = plan.perturbations
    if pert.perturbed:
        manifest["perturbations"] = pert.describe()
        manifest["perturbation_seed"] = int(plan.seed)
        manifest["perturbations_sha256"] = _pytree_sha256(
            [pert.disturbance, pert.measurement, pert.actuator, pert.sensors, pert.estimator]
        )
    return manifest


def _open_directory(out_dir: Path, manifest: dict, chunk_dirs, *, resume: bool, overwrite: bool) -> None:
    """Make ``out_dir`` ready for this run (its lock held): on ``resume`` check that its manifest
    is this run's; otherwise (re)check that it holds no results, or clear them with ``overwrite``,
    and write the manifest. Temporary files of a killed run are removed."""
    check_contents(out_dir, resume=resume, overwrite=overwrite)  # again, now that the lock is held
    mpath = out_dir / MANIFEST
    if resume:
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot resume: {mpath} is unreadable ({exc}).") from None
        canonical = json.loads(json.dumps(manifest))
        if old != canonical:
            diff = sorted(k for k in set(old) | set(canonical) if old.get(k) != canonical.get(k))
            raise ValueError(f"cannot resume: {out_dir} holds a run with other settings ({', '.join(diff)}).")
    remove_stale_temporaries(out_dir)
    if overwrite:
        clear_results(out_dir)
    for d in chunk_dirs:
        d.mkdir(parents=True, exist_ok=True)
    if not resume:
        text = json.dumps(manifest, indent=2) + "\n"
        write_atomic(mpath, lambda p: p.write_text(text))


def _write_reports(out_dir: Path, manifest: dict, ic, metrics: dict, worst: int, ran: dict, seeds) -> dict:
    """``summary.json`` and ``samples.csv`` (per controller and, with several, the comparison files);
    the top-level summary."""
    names = list(metrics)
    if len(names) == 1:
        return write_report(out_dir, manifest, ic, metrics[names[0]], worst, extra=ran, seeds=seeds)
    summaries = {}
    for name, d in report_dirs(out_dir, names).items():
        d.mkdir(exist_ok=True)
        summaries[name] = write_report(
            d, {**manifest, "controller": name}, ic, metrics[name], worst, extra=ran, seeds=seeds
        )
    table = comparison(names, metrics, summaries, ic)
    summary = write_report(
        out_dir,
        {**manifest, "controller": names[0]},
        ic,
        metrics[names[0]],
        worst,
        extra={**ran, "comparison": table},
        seeds=seeds,
    )
    write_comparison(out_dir, table)
    return summary

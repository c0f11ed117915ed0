"""The convergence figure of ``vtolpc tune``: loss against wall time, gradient run and CMA-ES."""

from __future__ import annotations

import pathlib

from matplotlib.figure import Figure

__all__ = ["plot_convergence"]


def plot_convergence(history: list[dict], path, baseline: list[dict] | None = None) -> pathlib.Path:
    """Loss (log scale) against wall time: Adam's minibatch loss at every step, its loss on all
    training samples where evaluated, and CMA-ES's best candidate of each generation (its
    minibatch), so both are seen against the same clock."""
    path = pathlib.Path(path)
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.plot([r["wall_s"] for r in history], [r["loss"] for r in history], color="C0", lw=1.0, label="Adam, minibatch")
    full = [r for r in history if "full_loss" in r]
    ax.plot(
        [r["wall_s"] for r in full], [r["full_loss"] for r in full], "o-", color="C0", ms=4, label="Adam, all samples"
    )
    if baseline:
        ax.plot(
            [r["wall_s"] for r in baseline],
            [r["best_loss"] for r in baseline],
            color="C1",
            lw=1.0,
            label="CMA-ES, best of generation (minibatch)",
        )
    ax.set_yscale("log")
    ax.set_xlabel("wall time, s")
    ax.set_ylabel("penalised loss (start = 1)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120)
    return path

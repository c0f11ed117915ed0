"""``vtolpc figure3``: the paper's Fig. 3 (Sec. VII), simulated and plotted (and, with
``--animate``, its two cases flown side by side in ``figure3.gif``).

The numerical modules are imported inside the function (the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors
from vtolpc.cli.meta import run_meta
from vtolpc.cli.output import progress_bar

__all__ = ["figure3", "ANIMATED_CASES"]

ANIMATED_CASES = ("Case 1 (upright)", "Case 2 (upside-down)")
"""The columns of Fig. 3 that ``--animate`` flies side by side: the paper's two cases."""

_FPS, _SPEED = 15.0, 3.0  # the animation: a 45 s run in 15 s of video, 225 frames


def _formats(values: list[str] | None, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """The image formats of repeated and/or comma-separated ``--format`` values (deduplicated)."""
    fmts = []
    for item in values or ["png"]:
        for f in item.split(","):
            f = f.strip().lower().lstrip(".")
            if f not in allowed:
                raise CLIError(f"--format must be one of {', '.join(allowed)}, got {f!r}.")
            if f not in fmts:
                fmts.append(f)
    return tuple(fmts)


@reports_errors
def figure3(
    out_dir: options.out_dir("the figures") = Path("figures"),
    formats: Annotated[
        list[str] | None,
        typer.Option(
            "--format",
            help="Image format: png, pdf or svg; repeat (or separate by commas) for several. Default: png.",
            show_default=False,
        ),
    ] = None,
    seed: options.seed("the disturbed case's noise") = 0,
    animate: Annotated[
        bool,
        typer.Option(
            "--animate", help="Also write DIR/figure3.gif: the paper's two cases flown side by side (3x real time)."
        ),
    ] = False,
    quiet: options.Quiet = False,
):
    """Reproduce the paper's Fig. 3: simulate case 1, case 1 disturbed and case 2 (continuous, dt = 1 ms) and plot them.

    Prints the paths of the files written.
    """
    fmts = _formats(formats, checks.figure_formats())
    checks.check_out_dir(out_dir)

    import vtolpc.plots.trajectory as plots
    from vtolpc.cache import enable_compilation_cache
    from vtolpc.cli.config import FIGURE3_CASES, figure3_runs
    from vtolpc.sim.simulate import SimulationDiverged

    enable_compilation_cache()

    def meta(sc, ctl, bar):
        bar.begin(sc.name)  # called before each case is flown
        return run_meta(sc.replace(timing=checks.timing(sc.t_final, 1e-3, "continuous", None)), ctl)

    try:
        with progress_bar("figure3", len(FIGURE3_CASES), quiet=quiet) as bar:
            trajectories = figure3_runs(seed, meta=lambda sc, ctl: meta(sc, ctl, bar))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    except SimulationDiverged as exc:
        raise CLIError(str(exc), EXIT_FAILED) from None
    try:
        paths = plots.write_figure3(trajectories, out_dir, formats=fmts)
        if animate:
            paths.append(_animation(trajectories, out_dir / "figure3.gif", quiet))
    except OSError as exc:
        raise CLIError(f"could not write the figures to {str(out_dir)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    for p in paths:
        typer.echo(str(p))


def _animation(trajectories: dict, path: Path, quiet: bool) -> Path:
    """``figure3.gif``: the runs of :data:`ANIMATED_CASES` side by side, with a progress bar over the frames."""
    from vtolpc.plots.animate import animate_side_by_side

    with progress_bar(f"animate {path.name}", 0, quiet=quiet) as bar:
        return animate_side_by_side(
            {label: trajectories[label] for label in ANIMATED_CASES},
            path,
            title="Fig. 3: case 1 (upright) and case 2 (upside-down)",
            progress=bar.update,
            fps=_FPS,
            speed=_SPEED,
        )

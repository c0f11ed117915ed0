"""``vtolpc animate``: a saved run (``simulate --out RUN.npz``) as a GIF or MP4 of the flying vehicle.

The numerical modules (Matplotlib, the trajectory reader) are imported inside the function, not at
the top: building the command line must not import them (the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors
from vtolpc.cli.output import progress_bar

__all__ = ["animate"]


@reports_errors
def animate(
    run: Annotated[
        Path,
        typer.Argument(
            metavar="RUN.npz", help="A run saved by `vtolpc simulate ... --out RUN.npz`.", show_default=False
        ),
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="The animation: FILE.gif (Pillow) or FILE.mp4 (needs ffmpeg).", show_default=False),
    ],
    fps: Annotated[float, typer.Option("--fps", help="Frames per second of video.")] = 25.0,
    speed: Annotated[
        float, typer.Option("--speed", help="Seconds of run per second of video (3 plays a 45 s run in 15 s).")
    ] = 1.0,
    quiet: options.Quiet = False,
):
    """Animate a saved run: the vehicle (arms, rotors, body axes, thrust) along its path, with the target and a trail.

    The vertical axis is the altitude -z (e3 points down). Prints the path written.
    """
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise CLIError(f"--out {str(out)!r}: unknown animation type {out.suffix or '(none)'!r}; use .gif or .mp4.")
    checks.check_writable(out, "--out")
    if run.suffix != ".npz":
        raise CLIError(
            f"RUN {str(run)!r} is not a .npz file; save a run with `vtolpc simulate SCENARIO --out RUN.npz`."
        )
    if not run.is_file():
        raise CLIError(f"RUN {str(run)!r} does not exist; save a run with `vtolpc simulate SCENARIO --out RUN.npz`.")

    from vtolpc.plots.animate import animate as write_animation
    from vtolpc.sim.trajectory import Trajectory

    try:
        trajectory = Trajectory.load(run)
    except (OSError, KeyError, ValueError) as exc:
        raise CLIError(f"RUN {str(run)!r} is not a run saved by `vtolpc simulate --out`: {exc}") from None
    try:
        with progress_bar(f"animate {out.name}", 0, quiet=quiet) as bar:
            path = write_animation(trajectory, out, fps=fps, speed=speed, progress=bar.update)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    except OSError as exc:
        raise CLIError(f"could not write {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    typer.echo(str(path))

"""The options shared by several commands, declared once.

Each is a ``typing.Annotated[type, typer.Option(...)]`` alias used as a parameter's annotation
(``engine: options.Engine = "auto"``); the default stays in the command's signature, where Typer
shows it. Where the default is not a value (``None``: "the scenario's", "all", ...) the alias comes
from a function taking ``omitted``, the text saying what leaving the option out means; where the
help depends on what the command does with the option, the function takes that text too. This
module imports only Typer (the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli.laws import law_choices

__all__ = [
    "t_final",
    "Dt",
    "dt",
    "control",
    "control_rate",
    "seed",
    "out",
    "out_dir",
    "Engine",
    "scenario_argument",
    "controllers",
    "Mass",
    "NominalMass",
    "pmpc",
    "saturation",
    "initial",
    "plots",
    "Quiet",
]


def _help(text: str, omitted: str | None) -> dict:
    """``typer.Option`` keywords: ``text``, and what leaving the option out means (when given)."""
    if omitted is None:
        return {"help": text}
    return {"help": f"{text} Default: {omitted}.", "show_default": False}


def t_final(omitted: str | None = None, *, hidden: bool = False):
    """``--t-final SECONDS``: the simulated duration."""
    text = "Simulated duration, s (> 0, a whole number of steps)."
    return Annotated[float | None, typer.Option("--t-final", hidden=hidden, **_help(text, omitted))]


def dt(omitted: str | None = None):
    """``--dt SECONDS``: the plant's integration step."""
    return Annotated[float | None, typer.Option("--dt", **_help("Plant integration step, s (> 0).", omitted))]


Dt = dt()
"""``--dt`` with its default value in the signature."""


def control(omitted: str | None = None):
    """``--control continuous|digital``."""
    text = "'continuous' (feedback at every RK stage) or 'digital' (sampled, zero-order hold)."
    return Annotated[str | None, typer.Option("--control", **_help(text, omitted))]


def control_rate(omitted: str | None = None):
    """``--control-rate HZ``: the sample rate of digital control."""
    text = "Controller rate in Hz for --control digital; --dt must divide its period."
    return Annotated[float | None, typer.Option("--control-rate", **_help(text, omitted))]


def seed(of: str, omitted: str | None = None):
    """``--seed N``; ``of`` names what it seeds."""
    text = f"Seed of {of}; an integer in [0, 2**32)."
    return Annotated[int | None, typer.Option("--seed", **_help(text, omitted))]


def out(what: str):
    """``--out PATH``; ``what`` says what is written there."""
    return Annotated[Path | None, typer.Option("--out", help=what)]


def out_dir(files: str):
    """``--out-dir DIR``; ``files`` lists what is written in it."""
    return Annotated[Path, typer.Option("--out-dir", help=f"Directory for {files} (created if missing).")]


Engine = Annotated[
    str,
    typer.Option(
        "--engine",
        help="What runs the loop: 'native' (the traced loop body compiled to SIMD C++, several times faster; "
        "needs a C++ compiler; runs without random perturbations), 'xla' (JAX's lax.scan), or 'auto' (native "
        "where it can run, else xla). The saved metadata says which ran.",
    ),
]


def scenario_argument(extra: str = "", *, optional: bool = True):
    """The ``SCENARIO`` argument (``[SCENARIO]`` when ``optional``); ``extra`` ends its help."""
    return Annotated[
        str | None,
        typer.Argument(
            metavar="[SCENARIO]" if optional else "SCENARIO",
            help=f"Scenario name (see `vtolpc scenarios`){extra}.",
        ),
    ]


def controllers(extra: str, omitted: str, *names: str):
    """``--controller NAME`` (repeatable; also spelled ``names``); ``extra`` follows the first sentence."""
    text = f"Controller name (see `vtolpc controllers`){extra}; repeat for several."
    return Annotated[list[str] | None, typer.Option("--controller", *names, **_help(text, omitted))]


Mass = Annotated[
    float | None,
    typer.Option("--mass", help="The plant's true mass, kg (> 0). Default: the scenario's.", show_default=False),
]

NominalMass = Annotated[
    float | None,
    typer.Option(
        "--nominal-mass",
        help="The controller's nominal mass, kg (> 0); the plant keeps its true mass. Default: the scenario's nominal.",
        show_default=False,
    ),
]


def pmpc(many: bool, omitted: str):
    """``--pmpc LAW``: one position law, or (``many``) several, repeated or separated by commas."""
    if many:
        text = f"Position law to compare: {law_choices()}; repeat (or separate by commas) for several."
        return Annotated[list[str] | None, typer.Option("--pmpc", **_help(text, omitted))]
    return Annotated[str | None, typer.Option("--pmpc", **_help(f"Position law: {law_choices()}.", omitted))]


def saturation(omitted: str | None = None):
    """``--saturation NAME`` of the position law."""
    return Annotated[
        str | None,
        typer.Option("--saturation", **_help("Saturation of the position law: tanh or linear-zone.", omitted)),
    ]


def initial(use: str):
    """``--initial FILE.csv`` of initial conditions; ``use`` says what the command does with it."""
    text = f"CSV of initial conditions x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz (e.g. the samples.csv of `vtolpc verify`): {use}."
    return Annotated[Path | None, typer.Option("--initial", help=text, show_default=False)]


def plots(what: str):
    """``--plots/--no-plots``; ``what`` names the figures."""
    return Annotated[bool, typer.Option("--plots/--no-plots", help=f"Write {what}.")]


Quiet = Annotated[
    bool,
    typer.Option(
        "--quiet",
        "-q",
        help="No progress bar on stderr (it is shown only when stderr is a terminal, with the elapsed time and an ETA).",
    ),
]
"""``--quiet``: no progress bar (:func:`vtolpc.cli.output.progress_bar`)."""

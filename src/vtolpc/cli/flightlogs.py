"""``vtolpc replay`` and ``vtolpc refly``: a real flight log through a controller, open loop and in simulation.

The numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors, warn

__all__ = ["replay_command", "refly_command"]

LogArgument = Annotated[Path, typer.Argument(metavar="LOG", help="A Crazyflie SD-card log or a PX4 ULog (.ulg) file.")]
Info = Annotated[
    Path | None,
    typer.Option(
        "--info", help="The flight's info file (Lee gains and mass, key: value lines); needed by lee-firmware."
    ),
]
Controller = Annotated[
    str,
    typer.Option(
        "--controller",
        help="lee-firmware (the Crazyflie firmware's Lee controller), crazyflie-paper (the paper's modules "
        "scaled to the Crazyflie) or any name of `vtolpc controllers` (its set-point law on the tracking error).",
    ),
]
Mass = Annotated[
    float | None,
    typer.Option("--mass", help="Vehicle mass, kg (> 0). Default: the info file's, else 0.034.", show_default=False),
]
Plot = Annotated[bool, typer.Option("--plot/--no-plot", help="Write the figure (PNG) next to the table.")]


class _Inputs:
    """The log, its info, the vehicle and the controller of one command."""

    def __init__(self, path: Path, info: Path | None, name: str, mass: float | None, command: str):
        from vtolpc.control.registry import UnknownController
        from vtolpc.flightlogs.controllers import log_controller, log_controller_names
        from vtolpc.flightlogs.errors import FlightLogError
        from vtolpc.flightlogs.info import lee_gains
        from vtolpc.flightlogs.load import load_flight_log
        from vtolpc.flightlogs.setpoints import setpoint_reference
        from vtolpc.model.presets import crazyflie_mixer, crazyflie_vehicle

        if name not in log_controller_names():
            raise CLIError(f"--controller {name!r} is not known; use one of {', '.join(log_controller_names())}.")
        if mass is not None and not (mass > 0 and mass < float("inf")):
            raise CLIError(f"--mass must be a finite mass > 0 kg, got {mass:g}.")
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                self.log = load_flight_log(path)
            for w in caught:
                warn(str(w.message))
            self.gains = None if info is None else lee_gains(info)
            self.log.require("state", "setpoint", command=f"vtolpc {command}")
            self.reference = setpoint_reference(self.log)
            m = mass if mass is not None else (self.gains.mass if self.gains is not None else None)
            self.vehicle = crazyflie_vehicle(m)
            self.mixer = crazyflie_mixer()
            self.controller = log_controller(name, self.vehicle, self.reference, self.gains)
        except (FlightLogError, UnknownController) as exc:
            raise CLIError(str(exc)) from None
        self.name = name


def _write_csv(path: Path, header: list[str], columns) -> None:
    try:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for row in zip(*columns):
                w.writerow([f"{float(v):.9g}" for v in row])
    except OSError as exc:
        raise CLIError(f"cannot write {str(path)!r}: {exc.strerror or exc}.", EXIT_FAILED) from None


@reports_errors
def replay_command(
    log: LogArgument,
    controller: Controller = "lee-firmware",
    info: Info = None,
    mass: Mass = None,
    out_dir: options.out_dir("the table (CSV) and the figure") = Path("."),
    plot: Plot = True,
):
    """Replay a flight log through a controller: at every logged sample, what it commands on the logged state.

    Open loop: the log is not changed; the controller's own states (integrals, the time along the set point) are propagated along the log. Writes LOG-CONTROLLER-replay.csv (its thrust, torques and desired attitude next to the firmware's) and a figure with the actuator limits. With lee-firmware it also fits what the log does not hold (the firmware's integrals at the first sample and its mass) and prints the RMS differences from the logged commands. A CRC mismatch is a warning. Exits 2 on bad input (a damaged or unknown file, missing variables or gains).
    """
    import numpy as np

    from vtolpc.flightlogs.firmware import reproduction
    from vtolpc.flightlogs.replay import replay
    from vtolpc.geometry.rotations import rpy_from_rotation

    inputs = _Inputs(log, info, controller, mass, "replay")
    checks.check_out_dir(out_dir)
    flight = inputs.log
    if controller == "lee-firmware" and flight.has("commands"):
        rep, result = reproduction(flight, inputs.controller)
        cal = rep.calibration
        typer.echo(
            f"{flight.name}: thrust RMS difference {100 * rep.thrust_rms:.2f} % of hover "
            f"({100 * rep.thrust_rms_info:.2f} % with the info mass and integrals from zero); fitted mass "
            f"{1e3 * cal.mass:.1f} g (info {1e3 * rep.info_mass:.1f} g), i_p0 = {np.round(cal.i_p0, 4).tolist()} m s, "
            f"i_R0 = {np.round(cal.i_R0, 4).tolist()} rad s"
        )
        typer.echo(
            f"{flight.name}: torque RMS difference {np.round(1e6 * rep.torque_rms, 1).tolist()} uN m "
            f"(logged torque RMS {np.round(1e6 * rep.torque_scale, 1).tolist()} uN m)"
        )
    else:
        result = replay(flight, inputs.controller)
        if flight.thrust is not None:
            diff = np.sqrt(np.mean((result.thrust - flight.thrust) ** 2)) / (float(inputs.vehicle.mass) * 9.81)
            typer.echo(f"{flight.name}: thrust RMS difference from the logged one {100 * diff:.2f} % of hover")
    stem = f"{Path(flight.name).stem}-{controller}-replay"
    rpy = np.asarray(rpy_from_rotation(result.Rr))
    nan = np.full(len(flight), np.nan)
    logged_rpy = np.asarray(rpy_from_rotation(flight.R_cmd)) if flight.R_cmd is not None else np.stack([nan] * 3, -1)
    thrust_log = flight.thrust if flight.thrust is not None else nan
    torque_log = flight.torque if flight.torque is not None else np.stack([nan] * 3, -1)
    header = ["t", "thrust", "thrust_logged"]
    header += [f"torque_{a}" for a in "xyz"] + [f"torque_{a}_logged" for a in "xyz"]
    header += [f"{a}_desired" for a in ("roll", "pitch", "yaw")] + [
        f"{a}_desired_logged" for a in ("roll", "pitch", "yaw")
    ]
    columns = [result.t, result.thrust, thrust_log, *result.torque.T, *torque_log.T, *rpy.T, *logged_rpy.T]
    table = out_dir / f"{stem}.csv"
    _write_csv(table, header, columns)
    typer.echo(f"wrote {table}")
    if plot:
        from vtolpc.plots.flightlogs import replay_figure, save_figure

        path = save_figure(replay_figure(flight, result, controller, inputs.mixer), out_dir / f"{stem}.png")
        typer.echo(f"wrote {path}")


@reports_errors
def refly_command(
    log: LogArgument,
    controller: Controller = "lee-firmware",
    info: Info = None,
    mass: Mass = None,
    t_final: options.t_final("the log's duration") = None,
    engine: options.Engine = "auto",
    out_dir: options.out_dir("the table (CSV) and the figure") = Path("."),
    plot: Plot = True,
):
    """Fly a log's set-point trajectory again in simulation, from its first state, and compare with the real flight.

    The Crazyflie 2.1 model (the mass of the info file or --mass; inertia, rotor limits and lag: docs/how-to/flight-logs.md), the controller digital at 500 Hz (the firmware's rate), plant step 1 ms. Prints the RMS and the largest distance between the simulated position and the motion-capture one (else the on-board estimate) and writes LOG-CONTROLLER-refly.csv and a figure. Exits 2 on bad input and 1 if the simulation diverges.
    """
    from vtolpc.flightlogs.refly import refly
    from vtolpc.sim.simulate import SimulationDiverged

    inputs = _Inputs(log, info, controller, mass, "refly")
    checks.check_out_dir(out_dir)
    checks.engine_choice(engine)
    if t_final is not None and not (t_final > 0 and t_final < float("inf")):
        raise CLIError(f"--t-final must be a finite number of seconds > 0, got {t_final:g}.")
    flight = inputs.log
    try:  # the controller's integrals start from zero: see docs/how-to/flight-logs.md, "Re-fly"
        result = refly(flight, inputs.controller, inputs.vehicle, inputs.mixer, t_final=t_final, engine=engine)
    except SimulationDiverged as exc:
        raise CLIError(f"the re-flown {flight.name} diverged: {exc}", EXIT_FAILED) from None
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    typer.echo(
        f"{flight.name}: {controller} re-flown for {result.t[-1]:.2f} s against the {result.real_source}: "
        f"position RMS {1e3 * result.rms:.1f} mm, max {1e3 * result.max:.1f} mm"
    )
    stem = f"{Path(flight.name).stem}-{controller}-refly"
    table = out_dir / f"{stem}.csv"
    header = ["t", *(f"{a}_sim" for a in "xyz"), *(f"{a}_real" for a in "xyz")]
    _write_csv(table, header, [result.t, *result.x_sim.T, *result.x_real.T])
    typer.echo(f"wrote {table}")
    if plot:
        from vtolpc.plots.flightlogs import refly_figure, save_figure

        path = save_figure(refly_figure(flight, result, controller), out_dir / f"{stem}.png")
        typer.echo(f"wrote {path}")

"""``vtolpc compare-laws``: the position laws eq. (9), (10), (11) side by side on one scenario.

The numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

import math
from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, one_line, reports_errors
from vtolpc.cli.laws import build_controller, build_law, law_label, law_names, saturation_choice, with_masses
from vtolpc.cli.output import print_table, progress_bar

__all__ = ["compare_laws"]

# Columns of laws.csv: (header, key of a compare_position_laws row). Numbers are written at full
# precision (repr), so they read back as the very floats computed; an empty cell is None (no
# settling time within the run, no hover equilibrium, or a diverged run).
_LAW_CSV_COLUMNS = (
    ("law", "law"),
    ("pmpc_class", "pmpc_class"),
    ("saturation", "saturation"),
    ("status", "status"),
    ("final_error_m", "final_error"),
    ("settle_time_s", "settle_time"),
    ("peak_thrust_N", "peak_thrust"),
    ("peak_tilt_deg", "peak_tilt_deg"),
    ("final_attitude_error_deg", "final_attitude_error_deg"),
    ("predicted_offset_m", "predicted_offset"),
    ("holds_hover", "holds_hover"),
    ("mass_ratio", "mass_ratio"),
)


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _band(tolerance: float) -> str:
    return f"{tolerance * 100:g} cm" if tolerance < 1 else f"{tolerance:g} m"


def _law_cells(row: dict) -> list[str]:
    """The human-readable cells of one law (Rich table and laws.md)."""
    hover = {True: "yes", False: "no", None: "n/a"}[row["holds_hover"]]
    offset = "none" if row["predicted_offset"] is None else f"{row['predicted_offset']:.3g}"
    if row["status"] != "ok":
        at = row.get("diverged_at")
        return [
            law_label(row["law"]),
            "diverged" if at is None else f"diverged at t = {at:g} s",
            "-",
            "-",
            "-",
            offset,
            hover,
        ]
    t_in = row["settle_time"]
    return [
        law_label(row["law"]),
        f"{row['final_error']:.3e}",
        "never" if t_in is None else f"{t_in:.3f}",
        f"{row['peak_thrust']:.4g}",
        f"{row['peak_tilt_deg']:.4g}",
        offset,
        hover,
    ]


def _failure(row: dict) -> str:
    """The reason a law has no numbers (its status without the 'diverged: ' prefix)."""
    status = row["status"]
    return status[len("diverged: ") :] if status.startswith("diverged: ") else status


def _law_headers(tolerance: float) -> list[str]:
    return [
        "law",
        "final |x - x*| (m)",
        f"within {_band(tolerance)} from (s)",
        "peak thrust (N)",
        "peak tilt (deg)",
        "predicted offset (m)",
        "holds hover",
    ]


def _laws_markdown(rows, sc, cfg, saturation: str, tolerance: float) -> str:
    nominal = sc.nominal_vehicle
    m, mh = float(sc.vehicle.mass), float(nominal.mass)
    head = _law_headers(tolerance)
    lines = [
        f"# Position laws on `{sc.name}`",
        "",
        f"Plant mass {m:g} kg, controller's nominal mass {mh:g} kg (m/m_nominal = {m / mh:.4g}); "
        f"{saturation} saturation; {cfg.t_final:g} s, dt = {cfg.dt:g} s, continuous control; "
        f"settling band {tolerance:g} m. Predicted offset and holds hover: the law's hover analysis "
        "(`hover_equilibrium`) for this mass ratio.",
        "",
        "| " + " | ".join(h.replace("|", "\\|") for h in head) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|",
    ]
    lines += ["| " + " | ".join(_law_cells(r)) + " |" for r in rows]
    notes = [f"- {r['law']}: {_failure(r)}" for r in rows if r["status"] != "ok"]
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n"


def _write_laws_csv(path: Path, rows, sc, tolerance: float) -> None:
    import csv

    nominal = sc.nominal_vehicle
    extra = {
        "plant_mass_kg": float(sc.vehicle.mass),
        "nominal_mass_kg": float(nominal.mass),
        "tolerance_m": float(tolerance),
    }
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([h for h, _ in _LAW_CSV_COLUMNS] + list(extra))
        for r in rows:
            w.writerow([_csv_cell(r[k]) for _, k in _LAW_CSV_COLUMNS] + [_csv_cell(v) for v in extra.values()])


def _table(rows, sc, cfg, sat: str, tolerance: float):
    from rich.table import Table

    nominal = sc.nominal_vehicle
    ratio = float(sc.vehicle.mass) / float(nominal.mass)
    table = Table(
        title=(
            f"vtolpc compare-laws {sc.name}: m = {float(sc.vehicle.mass):g} kg, m_nominal = {float(nominal.mass):g} kg "
            f"(ratio {ratio:.4g}), {sat} saturation, {cfg.t_final:g} s, dt = {cfg.dt:g} s"
        ),
        title_justify="left",
    )
    for i, h in enumerate(_law_headers(tolerance)):
        table.add_column(h, justify="left" if i == 0 else "right", no_wrap=i == 0)
    for r in rows:
        table.add_row(*_law_cells(r))
    return table


@reports_errors
def compare_laws(
    scenario: options.scenario_argument(optional=False) = "mass-mismatch",
    pmpc: options.pmpc(True, "all three") = None,
    saturation: options.saturation() = "tanh",
    mass: options.Mass = None,
    nominal_mass: options.NominalMass = None,
    t_final: options.t_final("the scenario's (60 s for mass-mismatch)") = None,
    dt: options.Dt = 0.01,
    out_dir: options.out_dir("laws.csv, laws.md and position_error.png") = Path("laws"),
    tolerance: Annotated[
        float, typer.Option("--tolerance", help="Settling band for the 'within' column, m (> 0).")
    ] = 0.01,
    quiet: options.Quiet = False,
):
    """Compare position laws on one scenario (default: mass-mismatch, a 10 % mass error).

    Simulates the scenario once per law (continuous control, the same extraction eq. 12 and attitude stabiliser eq. 13) and prints, per law: the final |x - x*|, the time after which it stays within --tolerance ("never" if it is outside at the end), the peak thrust, the peak tilt, and the steady offset predicted by the law's hover analysis with whether an equilibrium exists. Writes the same numbers to DIR/laws.csv (full precision; an empty cell means none) and DIR/laws.md, and the errors over time to DIR/position_error.png. A law whose simulation diverges is reported as such in its row. Exits 2 on bad input (checked before simulating) and 1 if an output file cannot be written.
    """
    import vtolpc.analysis.laws as laws
    from vtolpc.cache import enable_compilation_cache
    from vtolpc.control.registry import PMPC_LAWS
    from vtolpc.plots.position_laws import plot_position_error_overlay
    from vtolpc.sim.simulate import SimulationDiverged

    sc = checks.scenario(scenario)
    names = law_names(pmpc, default=list(PMPC_LAWS))
    sat = saturation_choice(saturation)
    sc = with_masses(sc, mass, nominal_mass)
    cfg = checks.timing(sc.t_final if t_final is None else t_final, dt, "continuous", None)
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise CLIError(f"--tolerance must be a finite distance > 0 (m), got {tolerance:g}.")
    built = {}
    for name in names:
        built[name] = build_law(name, sat)
        build_controller(sc, built[name], f"--pmpc {name} --saturation {sat}")
    checks.check_out_dir(out_dir)
    paths = {k: out_dir / f for k, f in (("csv", "laws.csv"), ("md", "laws.md"), ("png", "position_error.png"))}
    for p in paths.values():
        checks.check_writable(p, "--out-dir")

    enable_compilation_cache()
    trajectories = {}
    with progress_bar(
        f"compare-laws on {sc.name} ({cfg.t_final:g} s, dt = {cfg.dt:g} s)", len(names), quiet=quiet
    ) as bar:
        for name in names:
            bar.begin(law_label(name))
            trajectories.update(laws.simulate_position_laws(sc, {name: built[name]}, timing=cfg))
    rows = laws.compare_position_laws(sc, built, tolerance=tolerance, trajectories=trajectories)
    rows = [{**r, "saturation": sat} for r in rows]  # the --saturation name (pmpc_class names the law's class)
    for r in rows:
        run = trajectories[r["law"]]
        if isinstance(run, SimulationDiverged):
            r["diverged_at"] = float(run.time)

    try:
        _write_laws_csv(paths["csv"], rows, sc, tolerance)
        paths["md"].write_text(_laws_markdown(rows, sc, cfg, sat, tolerance))
    except OSError as exc:
        raise CLIError(f"could not write to --out-dir {str(out_dir)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    nominal = sc.nominal_vehicle
    try:
        plot_position_error_overlay(
            {law_label(k): v for k, v in trajectories.items()},
            paths["png"],
            tolerance=tolerance,
            title=f"{sc.name}: m/m_nominal = {float(sc.vehicle.mass) / float(nominal.mass):.4g}, {sat} saturation",
        )
    except ImportError as exc:
        raise CLIError(f"plotting is not available: {exc}", EXIT_FAILED) from None
    except OSError as exc:
        raise CLIError(f"could not write {str(paths['png'])!r}: {exc.strerror or exc}", EXIT_FAILED) from None

    print_table(_table(rows, sc, cfg, sat, tolerance), 150)  # keep the rows whole in pipes and logs
    for r in rows:
        if r["status"] != "ok":
            typer.echo(f"{r['law']}: {one_line(_failure(r))}")
    for p in paths.values():
        typer.echo(f"wrote {p}")

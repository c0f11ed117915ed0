"""Compare controllers across scenarios: module compositions of the paper's class and baselines.

:data:`vtolpc.CONTROLLERS` (:mod:`vtolpc.control.registry`) names the controllers:
:class:`~vtolpc.PositionController` compositions (eq. 6) that differ from the paper's
(eq. 9 + 12 + 13) in one module each, so a row of the table isolates one module, and baselines,
complete controllers from outside the architecture (:mod:`vtolpc.control.baselines`);
:func:`build_comparison_controller` builds one for a scenario's nominal vehicle and target.

:func:`compare` flies every controller on every scenario with :func:`vtolpc.simulate` and
returns one row of :func:`comparison_metrics` per run; :func:`write_comparison` writes
``table.md``, ``table.csv`` and one overlay figure per scenario.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import pathlib
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from vtolpc.analysis.metrics import peak_tilt_deg, settling_time
from vtolpc.control import (
    CONTROLLERS,
    AbstractController,
    build_controller,
    controller_kind,
    controller_spec,
)
from vtolpc.control.registry import ReferenceNotSupported
from vtolpc.scenarios import Scenario, get_scenario
from vtolpc.sim.simulate import SimulationDiverged, simulate
from vtolpc.sim.trajectory import Trajectory
from vtolpc.validation import check_seed

__all__ = [
    "build_comparison_controller",
    "comparison_metrics",
    "scenario_simulation_kwargs",
    "compare",
    "ComparisonResult",
    "write_comparison",
    "comparison_table",
    "METRIC_COLUMNS",
]


def build_comparison_controller(name: str, scenario: Scenario | str) -> AbstractController:
    """The controller registered as ``name`` (:data:`vtolpc.CONTROLLERS`), built for ``scenario``:
    for its nominal vehicle (the plant's if it has none) and its target, or tracking its
    reference, or following it as a path (a baseline then raises :class:`~vtolpc.control.registry.ReferenceNotSupported`)."""
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    return build_controller(name, sc.nominal or sc.vehicle, sc.target, sc.reference, sc.path_speed)


# ----------------------------------------------------------------------------- metrics
METRIC_COLUMNS = (
    ("t_5cm_s", "t(5 cm) s"),
    ("t_1cm_s", "t(1 cm) s"),
    ("overshoot_m", "overshoot m"),
    ("peak_tilt_deg", "peak tilt deg"),
    ("peak_thrust_N", "peak u N"),
    ("min_thrust_N", "min u N"),
    ("peak_torque_Nm", "peak |tau| N m"),
    ("effort_tau2", "int |tau|^2 dt"),
    ("max_fall_m", "max fall m"),
    ("final_error_m", "final |x-x*| m"),
    ("final_attitude_error_deg", "final att. err deg"),
    ("rms_error_m", "RMS |x-x*| after m"),
    ("max_error_m", "max |x-x*| after m"),
    ("converged", "converged"),
)
"""``(key, header)`` of the per-run metrics, in table order."""

CONVERGED_POSITION = 0.01  # m
CONVERGED_ATTITUDE = 1.0  # deg


def comparison_metrics(traj: Trajectory) -> dict:
    """The numbers of one run (:data:`METRIC_COLUMNS`).

    * ``t_5cm_s``, ``t_1cm_s``: time after which ``|x - x*|`` stays within 5 cm / 1 cm
      (:func:`vtolpc.settling_time`; ``None`` if it is outside at the end);
    * ``overshoot_m``: how far the vehicle goes past the set point, ``max_t max(0, -(x - x*) . d0)``
      with ``d0`` the unit initial error; if it starts at the set point, ``max_t |x - x*|``;
    * ``peak_tilt_deg``: max angle between ``b3`` and ``e3``;
    * ``peak_thrust_N``, ``min_thrust_N``: max and min of ``u`` (a negative minimum means the
      controller asked for negative thrust);
    * ``peak_torque_Nm``: max ``|tau|``;
    * ``effort_tau2``: ``int |tau|^2 dt`` (N^2 m^2 s) as the left Riemann sum over the samples
      (exact for the zero-order-held input of the digital mode);
    * ``max_fall_m``: ``max(0, max_t z - max(z(0), z*))``, e3 down: how far the vehicle dropped
      below both its start and its target;
    * ``final_error_m``, ``final_attitude_error_deg``: at the end;
    * ``rms_error_m``, ``max_error_m``: RMS and maximum of ``|x - x*|`` after the transient, from
      ``t_5cm_s`` on (``None`` if it never stays within 5 cm): for a tracking run, the tracking
      error once the vehicle is on the reference;
    * ``converged``: final errors within 1 cm and 1 deg.

    A tracking run (``diagnostics['x_ref']``) measures every error against the reference:
    ``x* = x*(t)`` and the attitude error of eq. (8) (:meth:`Trajectory.attitude_error_deg`).
    """
    t = np.asarray(traj.t)
    x_star = np.asarray(traj.meta.get("target", {}).get("position", np.zeros(3)), dtype=float)
    err = traj.position_error()
    att = traj.attitude_error_deg()
    e = traj.x - np.asarray(traj.diagnostics.get("x_ref", x_star), dtype=float)
    t_5cm = settling_time(t, err, 0.05)
    after = err[t >= t_5cm] if t_5cm is not None else None
    e0 = e[0]
    n0 = float(np.linalg.norm(e0))
    if n0 > 0:
        overshoot = float(max(0.0, np.max(-(e @ (e0 / n0)))))
    else:
        overshoot = float(np.max(err))
    tau_n = np.linalg.norm(traj.tau, axis=1)
    dts = np.diff(t)
    effort = float(np.sum(tau_n[:-1] ** 2 * dts))
    fall = float(max(0.0, np.max(traj.x[:, 2]) - max(float(traj.x[0, 2]), float(x_star[2]))))
    final_err, final_att = float(err[-1]), float(att[-1])
    return {
        "t_5cm_s": t_5cm,
        "t_1cm_s": settling_time(t, err, 0.01),
        "overshoot_m": overshoot,
        "peak_tilt_deg": peak_tilt_deg(traj.R),
        "peak_thrust_N": float(np.max(traj.u)),
        "min_thrust_N": float(np.min(traj.u)),
        "peak_torque_Nm": float(np.max(tau_n)),
        "effort_tau2": effort,
        "max_fall_m": fall,
        "final_error_m": final_err,
        "final_attitude_error_deg": final_att,
        "rms_error_m": None if after is None else float(np.sqrt(np.mean(after**2))),
        "max_error_m": None if after is None else float(np.max(after)),
        "converged": bool(final_err <= CONVERGED_POSITION and final_att <= CONVERGED_ATTITUDE),
    }


# ----------------------------------------------------------------------------- runs
@dataclasses.dataclass
class ComparisonResult:
    """Rows (one dict per controller x scenario, in order) and the runs they summarise.

    ``trajectories[(controller, scenario)]`` is the :class:`Trajectory`, or the
    :class:`SimulationDiverged` raised for that run.
    """

    rows: list
    trajectories: dict
    files: list = dataclasses.field(default_factory=list)


def _as_scenarios(scenarios) -> list[Scenario]:
    if isinstance(scenarios, (str, Scenario)):
        scenarios = [scenarios]
    out = [get_scenario(s) if isinstance(s, str) else s for s in scenarios]
    for s in out:
        if not isinstance(s, Scenario):
            raise TypeError(f"scenarios must be names or Scenario objects, got {type(s).__name__}.")
    if not out:
        raise ValueError("compare needs at least one scenario.")
    return out


def _registered_factory(name: str) -> Callable[[Scenario], AbstractController]:
    """``factory(scenario)`` of the registered controller ``name`` (:class:`UnknownController` if none)."""
    controller_spec(name)  # an unknown name fails here, before any run
    return functools.partial(build_comparison_controller, name)


def _as_controllers(controllers) -> dict:
    if controllers is None:
        controllers = list(CONTROLLERS)
    if isinstance(controllers, str):
        controllers = [controllers]
    if isinstance(controllers, Mapping):
        out = dict(controllers)
    else:
        out = {name: _registered_factory(name) for name in controllers}
    if not out:
        raise ValueError("compare needs at least one controller.")
    for name, f in out.items():
        if not callable(f):
            raise TypeError(f"controllers[{name!r}] must be a factory(scenario) -> AbstractController.")
    return out


def compare(
    controllers: Sequence[str] | Mapping[str, Callable] | None = None,
    scenarios: Sequence[str | Scenario] | str | Scenario = ("paper-case1",),
    *,
    t_final: float | None = None,
    dt: float = 0.005,
    control: str = "continuous",
    control_rate: float | None = None,
    out_dir=None,
    progress: Callable[[str], None] | None = None,
    seed: int = 0,
) -> ComparisonResult:
    """Fly every controller on every scenario and tabulate :func:`comparison_metrics`.

    Parameters
    ----------
    controllers : names (keys of :data:`vtolpc.CONTROLLERS`), mapping label -> factory(scenario), or None (all)
    scenarios : names or :class:`Scenario` objects
    t_final : float, optional
        Duration for every run; default each scenario's ``t_final``.
    dt, control, control_rate
        Passed to :func:`vtolpc.simulate` (the plant is the scenario's vehicle).
    out_dir : path, optional
        If given, :func:`write_comparison` writes the tables there (the overlay figures are
        :func:`vtolpc.plots.write_comparison_figures`).
    progress : callable, optional
        Called with a message before each run.
    seed : int
        Seed of a perturbed scenario's random streams (disturbances, noise): every controller
        sees the same realisation.

    Returns
    -------
    ComparisonResult
        ``rows``: per run ``controller``, ``kind``, ``scenario``, ``status`` (``"ok"`` or
        ``"diverged: ..."``) and the metrics (``None`` after a divergence, ``converged`` False).
    """
    ctls = _as_controllers(controllers)
    scs = _as_scenarios(scenarios)
    seed = check_seed(seed)
    rows, runs = [], {}
    for sc in scs:
        for name, factory in ctls.items():
            row = {"controller": name, "scenario": sc.name}
            try:
                ctl = factory(sc)
            except ReferenceNotSupported as exc:
                rows.append(_not_flown(row, controller_kind(name), str(exc)))
                continue
            if not isinstance(ctl, AbstractController):
                raise TypeError(
                    f"controller factory {name!r} returned {type(ctl).__name__}, not an AbstractController."
                )
            tf = sc.t_final if t_final is None else t_final
            if progress is not None:
                progress(f"{name} on {sc.name} ({tf:g} s) ...")
            meta = {"scenario": sc.name, "controller": name}
            run: Trajectory | SimulationDiverged
            try:
                run = simulate(
                    ctl,
                    sc.initial,
                    t_final=tf,
                    dt=dt,
                    control=control,  # type: ignore[arg-type]
                    control_rate=control_rate,
                    meta=meta,
                    **scenario_simulation_kwargs(sc, seed),
                )
            except SimulationDiverged as exc:
                run = exc
            runs[(name, sc.name)] = run
            row["kind"] = controller_kind(name, ctl)
            if isinstance(run, SimulationDiverged):
                _not_flown(row, row["kind"], "diverged: " + " ".join(str(run).split()))
            else:
                row["status"] = "ok"
                row.update(comparison_metrics(run))
            rows.append(row)
    result = ComparisonResult(rows, runs)
    if out_dir is not None:
        result.files = write_comparison(result, out_dir)
    return result


def _not_flown(row: dict, kind: str, status: str) -> dict:
    """``row`` of a run that has no metrics (it diverged, or the controller cannot fly the scenario)."""
    row.update(kind=kind, status=status, **{k: None for k, _ in METRIC_COLUMNS})
    row["converged"] = False
    return row


def scenario_simulation_kwargs(sc: Scenario, seed: int = 0) -> dict:
    """The plant (and, for a perturbed scenario, its disturbances, noise and actuators) of ``sc``
    as keyword arguments of :func:`vtolpc.simulate`."""
    kwargs = getattr(sc, "simulation_kwargs", None)
    return {"plant": sc.vehicle} if kwargs is None else kwargs(seed)


# ----------------------------------------------------------------------------- output
_ID_COLUMNS = ("controller", "kind", "scenario", "status")


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value == 0.0:
            return "0"
        if math.isfinite(value) and (abs(value) >= 1e4 or abs(value) < 1e-3):
            return f"{value:.3e}"
        return f"{value:.4g}"
    return str(value)


def _csv_value(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly
    return str(value)


def write_comparison(result: ComparisonResult, out_dir) -> list[pathlib.Path]:
    """Write ``table.md`` and ``table.csv`` into ``out_dir``.

    The CSV holds every number at full precision (``repr``), empty for ``None``; the Markdown
    table rounds to 4 significant digits. Returns the paths written.
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    keys = [*_ID_COLUMNS, *(k for k, _ in METRIC_COLUMNS)]
    csv_path = out / "table.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in result.rows:
            w.writerow([_csv_value(row.get(k)) for k in keys])
    md_path = out / "table.md"
    heads = ["controller", "kind", "scenario", *(h for _, h in METRIC_COLUMNS)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
    notes = []
    for row in result.rows:
        cells = [row["controller"], row["kind"], row["scenario"], *(_fmt(row[k]) for k, _ in METRIC_COLUMNS)]
        lines.append("| " + " | ".join(cells) + " |")
        if row["status"] != "ok":
            notes.append(f"- {row['controller']} on {row['scenario']}: {row['status']}")
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    text += (
        "\nt(5 cm), t(1 cm): time after which |x - x*| stays within 5 cm / 1 cm (- : not at the end). "
        "RMS, max |x-x*| after: from t(5 cm) on. A tracking scenario measures against x*(t) and eq. (8)'s Rr. "
        "max fall: how far below both start and target the vehicle went (e3 down). "
        f"converged: final |x - x*| <= {CONVERGED_POSITION:g} m and attitude error <= {CONVERGED_ATTITUDE:g} deg.\n"
    )
    md_path.write_text(text)
    return [md_path, csv_path]


def comparison_table(rows, title: str = "vtolpc compare"):
    """A :class:`rich.table.Table` of the rows (rounded as in ``table.md``)."""
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for head in ("controller", "scenario", *(h for _, h in METRIC_COLUMNS)):
        table.add_column(head, no_wrap=True, justify="left" if head in ("controller", "scenario") else "right")
    for row in rows:
        table.add_row(row["controller"], row["scenario"], *(_fmt(row[k]) for k, _ in METRIC_COLUMNS))
    return table

"""Compare controllers across scenarios: module compositions of the paper's class and baselines.

:data:`vtolpc.CONTROLLERS` (:mod:`vtolpc.control.registry`) names the controllers:
:class:`~vtolpc.PositionController` compositions (eq. 6) that differ from the paper's
(eq. 9 + 12 + 13) in one module each, so a row of the table isolates one module, and baselines,
complete controllers from outside the architecture (:mod:`vtolpc.control.baselines`);
:func:`build_comparison_controller` builds one for a scenario's nominal vehicle and target.

:func:`compare` flies every controller on every scenario with :func:`vtolpc.simulate` and
returns one row of :func:`comparison_metrics` per run; :func:`write_comparison` writes
``table.md``, ``table.csv`` and one overlay figure per scenario.

A fair comparison: every controller flies through the same actuator range,
:func:`actuator_range` (the scenario's mixer with its rotor limits, or the thrust in ``[0, u_max]``
and each torque within its bound, :class:`~vtolpc.model.actuators.ThrustTorqueLimits`), and every
command outside that range is flagged (``outside_range_pct`` and a note). ``limits=False`` flies
the commands as they are, labelled ``unlimited`` in the table (``vtolpc compare --unlimited``).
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
from vtolpc.model.actuators import ThrustTorqueLimits
from vtolpc.scenarios import Scenario, get_scenario
from vtolpc.sim.simulate import SimulationDiverged, simulate
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.sim.trajectory import Trajectory
from vtolpc.validation import check_seed

__all__ = [
    "build_comparison_controller",
    "comparison_metrics",
    "comparison_perturbations",
    "actuator_range",
    "command_range",
    "compare",
    "ComparisonResult",
    "write_comparison",
    "comparison_table",
    "METRIC_COLUMNS",
]


def build_comparison_controller(name: str, scenario: Scenario | str) -> AbstractController:
    """The registered controller ``name`` for a scenario (a name or a :class:`Scenario`): its
    nominal vehicle (the plant's unless the scenario gives another) flying the scenario's goal
    (a set point, a reference in time or a path: every registered controller flies every goal)."""
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    return build_controller(name, sc.nominal_vehicle, sc.goal)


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
    ("min_thrust_command_N", "min u cmd N"),
    ("max_thrust_command_N", "max u cmd N"),
    ("max_torque_command_Nm", "max |tau_i| cmd N m"),
    ("outside_range_pct", "cmd outside range %"),
)
"""``(key, header)`` of the per-run metrics, in table order."""

CONVERGED_POSITION = 0.01  # m
CONVERGED_ATTITUDE = 1.0  # deg


def command_range(traj: Trajectory, actuator) -> dict:
    """What the controller commanded against the actuator range ``actuator``.

    The commands are ``diagnostics['thrust_command'], ['torque_command']`` of a run flown through
    an actuator, else ``traj.u, traj.tau`` (applied as commanded). A command is outside the range
    where it differs from ``actuator.achievable(u, tau)`` (beyond rounding, ``1e-9`` of the
    command's scale): a negative or too large thrust, a torque beyond its bound, or for a mixer a
    wrench its rotors cannot produce.

    Returns
    -------
    dict
        ``min_thrust_command_N``, ``max_thrust_command_N``, ``max_torque_command_Nm`` (the largest
        ``|tau_i|``) and ``outside_range_pct``, the percentage of samples outside the range
        (``None`` without an ``actuator``).
    """
    u = np.asarray(traj.diagnostics.get("thrust_command", traj.u), dtype=float)
    tau = np.asarray(traj.diagnostics.get("torque_command", traj.tau), dtype=float)
    out = {
        "min_thrust_command_N": float(np.min(u)),
        "max_thrust_command_N": float(np.max(u)),
        "max_torque_command_Nm": float(np.max(np.abs(tau))),
        "outside_range_pct": None,
    }
    if actuator is not None:
        import jax

        ua, taua = (np.asarray(a) for a in jax.vmap(actuator.achievable)(u, tau))
        scale = 1e-9 * (1.0 + np.abs(u) + np.max(np.abs(tau), axis=1))
        outside = (np.abs(ua - u) > scale) | np.any(np.abs(taua - tau) > scale[:, None], axis=1)
        out["outside_range_pct"] = 100.0 * float(np.mean(outside))
    return out


def comparison_metrics(traj: Trajectory, actuator=None) -> dict:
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
    * ``converged``: final errors within 1 cm and 1 deg;
    * the commands against the actuator range ``actuator`` (:func:`command_range`; the
      ``outside_range_pct`` is ``None`` without one). ``peak_thrust_N`` and the other input
      metrics are of the applied input.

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
        **command_range(traj, actuator),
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
    timing: Timing | Mapping[str, Timing] | None = None,
    out_dir=None,
    progress: Callable[[str], None] | None = None,
    seed: int | None = None,
    limits: bool = True,
) -> ComparisonResult:
    """Fly every controller on every scenario and tabulate :func:`comparison_metrics`.

    Parameters
    ----------
    controllers : names (keys of :data:`vtolpc.CONTROLLERS`), mapping label -> factory(scenario), or None (all)
    scenarios : names or :class:`Scenario` objects
    timing : Timing, or mapping scenario name -> Timing, optional
        How every run steps in time (:class:`~vtolpc.Timing`), or each scenario's; default each
        scenario's own ``timing``. The plant is the scenario's vehicle.
    out_dir : path, optional
        If given, :func:`write_comparison` writes the tables there (the overlay figures are
        :func:`vtolpc.plots.write_comparison_figures`).
    progress : callable, optional
        Called with a message before each run.
    seed : int, optional
        Seed of a perturbed scenario's random streams (disturbances, noise; default the
        scenario's): every controller sees the same realisation.
    limits : bool
        Fly every controller through the scenario's :func:`actuator_range` (default), so that no
        command outside it reaches the plant; ``False`` applies the commands as they are (the
        scenario's own mixer, if it has one, still applies). Either way the commands outside the
        range are flagged (``outside_range_pct``).

    Returns
    -------
    ComparisonResult
        ``rows``: per run ``controller``, ``kind``, ``scenario``, ``actuators`` (``"limited"``:
        through the range, ``"unlimited"``: as commanded), ``status`` (``"ok"`` or
        ``"diverged: ..."``) and the metrics (``None`` after a divergence, ``converged`` False).
    """
    ctls = _as_controllers(controllers)
    scs = _as_scenarios(scenarios)
    timings = {sc.name: _timing_of(sc, timing) for sc in scs}  # every timing checked before any run
    rows, runs = [], {}
    for sc in scs:
        perturbations = comparison_perturbations(sc, limits=limits)
        run_seed = sc.seed if seed is None else check_seed(seed)
        bounded = perturbations.actuator is not None and perturbations.actuator.limited
        span = describe_range(actuator_range(sc))
        for name, factory in ctls.items():
            row = {
                "controller": name,
                "scenario": sc.name,
                "actuators": "limited" if bounded else "unlimited",
                "actuator_range": span,
            }
            ctl = factory(sc)
            if not isinstance(ctl, AbstractController):
                raise TypeError(
                    f"controller factory {name!r} returned {type(ctl).__name__}, not an AbstractController."
                )
            run_timing = timings[sc.name]
            if progress is not None:
                progress(f"{name} on {sc.name} ({run_timing.t_final:g} s) ...")
            meta = {"scenario": sc.name, "controller": name}
            run: Trajectory | SimulationDiverged
            try:
                run = simulate(ctl, sc.initial, run_timing, perturbations, plant=sc.vehicle, seed=run_seed, meta=meta)
            except SimulationDiverged as exc:
                run = exc
            runs[(name, sc.name)] = run
            row["kind"] = controller_kind(name, ctl)
            if isinstance(run, SimulationDiverged):
                _not_flown(row, row["kind"], "diverged: " + " ".join(str(run).split()))
            else:
                row["status"] = "ok"
                row.update(comparison_metrics(run, actuator_range(sc)))
            rows.append(row)
    result = ComparisonResult(rows, runs)
    if out_dir is not None:
        result.files = write_comparison(result, out_dir)
    return result


def _timing_of(sc: Scenario, timing) -> Timing:
    """The timing of ``sc``'s runs: ``timing`` itself, its entry for ``sc``, or the scenario's."""
    if timing is None:
        return sc.timing
    if isinstance(timing, Timing):
        return timing
    if isinstance(timing, Mapping):
        value = timing.get(sc.name, sc.timing)
        if isinstance(value, Timing):
            return value
    raise TypeError(f"timing must be a Timing or a mapping of scenario names to Timing, got {timing!r}.")


def _not_flown(row: dict, kind: str, status: str) -> dict:
    """``row`` of a run that has no metrics (it diverged)."""
    row.update(kind=kind, status=status, **{k: None for k, _ in METRIC_COLUMNS})
    row["converged"] = False
    return row


def actuator_range(sc: Scenario):
    """The actuator range of ``sc``'s vehicle: its mixer when that has rotor limits, otherwise
    :meth:`ThrustTorqueLimits.for_vehicle <vtolpc.model.actuators.ThrustTorqueLimits.for_vehicle>`
    of its plant (thrust in ``[0, 2 m g]``, ``|tau_i| <= 150 rad/s^2 J_ii``)."""
    mixer = sc.perturbations.actuator
    if mixer is not None and mixer.limited:
        return mixer
    return ThrustTorqueLimits.for_vehicle(sc.vehicle)


def describe_range(actuator) -> str:
    """One line naming an actuator range (:func:`actuator_range`)."""
    if isinstance(actuator, ThrustTorqueLimits):
        bounds = ", ".join(f"{b:.4g}" for b in np.asarray(actuator.torque_max))
        return f"u in [0, {float(actuator.thrust_max):.4g}] N, |tau_i| <= ({bounds}) N m"
    lo, hi = float(actuator.rotor_min), float(actuator.rotor_max)
    return f"quadrotor mixer, rotor torques in [{lo:.4g}, {hi:.4g}] N m"


def comparison_perturbations(sc: Scenario, *, limits: bool = False) -> Perturbations:
    """The perturbations of ``sc``'s runs: its own, and with ``limits`` the :func:`actuator_range`
    where the scenario has no actuator of its own."""
    if limits and sc.perturbations.actuator is None:
        return sc.perturbations.replace(actuator=actuator_range(sc))
    return sc.perturbations


# ----------------------------------------------------------------------------- output
_ID_COLUMNS = ("controller", "kind", "scenario", "actuators", "status")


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
    heads = ["controller", "kind", "scenario", "actuators", *(h for _, h in METRIC_COLUMNS)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
    notes = []
    for row in result.rows:
        cells = [
            row["controller"],
            row["kind"],
            row["scenario"],
            row.get("actuators", "-"),
            *(_fmt(row[k]) for k, _ in METRIC_COLUMNS),
        ]
        lines.append("| " + " | ".join(cells) + " |")
        if row["status"] != "ok":
            notes.append(f"- {row['controller']} on {row['scenario']}: {row['status']}")
        elif row.get("outside_range_pct"):
            notes.append(range_note(row))
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    text += (
        "\nt(5 cm), t(1 cm): time after which |x - x*| stays within 5 cm / 1 cm (- : not at the end). "
        "RMS, max |x-x*| after: from t(5 cm) on. A tracking scenario measures against x*(t) and eq. (8)'s Rr. "
        "max fall: how far below both start and target the vehicle went (e3 down). "
        "u, |tau| are the applied inputs; cmd: the controller's commands, outside range: the share of samples whose "
        "command the actuators cannot produce (limited: clipped before the plant; unlimited: flown as commanded). "
        f"converged: final |x - x*| <= {CONVERGED_POSITION:g} m and attitude error <= {CONVERGED_ATTITUDE:g} deg.\n"
    )
    md_path.write_text(text)
    return [md_path, csv_path]


def range_note(row: dict) -> str:
    """The table note of a run whose commands left the actuator range."""
    fate = "clipped to the range" if row.get("actuators") == "limited" else "flown as commanded: not flyable"
    return (
        f"- {row['controller']} on {row['scenario']}: commands outside the actuator range in "
        f"{row['outside_range_pct']:.3g} % of samples (u from {row['min_thrust_command_N']:.4g} to "
        f"{row['max_thrust_command_N']:.4g} N, |tau_i| up to {row['max_torque_command_Nm']:.4g} N m; range "
        f"{row.get('actuator_range', '?')}); {fate}"
    )


def comparison_table(rows, title: str = "vtolpc compare"):
    """A :class:`rich.table.Table` of the rows (rounded as in ``table.md``)."""
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    ids = ("controller", "scenario", "actuators")
    for head in (*ids, *(h for _, h in METRIC_COLUMNS)):
        table.add_column(head, no_wrap=True, justify="left" if head in ids else "right")
    for row in rows:
        table.add_row(
            row["controller"], row["scenario"], row.get("actuators", "-"), *(_fmt(row[k]) for k, _ in METRIC_COLUMNS)
        )
    return table

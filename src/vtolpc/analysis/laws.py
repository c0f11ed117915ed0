"""Position laws side by side: the same scenario flown once per point-mass position law.

The laws are named as in :data:`vtolpc.PMPC_LAWS` (the paper's sample laws of Sec. VI-A, built
with either saturation by :func:`vtolpc.build_pmpc`) or given as instances.
``compare_position_laws`` runs a scenario (typically ``mass-mismatch``: the plant is heavier
than the controller believes) once per law with the same extraction map and attitude stabiliser,
and reports for each the final position error, the time after which it stays within a tolerance,
the peak thrust and the peak tilt, next to the steady offset predicted by the law's hover
analysis (:func:`vtolpc.check_hover_authority`); :func:`vtolpc.plot_position_error_overlay`
draws the errors on one log-scale plot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from vtolpc.analysis.metrics import peak_tilt_deg, settling_time
from vtolpc.control import PMPC_LAWS, AbstractPMPC, AbstractSaturation, build_pmpc
from vtolpc.scenarios import Scenario, get_scenario
from vtolpc.sim.simulate import SimulationDiverged
from vtolpc.sim.spec import Timing
from vtolpc.sim.trajectory import Trajectory

__all__ = [
    "simulate_position_laws",
    "position_law_metrics",
    "compare_position_laws",
]


def _saturation_name(law: AbstractPMPC) -> str | None:
    sat = getattr(law, "saturation", None)
    return None if sat is None else type(sat).__name__


def _scenario(scenario) -> Scenario:
    return get_scenario(scenario) if isinstance(scenario, str) else scenario


def _laws(laws, saturation) -> dict[str, AbstractPMPC]:
    if laws is None:
        laws = list(PMPC_LAWS)
    if isinstance(laws, Mapping):
        for label, law in laws.items():
            if not isinstance(law, AbstractPMPC):
                raise TypeError(f"laws[{label!r}] must be an AbstractPMPC, got {type(law).__name__}.")
        return dict(laws)
    if isinstance(laws, str):
        laws = [laws]
    out = {name: build_pmpc(name, saturation) for name in laws}
    if not out:
        raise ValueError("laws must name at least one position law.")
    return out


def simulate_position_laws(
    scenario,
    laws: Sequence[str] | Mapping[str, AbstractPMPC] | None = None,
    saturation: str | AbstractSaturation = "tanh",
    *,
    timing: Timing | None = None,
    **simulate_kwargs,
) -> dict[str, Trajectory | SimulationDiverged]:
    """Simulate ``scenario`` once per position law (same extraction map and stabiliser).

    Parameters
    ----------
    scenario : Scenario or str
        The experiment; its ``vehicle`` is the plant and its ``nominal`` (if any) the
        controller's vehicle.
    laws : names, mapping label -> AbstractPMPC, or None
        Names are keys of :data:`PMPC_LAWS` built with ``saturation``; ``None``: all of them.
    saturation : str or AbstractSaturation
        For laws given by name.
    timing : Timing, optional
        Default: the scenario's horizon at a plant step of 10 ms, continuous control (on paper
        case 1, 10 ms and 5 ms agree to about 1e-8 m).
    **simulate_kwargs
        Passed to :func:`vtolpc.simulate` with the scenario's perturbations and seed (``engine``,
        ``seed``, ...).

    Returns
    -------
    dict
        Label -> :class:`Trajectory`, or the :class:`SimulationDiverged` raised for that law.
    """
    sc = _scenario(scenario)
    timing = Timing(sc.t_final, 0.01) if timing is None else timing
    out: dict[str, Trajectory | SimulationDiverged] = {}
    for label, law in _laws(laws, saturation).items():
        ctl = sc.build_controller(pmpc=law)
        meta = {
            "scenario": sc.name,
            "pmpc": label,
            "pmpc_class": type(law).__name__,
            "saturation": _saturation_name(law),
        }
        try:
            out[label] = sc.simulate(ctl, timing, meta=meta, **simulate_kwargs)
        except SimulationDiverged as exc:
            out[label] = exc
    return out


def position_law_metrics(traj: Trajectory, *, tolerance: float = 0.01) -> dict:
    """Summary numbers of one run.

    Returns
    -------
    dict with
        ``final_error`` (m, ``|x - x*|`` at the end), ``settle_time`` (s, time after which the
        error stays within ``tolerance``; ``None`` if never), ``peak_thrust`` (N, max ``u``),
        ``peak_tilt_deg`` (max angle between ``b3 = R e3`` and ``e3``), ``final_attitude_error_deg``.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be a distance > 0 (m), got {tolerance!r}.")
    err = traj.position_error()
    return {
        "final_error": float(err[-1]),
        "settle_time": settling_time(traj.t, err, tolerance),
        "peak_thrust": float(np.max(traj.u)),
        "peak_tilt_deg": peak_tilt_deg(traj.R),
        "final_attitude_error_deg": float(traj.attitude_error_deg()[-1]),
    }


def _hover_prediction(law: AbstractPMPC, sc: Scenario) -> dict:
    """``holds_hover`` and ``predicted_offset`` from the law's hover analysis (None if it has none)."""
    nominal = sc.nominal_vehicle
    try:
        eq = law.hover_equilibrium(float(sc.vehicle.mass) / float(nominal.mass), nominal)
    except NotImplementedError:
        return {"holds_hover": None, "predicted_offset": None}
    return {"holds_hover": eq.exists, "predicted_offset": eq.offset_norm if eq.exists else None}


def compare_position_laws(
    scenario,
    laws: Sequence[str] | Mapping[str, AbstractPMPC] | None = None,
    saturation: str | AbstractSaturation = "tanh",
    *,
    tolerance: float = 0.01,
    trajectories: Mapping[str, Trajectory | SimulationDiverged] | None = None,
    **simulate_kwargs,
) -> list[dict]:
    """Compare position laws on one scenario (e.g. ``"mass-mismatch"``).

    Parameters
    ----------
    scenario : Scenario or str
    laws, saturation
        As in :func:`simulate_position_laws`.
    tolerance : float
        Settling band for ``settle_time`` (m); default 1 cm.
    trajectories : mapping, optional
        The result of :func:`simulate_position_laws` for the same ``laws``, to avoid simulating
        twice (e.g. when also plotting).
    **simulate_kwargs
        ``timing``, ``engine``, ... for :func:`simulate_position_laws`.

    Returns
    -------
    list of dict, one per law, JSON-serialisable
        ``law``, ``pmpc_class``, ``saturation``, ``mass_ratio`` (plant / nominal),
        ``status`` (``"ok"`` or ``"diverged: ..."``), the :func:`position_law_metrics` (``None``
        after a divergence), ``holds_hover`` (whether the law's hover analysis finds an
        equilibrium for this mass ratio) and ``predicted_offset`` (m, the steady offset of that
        equilibrium; ``None`` if there is none or the law has no hover analysis).
    """
    sc = _scenario(scenario)
    built = _laws(laws, saturation)
    if trajectories is None:
        trajectories = simulate_position_laws(sc, built, **simulate_kwargs)
    nominal = sc.nominal_vehicle
    rows = []
    for label, law in built.items():
        if label not in trajectories:
            raise ValueError(f"trajectories has no run for law {label!r} (it has {', '.join(trajectories)}).")
        run = trajectories[label]
        row = {
            "law": label,
            "pmpc_class": type(law).__name__,
            "saturation": _saturation_name(law),
            "mass_ratio": float(sc.vehicle.mass) / float(nominal.mass),
            **_hover_prediction(law, sc),
        }
        if isinstance(run, SimulationDiverged):
            row["status"] = f"diverged: {run}"
            row.update(
                dict.fromkeys(
                    ("final_error", "settle_time", "peak_thrust", "peak_tilt_deg", "final_attitude_error_deg")
                )
            )
        else:
            row["status"] = "ok"
            row.update(position_law_metrics(run, tolerance=tolerance))
        rows.append(row)
    return rows

"""Registry of point-mass position laws and saturations, and a side-by-side comparison.

The registries let a command line build any of the paper's sample PMPC laws (Sec. VI-A,
SPEC section 5) by name, with either saturation::

    pmpc = build_pmpc("pid-antiwindup", saturation="linear-zone")

``compare_position_laws`` runs a scenario (typically ``mass-mismatch``: the plant is heavier
than the controller believes) once per law with the same extraction map and attitude stabiliser,
and reports for each the final position error, the time after which it stays within a tolerance,
the peak thrust and the peak tilt, next to the steady offset predicted by the law's hover
analysis (:func:`vtolpc.check_hover_authority`). ``plot_position_error_overlay`` draws the
errors on one log-scale plot (Matplotlib is imported only when it is called).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping, Sequence

import numpy as np

from vtolpc.control.pmpc.paper import AbstractPMPC, NestedSaturation, NestedSaturationIntegral, SaturatedPID
from vtolpc.control.saturation import AbstractSaturation, LinearZoneSaturation, TanhSaturation
from vtolpc.scenarios.library import Scenario, get_scenario
from vtolpc.sim.simulate import SimulationDiverged, simulate
from vtolpc.sim.trajectory import Trajectory

__all__ = [
    "PMPC_LAWS",
    "SATURATIONS",
    "UnknownLaw",
    "build_pmpc",
    "build_saturation",
    "simulate_position_laws",
    "position_law_metrics",
    "settling_time",
    "compare_position_laws",
    "plot_position_error_overlay",
]

PMPC_LAWS: dict[str, type[AbstractPMPC]] = {
    "nested-saturation": NestedSaturation,
    "nested-integral": NestedSaturationIntegral,
    "pid-antiwindup": SaturatedPID,
}
"""Law name -> class; each class takes ``saturation=`` and has working default gains:
eq. (9) with the paper's gains, eq. (10) and eq. (11) with the defaults documented on the class."""

SATURATIONS: dict[str, type[AbstractSaturation]] = {
    "tanh": TanhSaturation,
    "linear-zone": LinearZoneSaturation,
}
"""Saturation name -> class; the defaults are ``M = 5`` (the paper's) and, for the linear zone,
``L = 3``: ``|g (rho - 1)| <= 2.45 < L`` for ``rho = m/m_hat in [0.8, 1.25]``, so a PID with
integral action holds hover inside the linear zone with zero offset."""


class UnknownLaw(KeyError):
    """An unregistered position-law or saturation name; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError quotes its argument; show the plain message
        return str(self.args[0])


def _lookup(registry: Mapping, name: str, what: str):
    try:
        return registry[name]
    except (KeyError, TypeError):
        raise UnknownLaw(f"unknown {what} {name!r}; known: {', '.join(registry)}") from None


def build_saturation(name: str = "tanh", **params) -> AbstractSaturation:
    """The saturation registered as ``name`` (``"tanh"`` or ``"linear-zone"``), with ``params``
    passed to its class (e.g. ``bound=5.0, linear=3.0``)."""
    return _lookup(SATURATIONS, name, "saturation")(**params)


def build_pmpc(name: str = "nested-saturation", saturation: str | AbstractSaturation = "tanh", **gains) -> AbstractPMPC:
    """The position law registered as ``name`` with the given saturation.

    Parameters
    ----------
    name : str
        A key of :data:`PMPC_LAWS`: ``"nested-saturation"`` (eq. 9), ``"nested-integral"``
        (eq. 10) or ``"pid-antiwindup"`` (eq. 11).
    saturation : str or AbstractSaturation
        A key of :data:`SATURATIONS` (built with its defaults) or an instance.
    **gains
        Passed to the law's class (e.g. ``KI=0.5``); invalid gains raise ``ValueError``.
    """
    cls = _lookup(PMPC_LAWS, name, "position law")
    sat = saturation if isinstance(saturation, AbstractSaturation) else build_saturation(saturation)
    return cls(saturation=sat, **gains)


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
    t_final: float | None = None,
    dt: float = 0.01,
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
    t_final : float, optional
        Default: the scenario's.
    dt : float
        Plant step (s); on paper case 1, 10 ms and 5 ms agree to about 1e-8 m.
    **simulate_kwargs
        Passed to :func:`vtolpc.simulate` (``control``, ``control_rate``, ...).

    Returns
    -------
    dict
        Label -> :class:`Trajectory`, or the :class:`SimulationDiverged` raised for that law.
    """
    sc = _scenario(scenario)
    t_final = sc.t_final if t_final is None else t_final
    out = {}
    for label, law in _laws(laws, saturation).items():
        ctl = sc.build_controller(pmpc=law)
        meta = {"scenario": sc.name, "pmpc": label, "pmpc_class": type(law).__name__, "saturation": _saturation_name(law)}
        try:
            out[label] = simulate(ctl, sc.initial, plant=sc.vehicle, t_final=t_final, dt=dt, meta=meta, **simulate_kwargs)
        except SimulationDiverged as exc:
            out[label] = exc
    return out


def settling_time(t: np.ndarray, error: np.ndarray, tolerance: float) -> float | None:
    """First time after which ``error <= tolerance`` holds for every later sample (None if never)."""
    outside = np.flatnonzero(~(np.asarray(error) <= tolerance))
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1]) + 1
    return float(t[k]) if k < len(t) else None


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
    tilt = np.degrees(np.arccos(np.clip(traj.R[:, 2, 2], -1.0, 1.0)))
    return {
        "final_error": float(err[-1]),
        "settle_time": settling_time(traj.t, err, tolerance),
        "peak_thrust": float(np.max(traj.u)),
        "peak_tilt_deg": float(np.max(tilt)),
        "final_attitude_error_deg": float(traj.attitude_error_deg()[-1]),
    }


def _hover_prediction(law: AbstractPMPC, sc: Scenario) -> dict:
    """``holds_hover`` and ``predicted_offset`` from the law's hover analysis (None if it has none)."""
    nominal = sc.nominal or sc.vehicle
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
        ``t_final``, ``dt``, ``control``, ... for :func:`simulate_position_laws`.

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
    nominal = sc.nominal or sc.vehicle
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
            row.update(dict.fromkeys(("final_error", "settle_time", "peak_thrust", "peak_tilt_deg", "final_attitude_error_deg")))
        else:
            row["status"] = "ok"
            row.update(position_law_metrics(run, tolerance=tolerance))
        rows.append(row)
    return rows


def plot_position_error_overlay(
    trajs: Mapping[str, Trajectory], path, *, tolerance: float | None = 0.01, title: str | None = None
) -> pathlib.Path:
    """Overlay ``|x - x*|`` over time (log scale) for several runs, one curve per label.

    Parameters
    ----------
    trajs : mapping of str to Trajectory
        Label -> run (entries that are :class:`SimulationDiverged` are drawn up to the failure).
    path : str or path-like
        Output file; ``.png``, ``.pdf`` or ``.svg``.
    tolerance : float or None
        Draw this settling band (m) as a dashed line.
    title : str, optional

    Returns
    -------
    pathlib.Path
    """
    from matplotlib.figure import Figure  # Matplotlib only when plotting (as vtolpc.plots.trajectory)

    from vtolpc.plots.trajectory import ALLOWED_FORMATS

    path = pathlib.Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ALLOWED_FORMATS:
        raise ValueError(f"unsupported figure format {path.suffix!r} for {path.name!r}: use {', '.join(ALLOWED_FORMATS)}.")
    if not trajs:
        raise ValueError("plot_position_error_overlay needs at least one trajectory.")
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for label, run in trajs.items():
        traj = run.trajectory if isinstance(run, SimulationDiverged) else run
        if traj is None:
            continue
        err = traj.position_error()
        ax.semilogy(traj.t, np.where(err > 0, err, np.nan), linewidth=1.4, label=label)
    if tolerance is not None:
        ax.axhline(tolerance, color="k", linestyle="--", linewidth=0.8, label=f"{tolerance:g} m")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("position error |x − x*| (m)")
    ax.set_title(title or "Position error by position law", fontsize="medium")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150, format=fmt)
    return path

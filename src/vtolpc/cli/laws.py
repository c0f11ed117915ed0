"""Position-law options of ``simulate`` and ``compare-laws``: ``--pmpc``, ``--saturation``, ``--mass``,
``--nominal-mass``, and the hover analysis they print.

The registered laws are the paper's eq. (9), (10) and (11) (Sec. VI-A). The numerical modules are
imported inside the functions, so that building the command line imports no JAX.
"""

from __future__ import annotations

import dataclasses
import math

from vtolpc.cli.errors import CLIError

__all__ = [
    "LAW_EQUATIONS",
    "law_choices",
    "law_label",
    "law_names",
    "saturation_choice",
    "build_law",
    "build_controller",
    "with_masses",
    "hover_analysis",
    "hover_warning",
]

#: Equation numbers of the registered position laws in the paper (Sec. VI-A).
LAW_EQUATIONS = {"nested-saturation": "9", "nested-integral": "10", "pid-antiwindup": "11"}


def law_label(name: str) -> str:
    """``name`` with its equation number, e.g. ``"nested-saturation (eq. 9)"``."""
    eq = LAW_EQUATIONS.get(name)
    return name if eq is None else f"{name} (eq. {eq})"


def law_choices() -> str:
    """The registered laws for a help text: ``"a (eq. 9), b (eq. 10) or c (eq. 11)"``."""
    labels = [law_label(n) for n in LAW_EQUATIONS]
    return ", ".join(labels[:-1]) + " or " + labels[-1]


def law_names(values: list[str] | None, *, default: list[str]) -> list[str]:
    """Position-law names from repeated and/or comma-separated ``--pmpc`` values (deduplicated)."""
    from vtolpc.control.registry import PMPC_LAWS

    names = []
    for item in values or default:
        for name in item.split(","):
            name = name.strip()
            if name not in PMPC_LAWS:
                raise CLIError(f"--pmpc: unknown position law {name!r}; known: {', '.join(PMPC_LAWS)}.")
            if name not in names:
                names.append(name)
    return names


def saturation_choice(name: str) -> str:
    """``name`` if it is a registered saturation (``--saturation``)."""
    from vtolpc.control.registry import SATURATIONS

    if name not in SATURATIONS:
        raise CLIError(f"--saturation: unknown saturation {name!r}; known: {', '.join(SATURATIONS)}.")
    return name


def build_law(name: str, saturation: str):
    """The position law ``name`` with ``saturation`` and the registry's default gains."""
    from vtolpc.control.registry import UnknownLaw, build_pmpc

    try:
        return build_pmpc(name, saturation)
    except UnknownLaw as exc:
        raise CLIError(str(exc)) from None
    except ValueError as exc:
        raise CLIError(f"--pmpc {name} --saturation {saturation}: {exc}") from None


def build_controller(sc, pmpc, label: str):
    """The scenario's controller (eq. 6) with position law ``pmpc``; ``label`` names the options in an error."""
    try:
        return sc.build_controller(pmpc=pmpc)
    except ValueError as exc:  # e.g. a saturation bound the nominal vehicle cannot use
        raise CLIError(f"{label}: {exc}") from None


def _check_mass(value: float | None, option: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CLIError(f"{option} must be a finite mass > 0 (kg), got {value:g}.")


def with_masses(sc, mass: float | None, nominal_mass: float | None):
    """``sc`` with the plant's true mass and the controller's nominal mass replaced where given.

    The plant keeps the scenario's inertia and gravity, and so does the nominal vehicle (the
    scenario's ``nominal``, or its plant when it has none)."""
    from vtolpc.model.vehicle import Vehicle

    _check_mass(mass, "--mass")
    _check_mass(nominal_mass, "--nominal-mass")
    plant, nominal = sc.vehicle, sc.nominal_vehicle
    if mass is not None:
        plant = Vehicle(mass, plant.inertia, plant.gravity)
    if nominal_mass is not None:
        nominal = Vehicle(nominal_mass, nominal.inertia, nominal.gravity)
    return dataclasses.replace(sc, vehicle=plant, nominal=nominal)


def hover_analysis(pmpc, scenario) -> dict:
    """The law's hover equilibrium for the scenario's mass ratio ``m_true / m_nominal``.

    The same analysis as :func:`vtolpc.compare_position_laws` (``pmpc.hover_equilibrium``)."""
    nominal = scenario.nominal_vehicle
    ratio = float(scenario.vehicle.mass) / float(nominal.mass)
    out: dict[str, object] = {"mass_ratio": ratio, "holds_hover": None, "predicted_offset": None}
    try:
        eq = pmpc.hover_equilibrium(ratio, nominal)
    except NotImplementedError as exc:
        return {**out, "description": str(exc), "summary": "no hover analysis for this law"}
    out.update(holds_hover=eq.exists, predicted_offset=eq.offset_norm if eq.exists else None, description=eq.describe())
    if eq.exists:
        out["summary"] = f"holds hover; predicted steady offset {eq.offset_norm:.4g} m"
    else:
        bad, m = eq.failing_level, float(nominal.mass)
        out["summary"] = (
            f"cannot hold hover: level '{bad.name}' must supply {bad.needed * m:.4g} N, "
            f"its authority is {bad.available * m:.4g} N"
        )
    return out


def hover_warning(pmpc, hover: dict) -> str | None:
    """A warning line when the law cannot hold hover or keeps a steady offset (else None)."""
    if hover["holds_hover"] is False:
        return f"{hover['description']}; simulating anyway."
    offset = hover["predicted_offset"]
    if offset is not None and offset > 1e-12:
        hint = (
            " (a static law keeps this offset by design; integral action, --pmpc nested-integral or "
            "pid-antiwindup, removes it)"
            if pmpc.integral_dim == 0
            else ""
        )
        return f"{hover['description']}{hint}."
    return None

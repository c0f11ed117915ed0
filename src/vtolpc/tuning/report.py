"""What ``vtolpc tune --out DIR`` writes besides the comparison: the tuned scenario and the curves.

* ``tuned.toml``: the scenario with the tuned modules as its own (``[controller]`` tables read by
  :mod:`vtolpc.scenarios.toml_file`), so ``vtolpc simulate --config DIR/tuned.toml`` flies it and
  loading it validates the gains again through the constructors;
* ``convergence.csv``: one row per Adam step (and ``cma_es.csv``, one per CMA-ES generation);
* ``tuning.json``: the gains (start, tuned, baseline), the limits' margins, the timings.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from vtolpc.scenarios.library import Scenario
from vtolpc.scenarios.toml_file import scenario_toml

__all__ = ["tuned_scenario", "write_scenario", "write_history", "write_json"]


def tuned_scenario(scenario: Scenario, controller, objective: str) -> Scenario:
    """``scenario`` flown by ``controller``'s position law and attitude stabiliser."""
    return scenario.replace(
        name=f"{scenario.name}-tuned",
        description=f"{scenario.description} Gains tuned by `vtolpc tune` (objective {objective}).",
        pmpc=controller.pmpc,
        attitude=controller.attitude,
    )


def write_scenario(scenario: Scenario, path) -> Path:
    """``scenario`` as a TOML scenario file at ``path``."""
    path = Path(path)
    path.write_text(scenario_toml(scenario))
    return path


def write_history(rows: list[dict], path) -> Path:
    """``rows`` (dicts, the union of their keys as columns, missing cells empty) as CSV."""
    path = Path(path)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, keys, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_json(data: dict, path) -> Path:
    path = Path(path)
    path.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return path

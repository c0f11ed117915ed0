"""References in scenario files (``[reference]``) and ``vtolpc references``.

* a ``[reference]`` table builds the kind by its constructor: a circle started on the reference
  (its velocity in closed form), a minimum-snap path from a CSV next to the file (it passes
  through its waypoints), a path to follow with ``path_speed``;
* bad tables are refused with the field named (unknown kind or parameter, bad value, authority,
  waypoints out of order), and by the CLI with one line and exit 2;
* ``vtolpc references`` lists every kind with its parameters.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from vtolpc.control.composition import PositionController
from vtolpc.control.goals import FollowPath, TrackReference
from vtolpc.references.kinds import REFERENCE_KINDS
from vtolpc.scenarios.toml_file import ScenarioFileError, load_scenario_file, parse_scenario_toml

HEAD = """
[scenario]
name = "file-reference"
t_final = 10.0
[initial]
x = [12.0, 0.0, 0.0]
[vehicle]
mass = 2.0
inertia = [1.2416, 1.2416, 1.2416]
"""
CIRCLE = (
    HEAD
    + """
[reference]
kind = "circle"
centre = [0.0, 0.0, 0.0]
radius = 2.0
period = 8.0
"""
)


def test_circle_on_reference():
    """``start = "on-reference"``: the state at ``x*(0) = (2, 0, 0)`` with ``x*'(0) = r w e2``."""
    sc = parse_scenario_toml(CIRCLE + 'start = "on-reference"\n')
    ctl = sc.build_controller()
    assert isinstance(ctl, PositionController) and isinstance(ctl.goal, TrackReference)
    np.testing.assert_allclose(sc.initial.x, [2.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sc.initial.v, [0.0, 2.0 * 2 * np.pi / 8.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(sc.target.position, [2.0, 0.0, 0.0], atol=1e-15)


def test_path_speed_follows_the_curve_from_the_initial_table():
    sc = parse_scenario_toml(CIRCLE + "path_speed = 1.5\n")
    ctl = sc.build_controller()
    assert isinstance(ctl, PositionController) and isinstance(ctl.goal, FollowPath) and float(ctl.goal.speed) == 1.5
    np.testing.assert_array_equal(sc.initial.x, [12.0, 0.0, 0.0])


def test_min_snap_from_a_csv_next_to_the_file(tmp_path):
    times = [0.0, 2.0, 5.0, 7.0]
    points = [[0.0, 0.0, 0.0], [1.0, 0.0, -1.0], [1.0, 2.0, -1.0], [0.0, 0.0, 0.0]]
    (tmp_path / "wp.csv").write_text(
        "t,x,y,z\n" + "".join(f"{t},{p[0]},{p[1]},{p[2]}\n" for t, p in zip(times, points))
    )
    (tmp_path / "s.toml").write_text(
        HEAD.replace("[12.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]") + '[reference]\nkind = "min-snap"\ncsv = "wp.csv"\n'
    )
    sc = load_scenario_file(tmp_path / "s.toml")
    at = np.asarray(jax.vmap(sc.reference.position)(jnp.asarray(times)))
    np.testing.assert_allclose(at, points, atol=1e-12)


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ('kind = "circel"', "field 'reference': unknown reference kind 'circel'; known kinds: set-point"),
        ('kind = "circle"\ncentre = [0.0, 0.0, 0.0]\nradus = 2.0\nperiod = 8.0', "circle takes no parameter radus"),
        ('kind = "circle"\ncentre = [0.0, 0.0, 0.0]\nperiod = 8.0', "circle needs radius"),
        (
            'kind = "circle"\ncentre = [0.0, 0.0, 0.0]\nradius = -2.0\nperiod = 8.0',
            "radius must be a finite number > 0",
        ),
        ('kind = "circle"\ncentre = [0.0, 0.0, 0.0]\nradius = 2.0\nperiod = 2.0', "at t = 0 s the reference needs"),
        (
            'kind = "min-snap"\ntimes = [0.0, 2.0, 1.0]\nwaypoints = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]',
            "waypoint 2 has t = 1 s",
        ),
        ('kind = "min-snap"\ntimes = [0.0]\nwaypoints = [[0.0, 0.0, 0.0]]', "needs at least two waypoints"),
        (
            'kind = "helix"\ncentre = [0.0, 0.0, 0.0]\nradius = 2.0\nperiod = 8.0\nclimb_rate = 0.5\npath_speed = 1.0',
            "is not closed",
        ),
        (
            'kind = "circle"\ncentre = [0.0, 0.0, 0.0]\nradius = 2.0\nperiod = 8.0\npath_speed = 1.0\nstart = "on-reference"',
            "field 'reference.start'",
        ),
    ],
    ids=[
        "kind",
        "unknown-parameter",
        "missing",
        "value",
        "authority",
        "times-order",
        "one-waypoint",
        "open-path",
        "start",
    ],
)
def test_bad_reference_tables_name_the_field(table, match):
    with pytest.raises(ScenarioFileError, match=match):
        parse_scenario_toml(HEAD + "[reference]\n" + table + "\n", "f.toml")


def test_cli_refuses_a_bad_reference_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(HEAD + '[reference]\nkind = "circle"\ncentre = [0.0, 0.0, 0.0]\nradius = 2.0\nperiod = 2.0\n')
    assert_one_line_error(invoke("simulate", bad), 2, "field 'reference'", "outer saturation")


def test_cli_lists_the_reference_kinds():
    rows = json.loads(invoke("references", "--json").stdout)
    assert [r["kind"] for r in rows] == list(REFERENCE_KINDS)
    circle = next(r for r in rows if r["kind"] == "circle")
    assert circle["parameters"].startswith("centre, radius, period, plane='xy'")
    plain = invoke("references")
    assert plain.exit_code == 0 and all(k in plain.stdout for k in REFERENCE_KINDS)

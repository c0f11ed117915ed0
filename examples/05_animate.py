"""Animate case 2 (the upside-down start): the vehicle flips over, falls, and climbs back.

``vtolpc simulate paper-case2 --t-final 12 --out run.npz`` then ``vtolpc animate run.npz --out run.gif --speed 3``
does the same from the command line.
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp
from vtolpc.plots import animate

out = output_dir()
scenario = vp.get_scenario("paper-case2")
traj = vp.simulate(scenario.build_controller(), scenario.initial, vp.Timing(12.0, 1e-3))
animate(traj, out / "case2.gif", fps=10, speed=3)  # 41 frames: 12 s of flight in 4 s of video
print(out / "case2.gif")

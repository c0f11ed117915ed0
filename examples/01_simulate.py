"""Simulate the paper's case 1 under the composed controller (eq. 6), save the run and plot it."""

import jax

jax.config.update("jax_enable_x64", True)  # vtolpc computes in float64; it sets no JAX option itself

from _output import output_dir

import vtolpc as vp
from vtolpc.plots import plot_trajectory

out = output_dir()
scenario = vp.get_scenario("paper-case1")  # x0 = (1, 1, 1) m, level, R* a 90 deg heading
controller = scenario.build_controller()  # eq. (9) + eq. (12) + eq. (13), composed by eq. (6)
traj = vp.simulate(controller, scenario.initial, vp.Timing(8.0, 1e-3))

print(
    f"after {traj.t[-1]:g} s: |x - x*| = {traj.position_error()[-1]:.3f} m, "
    f"attitude error = {traj.attitude_error_deg()[-1]:.2f} deg"
)
traj.save(out / "case1.npz")  # arrays + JSON meta; Trajectory.load reads it back
plot_trajectory(traj, out / "case1.png")

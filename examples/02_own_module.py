"""A module of your own: a PD attitude law written as a subclass of the AC interface (Def. 4.2).

Nothing else changes: the composition (eq. 6) differentiates whatever PMPC and extraction map it
holds to get the reference angular velocity and acceleration, and the new module only supplies a
torque from the attitude error.
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp
from vtolpc.plots import plot_trajectory


class MyPDAttitude(vp.AbstractAC):
    """tau = -k_R vee(R - R^T)/2 - k_w w (the library has it as LeeAttitude)."""

    k_R: float = 50.0
    k_w: float = 8.0

    def torque(self, R, w, vehicle):
        return -self.k_R * 0.5 * vp.vee(R - R.T) - self.k_w * w


out = output_dir()
scenario = vp.get_scenario("paper-case1")
controller = scenario.build_controller(attitude=MyPDAttitude())  # the paper's PMPC and extraction map
traj = vp.simulate(controller, scenario.initial, vp.Timing(8.0, 1e-3))
print(f"with MyPDAttitude: |x - x*| = {traj.position_error()[-1]:.3f} m after {traj.t[-1]:g} s")
plot_trajectory(traj, out / "own_module.png")

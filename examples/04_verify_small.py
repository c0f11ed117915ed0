"""A small Monte Carlo check of almost-global stability (Theorem 4.6) on case 2.

Eight initial conditions (the identity, the three rotations by pi, four uniform attitudes), a
short horizon and loose tolerances so that it runs in seconds; ``vtolpc verify`` is the full tool
(and ``07_verify_python.py`` the same study as the command, from Python).
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp
from vtolpc.plots import write_verify_report

out = output_dir() / "verify"
scenario = vp.get_scenario("paper-case2")
initial = vp.sample_initial_conditions(8, scenario.initial.x, radius=0.5, seed=0)
config = vp.VerifyConfig(
    vp.Timing(10.0, 1e-3, "digital", 1000.0),  # 10 s at 1 ms, the controller sampled at 1 kHz
    vp.Tolerance(eps_x=0.5, eps_R_deg=10.0),
    t_hold=1.0,
    chunk=8,
)
plan = vp.VerifyPlan(scenario.build_controller(), scenario.vehicle, initial, config)
result = vp.run_verify(plan, out, overwrite=True)
print(f"converged: {result.converged} of {result.samples}")
write_verify_report(out)  # settle_vs_attitude.png, fall_vs_tilt.png, settle_histogram.png

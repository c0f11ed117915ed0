"""A verification from Python: the plan -> run calls that ``vtolpc verify`` makes.

Sixteen initial conditions of case 2 (the four special attitudes, twelve uniform ones, positions
in the 1 m ball about x0 = (1, 1, 1) m) flown for 40 s, digital control at 1 kHz, the default
tolerances (0.05 m, 2 deg) held over the last 5 s. The command that gives the same numbers:
``vtolpc verify paper-case2 --samples 16 --seed 0 --t-final 40 --t-hold 5 --out DIR``.
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp

out = output_dir() / "verify_python"
plan = vp.plan_verify(
    "paper-case2",
    vp.Sampling(samples=16, seed=0),
    config=vp.VerifyConfig(vp.Timing(40.0, 1e-3, "digital", 1000.0), t_hold=5.0),
)
result = vp.run_verify(plan, out, overwrite=True)  # summary.json, samples.csv, chunks/
lo, hi = result.ci95
print(f"converged: {result.converged} of {result.samples} ({result.fraction_converged:.4f})")
print(f"Wilson 95% interval: [{lo:.4f}, {hi:.4f}]")

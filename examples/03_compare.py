"""Compare controllers on a scenario: the paper's composition against the PX4-style cascade.

The same as ``vtolpc compare --controller paper --controller px4 --scenario setpoint-step``, with a
short horizon: a table of settling times, overshoot, peak tilt and effort, and an overlay figure.
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp
from vtolpc.plots import write_comparison_figures

out = output_dir() / "compare"
result = vp.compare(["paper", "px4"], ["setpoint-step"], timing=vp.Timing(6.0, 0.005), out_dir=out)
for row in result.rows:
    print(row["controller"], row["scenario"], row["status"], "converged:", row["converged"])
write_comparison_figures(result, out)  # setpoint-step.png next to table.md and table.csv

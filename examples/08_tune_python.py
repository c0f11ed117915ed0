"""A tuning study from Python: the plan -> run calls that ``vtolpc tune`` makes.

A tiny study on case 2: four Adam steps on minibatches of four of eight training samples (4 s
runs, the feedback held over each 10 ms step), no pool of limit checks and no CMA-ES baseline;
then the paper's gains and the tuned ones fly eight fresh samples with the verify machinery over
the scenario's 45 s horizon at 1 kHz, as the command does. It prints the comparison's rows (the
numbers of the command's table, to four digits). The command that gives the same numbers:
``vtolpc tune paper-case2 --steps 4 --batch 4 --t-final 4 --samples 8 --eval-samples 8
--pool-samples 0 --no-baseline --out DIR``. A real study keeps the defaults (200 steps, 256
training samples, 1000 fresh ones, a pool of 1024, CMA-ES).
"""

import jax

jax.config.update("jax_enable_x64", True)

from _output import output_dir

import vtolpc as vp
from vtolpc.tuning.evaluate import COMPARISON_COLUMNS

out = output_dir() / "tune_python"
plan = vp.plan_tuning(
    "paper-case2",
    "paper",
    vp.TuneSettings(steps=4, batch=4, timing=vp.Timing(4.0, 0.01, "digital", 100.0)),
    samples=8,
    eval_samples=8,
    pool_samples=0,
    evaluation=vp.VerifyConfig(vp.Timing(45.0, 1e-3, "digital", 1000.0)),  # the command's --eval-dt, --eval-rate
    baseline=False,
)
study = vp.run_tuning(plan, out)  # tuned.toml, convergence.csv, comparison.csv/.md, tuning.json, verify/
for row in study.rows:  # start, tuned; the columns of the command's table
    cells = [f"{head} {'-' if row[key] is None else format(row[key], '.4g')}" for key, head in COMPARISON_COLUMNS[1:]]
    print(f"{row['controller']}: " + ", ".join(cells))

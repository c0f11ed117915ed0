"""Flying on estimates on the paper's disturbed case 1: six seeds, what sets the floor, one table.

For seeds 0-5 of 30 s runs it prints, over the last 10 s, the largest attitude error of the
vehicle (against R*), its largest position error, the attitude and position estimates' largest
errors and the gyro bias estimate's largest error, for: the raw noisy measurements
(``paper-case1-disturbed``), the filters (``paper-case1-observer``), the filters without bias
estimation (``k_I = 0``), the position-aided accelerometer reference, and two runs that locate
the floor: the filters with noise-free accelerometer and magnetometer, the raw controller with
the attitude noise alone, and the true state under the plant disturbance alone. It writes that table (``observers/accuracy.csv``), one ``compare``
table of raw against filtered against bias-off runs (``observers/compare/table.md``) and the
estimation errors over time (``observers/estimation.png``).
"""

import equinox as eqx
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
from _output import output_dir

import vtolpc as vp
from vtolpc.estimation import Observer, PositionKalmanFilter
from vtolpc.model.disturbances import MeasurementNoise
from vtolpc.model.sensors import Accelerometer, Magnetometer, Sensors
from vtolpc.plots import plot_estimation_errors

out = output_dir() / "observers"
out.mkdir(parents=True, exist_ok=True)
raw = vp.get_scenario("paper-case1-disturbed")
filters = vp.get_scenario("paper-case1-observer")
p = filters.perturbations
att, pos, s = p.estimator.attitude, p.estimator.position, p.sensors


def variant(sc, name, **perturbations):
    """``sc`` renamed, with some of its perturbations changed (validated again)."""
    return sc.replace(name=name, perturbations=sc.perturbations.replace(**perturbations))


bias_off = variant(
    filters, "observer-bias-off", estimator=eqx.tree_at(lambda e: e.attitude.k_I, p.estimator, jnp.asarray(0.0))
)
# the rotated accelerometer's error as a Kalman state: its walk is the tilt drift g sigma_g the gyro's noise causes
walk = 9.81 * float(s.gyro.noise_density)
aided = variant(
    filters,
    "observer-position-aided",
    estimator=Observer(att, PositionKalmanFilter(float(pos.accel_std), float(pos.position_std), accel_error_walk=walk)),
)
quiet = Sensors(s.gyro, Accelerometer(0.0), Magnetometer(noise=0.0, rate=s.mag.rate), s.position, imu_rate=s.imu_rate)
floor_filters = variant(filters, "observer-exact-directions", sensors=quiet)
floor_raw = variant(raw, "raw-attitude-noise-only", measurement=MeasurementNoise(attitude_bound=0.5, rate=1000.0))
plant_only = variant(raw, "plant-disturbance-only", measurement=None)


def angle_deg(A, B):
    """The geodesic angle (deg) between stacks of rotations."""
    c = (np.trace(np.einsum("...ji,...jk->...ik", A, B), axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def last_10_s(sc, seed):
    """The errors over the last 10 s of a 30 s run (the estimate's only with an estimator)."""
    traj = sc.simulate(timing=vp.Timing(30.0, 1e-3), seed=seed)  # its plant and perturbations, this seed
    late = np.asarray(traj.t) >= 20.0
    R, x = np.asarray(traj.R)[late], np.asarray(traj.x)[late]
    row = {
        "attitude_deg": angle_deg(R, np.asarray(sc.target.attitude)).max(),
        "position_m": np.linalg.norm(x - np.asarray(sc.target.position), axis=1).max(),
    }
    d = traj.diagnostics
    if "estimate_R" in d:
        row["estimate_attitude_deg"] = angle_deg(np.asarray(d["estimate_R"])[late], R).max()
        row["estimate_position_m"] = np.linalg.norm(np.asarray(d["estimate_x"])[late] - x, axis=1).max()
        b = np.asarray(d["gyro_bias_estimate"])[late] - np.asarray(d["gyro_bias"])[late]
        row["bias_error_rad_s"] = np.linalg.norm(b, axis=1).max()
    return row, traj


columns = ["attitude_deg", "position_m", "estimate_attitude_deg", "estimate_position_m", "bias_error_rad_s"]
lines = ["run,seed," + ",".join(columns)]
runs = {}
for sc in (raw, filters, bias_off, aided, floor_filters, floor_raw, plant_only):
    rows = []
    for seed in range(6):
        row, traj = last_10_s(sc, seed)
        rows.append(row)
        lines.append(f"{sc.name},{seed}," + ",".join(f"{row[c]:.6g}" if c in row else "" for c in columns))
        if seed == 0 and sc in (filters, bias_off):
            runs[sc.name] = traj
    span = {c: (min(r[c] for r in rows), max(r[c] for r in rows)) for c in columns if c in rows[0]}
    print(f"{sc.name:26s}", "  ".join(f"{c} {lo:.3g}-{hi:.3g}" for c, (lo, hi) in span.items()))
(out / "accuracy.csv").write_text("\n".join(lines) + "\n")

# raw measurements, the filters and bias estimation off in one compare table (seed 0; each
# scenario's own timing: 30 s at 1 ms steps, of which the IMU's period is a whole number)
vp.compare(["paper"], [raw, filters, bias_off], out_dir=out / "compare")
plot_estimation_errors(runs, out / "estimation.png", title="paper-case1-observer, seed 0")

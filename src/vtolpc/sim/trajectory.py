"""Simulation results: a trajectory of states, inputs and controller diagnostics."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from vtolpc.control.state import ControllerState
from vtolpc.geometry.types import Matrix3Like, Vector3Like

__all__ = ["Trajectory"]

# Array fields saved to .npz, in order; ``omega``, ``thrust`` and ``torque`` are the file names of
# ``w``, ``u`` and ``tau``.
_FILE_NAMES = {"w": "omega", "u": "thrust", "tau": "torque"}
_DIAGNOSTICS = ("Td", "Rr", "wr", "wr_dot", "Rt", "wt", "tau_d", "x_ref", "psi_ref")


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A closed-loop trajectory sampled at the plant step (``N`` samples).

    Attributes
    ----------
    t : (N,) time, s.
    x, v : (N, 3) position (m) and velocity (m/s), inertial frame, e3 down.
    R : (N, 3, 3) attitude (body to inertial).
    w : (N, 3) body angular velocity, rad/s.
    z : ControllerState of (N, ...) arrays
        The controller's internal state at each sample, by part: ``z.feedback`` (a composition's
        ``"pmpc"`` and ``"extraction"`` states, a baseline's integrators and filters), ``z.goal``
        (the clock of a reference, the path parameter and its rate), ``z.logic`` and ``z.jumps``
        (a hybrid law's logic and jump count).
    u : (N,) thrust applied over ``[t_k, t_k+1)`` (N).
    tau : (N, 3) torque applied over ``[t_k, t_k+1)`` (N m).
    diagnostics : dict of (N, ...) arrays: ``Td, Rr, wr, wr_dot, Rt, wt, tau_d`` of the controller
        evaluation that produced ``u, tau`` (in digital mode, the last sample's); a tracking run
        adds the reference ``x_ref`` (N, 3) and ``psi_ref`` (N,) at ``t``.
    meta : dict, JSON-serialisable description of the run (scenario, parameters, version).
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    R: np.ndarray
    w: np.ndarray
    z: ControllerState
    u: np.ndarray
    tau: np.ndarray
    diagnostics: dict
    meta: dict = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    # ----------------------------------------------------------------- derived signals
    @property
    def speed(self) -> np.ndarray:
        """``|v|`` (m/s)."""
        return np.linalg.norm(self.v, axis=-1)

    def position_error(self, target_position: Vector3Like | None = None) -> np.ndarray:
        """``|x - x*|`` (m); unless ``target_position`` is given, ``x*`` is the reference ``x*(t)``
        of a tracking run (``diagnostics['x_ref']``), else the set point ``meta['target']``."""
        if target_position is None and "x_ref" in self.diagnostics:
            return np.linalg.norm(self.x - np.asarray(self.diagnostics["x_ref"]), axis=-1)
        xs = np.asarray(
            self.meta.get("target", {}).get("position", np.zeros(3)) if target_position is None else target_position
        )
        return np.linalg.norm(self.x - xs, axis=-1)

    def attitude_error_deg(self, target_attitude: Matrix3Like | None = None) -> np.ndarray:
        """Geodesic angle between ``R`` and ``R*`` (degrees); unless ``target_attitude`` is given,
        a tracking run (``diagnostics['x_ref']``) measures the attitude error of eq. (8), the angle
        of ``Rt = Rr^T R`` (``diagnostics['Rt']``), ``Rr`` being the attitude the reference needs
        once the vehicle is on it."""
        if target_attitude is None and "x_ref" in self.diagnostics:
            M = np.asarray(self.diagnostics["Rt"])
        else:
            Rs = np.asarray(
                self.meta.get("target", {}).get("attitude", np.eye(3)) if target_attitude is None else target_attitude
            )
            M = np.einsum("ji,njk->nik", Rs, self.R)
        s = 0.5 * np.linalg.norm(
            np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], -1), axis=-1
        )
        c = 0.5 * (np.trace(M, axis1=1, axis2=2) - 1.0)
        return np.degrees(np.arctan2(s, c))

    # ----------------------------------------------------------------- the controller state
    def state_layout(self) -> dict:
        """The parts of :attr:`z` and their shapes per sample (``meta['controller_state']``):
        ``{"feedback": {name: shape}, "goal": {name: shape}, "logic": shape, "jumps": shape}``."""
        shape = lambda a: list(np.shape(a)[1:])  # noqa: E731
        z = self.z
        return {
            "feedback": {k: shape(v) for k, v in z.feedback.items()},
            "goal": {k: shape(v) for k, v in z.goal.items()},
            "logic": shape(z.logic),
            "jumps": shape(z.jumps),
        }

    @property
    def jumps(self) -> np.ndarray:
        """The jump count of a hybrid law at each sample (N,); zeros for a smooth controller."""
        return np.asarray(self.z.jumps)

    # ----------------------------------------------------------------- input / output
    def _arrays(self) -> dict:
        out = {}
        for f in ("t", "x", "v", "R", "w", "u", "tau"):
            out[_FILE_NAMES.get(f, f)] = np.asarray(getattr(self, f))
        for name, part in self.z.named().items():
            out[f"z.{name}"] = np.asarray(part)
        for k in _DIAGNOSTICS:
            if k in self.diagnostics:
                out[k] = np.asarray(self.diagnostics[k])
        return out

    def _file_meta(self) -> dict:
        """``meta`` as written to a file: with the layout of :attr:`z` (:meth:`state_layout`)."""
        return {**self.meta, "controller_state": self.state_layout()}

    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``.npz`` (all arrays plus ``meta`` as a JSON string) or ``.csv`` by suffix.

        The controller state is saved by part, one array per name: ``z.pmpc``, ``z.extraction``,
        ``z.clock`` (a reference's), ``z.theta``, ``z.theta_rate`` (a path's), ``z.logic``,
        ``z.jumps``, a baseline's own parts (``z.velocity_integral``, ...); ``meta`` records which
        part is which (``meta['controller_state']``).

        The ``.npz`` is not compressed: float64 trajectories compress by about a fifth only
        (3.7 MB instead of 4.5 MB for 10 s at 1 kHz), while deflating them takes longer than the
        simulation (0.1-1 s against 0.02 s); compress the file afterwards where space matters
        (:func:`numpy.load` reads either)."""
        path = Path(path)
        if path.suffix == ".npz":
            np.savez(path, meta=np.array(json.dumps(self._file_meta())), **self._arrays())
        elif path.suffix == ".csv":
            self.to_csv(path)
        else:
            raise ValueError(f"unknown trajectory file type {path.suffix!r}: use .npz or .csv.")
        return path

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write one row per sample: ``t, x, y, z, vx, vy, vz, R11..R33, wx, wy, wz, thrust,
        tau1..tau3`` and the controller state by part, a column per entry named ``z.NAME`` for a
        scalar part (``z.clock``, ``z.jumps``) and ``z.NAME1``, ``z.NAME2``, ... for a vector
        (``z.pmpc1..3``, ``z.logic1``); ``meta`` goes to a ``# meta:`` comment line."""
        path = Path(path)
        n = len(self)
        cols = [
            self.t[:, None],
            self.x,
            self.v,
            self.R.reshape(n, 9),
            self.w,
            self.u[:, None],
            self.tau,
        ]
        names = (
            ["t", "x", "y", "z", "vx", "vy", "vz"]
            + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
            + ["wx", "wy", "wz", "thrust", "tau1", "tau2", "tau3"]
        )
        for name, part in self.z.named().items():
            a = np.asarray(part).reshape(n, -1)
            if a.shape[1] == 0:
                continue
            cols.append(a)
            names += [f"z.{name}"] if np.ndim(part) == 1 else [f"z.{name}{i + 1}" for i in range(a.shape[1])]
        header = "# meta: " + json.dumps(self._file_meta()) + "\n" + ",".join(names)
        np.savetxt(path, np.concatenate(cols, axis=1), delimiter=",", header=header, comments="", fmt="%.17g")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        """Read a trajectory written by :meth:`save` to ``.npz``."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"Trajectory.load reads .npz files, got {path.name!r}.")
        with np.load(path, allow_pickle=False) as data:
            inv = {v: k for k, v in _FILE_NAMES.items()}
            fields = {inv.get(k, k): data[k] for k in ("t", "x", "v", "R", "omega", "thrust", "torque")}
            diagnostics = {k: data[k] for k in _DIAGNOSTICS if k in data.files}
            meta = json.loads(str(data["meta"]))
            layout = meta.get("controller_state")
            if layout is None:
                raise ValueError(
                    f"{path.name} has no controller_state in its meta: it was written by an older vtolpc, "
                    "whose controller state had no named parts; simulate it again."
                )
            n = len(fields["t"])
            part = lambda name: data[f"z.{name}"]  # noqa: E731
            z = ControllerState(
                feedback={k: part(k) for k in layout["feedback"]},
                goal={k: part(k) for k in layout["goal"]},
                logic=part("logic") if "z.logic" in data.files else np.zeros((n, 0)),
                jumps=part("jumps") if "z.jumps" in data.files else np.zeros(n),
            )
        return cls(diagnostics=diagnostics, meta=meta, z=z, **fields)

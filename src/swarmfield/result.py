"""The result of a simulation: trajectories, diagnostics and provenance."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Scenario

__all__ = ["SimulationResult", "package_versions", "read_trajectory"]


def package_versions() -> dict[str, str]:
    """Versions of swarmfield and the libraries that shape its numbers."""
    out = {}
    for name in ("swarmfield", "numpy", "pydantic", "pyyaml", "pyarrow", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    import platform

    out["python"] = platform.python_version()
    return out


@dataclass
class SimulationResult:
    """One swarm's run. Samples are at t_n = n dt, n = 0..T, one per step.

    Attributes
    ----------
    t : (S,) s, sample times (S = T + 1).
    positions, velocities : (S, N, 3), m and m/s.
    acceleration : (S, N, 3), m/s^2
        The applied u_i/m_i (after saturation; held value if sampled) at t_n.
    desired_acceleration : (S, N, 3), m/s^2
        The law's command before saturation at t_n.
    saturated : (S, N) bool, the bound was active at t_n.
    neighbour : (S, N) int, nearest neighbour at t_n (-1: none).
    obstacle : (S, N) int, nearest obstacle at t_n (-1: none).
    target_index : (S,) int, which target was active at t_n.
    V, V_r, V_o, dV_r, dV_o : (S, N)
        Lyapunov function V_i (Eq. 2.44), potentials and their time
        derivatives at t_n, as the law computed them.
    mass, security_distance, obstacle_clearance, max_acceleration : (N,)
    obstacles : (M, 3) obstacle positions, m.
    targets : (K, 3) target velocities, m/s, in scenario order.
    k : attractive gain, 1/s.
    dt : step, s.
    convergence_tolerance : eps of Eq. 2.42, m^2/s^2.
    scenario : the validated scenario that made the run.
    seed : the seed of the run's random generator.
    versions : package versions.
    """

    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    acceleration: np.ndarray
    desired_acceleration: np.ndarray
    saturated: np.ndarray
    neighbour: np.ndarray
    obstacle: np.ndarray
    target_index: np.ndarray
    V: np.ndarray
    V_r: np.ndarray
    V_o: np.ndarray
    dV_r: np.ndarray
    dV_o: np.ndarray
    mass: np.ndarray
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray
    obstacles: np.ndarray
    targets: np.ndarray
    k: float
    dt: float
    convergence_tolerance: float
    scenario: "Scenario"
    seed: int
    versions: dict[str, str] = field(default_factory=package_versions)

    @property
    def n_agents(self) -> int:
        return self.positions.shape[1]

    @property
    def target_velocity(self) -> np.ndarray:
        """(S, 3) the target velocity active at each sample, m/s."""
        return self.targets[self.target_index]

    # ------------------------------------------------------------ output
    _COLUMNS = (
        "t", "agent", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az",
        "saturated", "neighbour", "obstacle", "target_index", "V", "V_r", "V_o",
    )

    def to_arrow(self):
        """The trajectory as a long-format ``pyarrow.Table``, one row per (sample, agent).

        Columns: ``t`` (s), ``agent`` (0-based), ``x y z`` (m), ``vx vy vz``
        (m/s), ``ax ay az`` (applied u/m, m/s^2), ``saturated``,
        ``neighbour``, ``obstacle``, ``target_index``, ``V``, ``V_r``,
        ``V_o``. Schema metadata: ``swarmfield.scenario`` (YAML),
        ``swarmfield.versions`` and ``swarmfield.seed`` (JSON).
        """
        import pyarrow as pa

        from .scenario import scenario_to_yaml

        S, N = self.saturated.shape
        cols = {
            "t": np.repeat(self.t, N),
            "agent": np.tile(np.arange(N, dtype=np.int32), S),
        }
        for name, arr in (("x", self.positions), ("v", self.velocities), ("a", self.acceleration)):
            for d, axis in enumerate("xyz"):
                cols[name + axis if name != "x" else axis] = arr[:, :, d].ravel()
        cols["saturated"] = self.saturated.ravel()
        cols["neighbour"] = self.neighbour.ravel().astype(np.int32)
        cols["obstacle"] = self.obstacle.ravel().astype(np.int32)
        cols["target_index"] = np.repeat(self.target_index, N).astype(np.int32)
        for name in ("V", "V_r", "V_o"):
            cols[name] = getattr(self, name).ravel()
        table = pa.table({k: cols[k] for k in self._COLUMNS})
        meta = {
            "swarmfield.scenario": scenario_to_yaml(self.scenario),
            "swarmfield.versions": json.dumps(self.versions),
            "swarmfield.seed": json.dumps(self.seed),
        }
        return table.replace_schema_metadata(meta)

    def write_parquet(self, path: str | Path) -> None:
        """Write :meth:`to_arrow` as a Parquet file."""
        import pyarrow.parquet as pq

        pq.write_table(self.to_arrow(), str(path))


def read_trajectory(path: str | Path):
    """Read a trajectory written by :meth:`SimulationResult.write_parquet`.

    Returns
    -------
    table : pyarrow.Table
    scenario_yaml : str
    versions : dict
    """
    import pyarrow.parquet as pq

    table = pq.read_table(str(path))
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    return table, meta.get("swarmfield.scenario", ""), json.loads(meta.get("swarmfield.versions", "{}"))

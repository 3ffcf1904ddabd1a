"""The result of a simulation: trajectories, diagnostics and provenance."""

from __future__ import annotations

import json
import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from swarmfield.extras import require
from swarmfield.laws.shapes import formation_plan
from swarmfield.scenario.generators import build_swarm, target_array
from swarmfield.scenario.load import load_scenario, scenario_to_yaml

if TYPE_CHECKING:  # pragma: no cover
    from swarmfield.config.scenario import Scenario

__all__ = ["SimulationResult", "package_versions", "read_trajectory", "read_result"]


def package_versions() -> dict[str, str]:
    """Versions of swarmfield and the libraries that shape its numbers."""
    out = {}
    for name in ("swarmfield", "numpy", "pydantic", "pyyaml", "pyarrow", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"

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
    filtered : (S, N) bool, the safety filter changed the command at t_n
        (all false without a filter).
    infeasible : (S, N) bool, the filter's constraints and the bound could
        not all be met at t_n (its fallback was applied).
    limited : (S, N) bool, a vehicle limit changed the command at t_n
        (:mod:`swarmfield.dynamics.vehicles`; all false for point masses).
    failsafe : (S, N) bool, the sensing failsafe was in command at t_n;
    info_age : (S, N) s, the age of each agent's neighbour information
        (:mod:`swarmfield.sensing.perception`; false and zero with perfect sensing).
    jammed : (S, N) bool, the agent was jammed at t_n (held by the safety filter for longer
        than the jam time, :mod:`swarmfield.safety.jams`; all false without jam detection).
    attitude, rotor_speeds : (S, N, 4), a rigid body's (``swarm.vehicle: rotorpy``) attitude
        quaternion [x, y, z, w] (body to world) and rotor speeds (rad/s); NaN for agents of other
        vehicles, None where no vehicle has them
    shortfall : (S, N) bool, the agent's sensing could not give every neighbour within reach of
        the filter and it braked (:mod:`swarmfield.safety.coverage`; all false where it always can).
        Not written to trajectory files.
    neighbour : (S, N) int, nearest neighbour at t_n (-1: none).
    obstacle : (S, N) int, nearest obstacle at t_n (-1: none).
    target_index : (S,) int, which target was active at t_n.
    V, V_r, V_o, dV_r, dV_o : (S, N)
        Lyapunov function V_i (Eq. 2.44), potentials and their time
        derivatives at t_n, as the law computed them.
    mass, security_distance, obstacle_clearance, max_acceleration : (N,)
    obstacles : (M, 3) obstacle positions, m.
    targets : (K, 3) target velocities, m/s, in scenario order; (K, N, 3)
        when a target gives each formation group its own.
    k : attractive gain, 1/s.
    dt : step, s.
    convergence_tolerance : eps of Eq. 2.42, m^2/s^2.
    scenario : the validated scenario that made the run.
    seed : the seed of the run's random generator.
    versions : package versions.
    formation : :class:`~swarmfield.laws.shapes.FormationPlan` or None, the
        shapes the commands gave (slots as assigned), per target index.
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
    scenario: Scenario
    seed: int
    versions: dict[str, str] = field(default_factory=package_versions)
    agents: np.ndarray | None = None
    record_every: int = 1
    online: object | None = None
    trajectory_file: str | None = None
    filtered: np.ndarray | None = None
    infeasible: np.ndarray | None = None
    limited: np.ndarray | None = None
    failsafe: np.ndarray | None = None
    info_age: np.ndarray | None = None
    jammed: np.ndarray | None = None
    shortfall: np.ndarray | None = None
    attitude: np.ndarray | None = None
    rotor_speeds: np.ndarray | None = None
    formation: object | None = None

    @property
    def n_agents(self) -> int:
        """Agents in the swarm (not only those recorded)."""
        return len(self.security_distance)

    @property
    def complete(self) -> bool:
        """Whether every agent was recorded at every step, in memory (so metrics can use the arrays)."""
        return self.agents is None and self.record_every == 1 and self.positions is not None

    @property
    def target_velocity(self) -> np.ndarray:
        """(S, 3) the target velocity active at each sample, m/s ((S, N, 3) per group)."""
        return self.targets[self.target_index]

    # ------------------------------------------------------------ output
    def to_arrow(self):
        """The trajectory as a long-format ``pyarrow.Table``, one row per (sample, agent).

        Columns: ``t`` (s), ``agent`` (0-based), ``x y z`` (m), ``vx vy vz``
        (m/s), ``ax ay az`` (applied u/m, m/s^2), ``saturated``,
        ``filtered``, ``infeasible``, ``limited``, ``failsafe``, ``info_age`` (s), ``neighbour``, ``obstacle``, ``target_index``, ``V``, ``V_r``,
        ``V_o``. Schema metadata: ``swarmfield.scenario`` (YAML),
        ``swarmfield.versions`` and ``swarmfield.seed`` (JSON).
        """
        agents = np.arange(self.positions.shape[1]) if self.agents is None else self.agents
        arrays = {name: getattr(self, name) for name in TABLE_FIELDS}
        return trajectory_table(self.t, agents, arrays).replace_schema_metadata(
            trajectory_metadata(self.scenario, self.versions, self.seed)
        )

    def to_pandas(self):
        """The trajectory as a long-format ``pandas.DataFrame``: the columns of :meth:`to_arrow`.

        Needs pandas (the ``frames`` extra: ``pip install "swarmfield[frames]"``, in a clone ``".[frames]"``). The scenario, versions and seed are in
        ``df.attrs``.
        """
        require("pandas", "SimulationResult.to_pandas")  # the frames extra; pyarrow converts to it
        df = self.to_arrow().to_pandas()
        df.attrs.update(self._attrs())
        return df

    def to_xarray(self):
        """The record as an ``xarray.Dataset`` with labelled dims ``sample``, ``agent`` and ``axis``.

        Coordinates: ``t`` (s) along ``sample``, the agent ids along ``agent``, ``x y z`` along
        ``axis``. Every recorded field is a variable (vectors over ``(sample, agent, axis)``,
        flags and scalars over ``(sample, agent)``, ``target_index`` over ``sample``); the per-agent
        parameters are over ``agent``. ``attrs``: the scenario (YAML), versions (JSON), seed, dt
        and k. Needs xarray (the ``frames`` extra); a streamed run has no arrays
        (read its file with :func:`read_result` first).
        """
        xr = require("xarray", "SimulationResult.to_xarray")  # the frames extra
        if self.positions is None:
            raise ValueError("this result holds no arrays (it was streamed): read_result(its file) first")
        agents = np.arange(self.positions.shape[1]) if self.agents is None else np.asarray(self.agents)
        data = {}
        # every per-agent field of a record: the trajectory file's, and the law's command and rates
        fields = [f for f in TABLE_FIELDS if f != "target_index"] + ["desired_acceleration", "dV_r", "dV_o"]
        for name in fields:
            value = getattr(self, name)
            if value is not None:
                data[name] = (("sample", "agent", "axis") if value.ndim == 3 else ("sample", "agent"), value)
        if self.target_index is not None:
            data["target_index"] = (("sample",), self.target_index)
        for name in ("mass", "security_distance", "obstacle_clearance", "max_acceleration"):
            data[name] = (("agent",), np.asarray(getattr(self, name))[agents])  # (N,): the recorded agents
        attrs = {**self._attrs(), "dt": self.dt, "k": self.k}
        return xr.Dataset(data, coords={"t": ("sample", self.t), "agent": agents, "axis": ["x", "y", "z"]}, attrs=attrs)

    def _attrs(self) -> dict:
        meta = trajectory_metadata(self.scenario, self.versions, self.seed)
        return {"scenario": meta["swarmfield.scenario"], "versions": meta["swarmfield.versions"], "seed": self.seed}

    def write_parquet(self, path: str | Path) -> None:
        """Write :meth:`to_arrow` as a Parquet file."""

        pq.write_table(self.to_arrow(), str(path))


#: The per-sample fields a trajectory file holds (see :func:`trajectory_table`).
TABLE_FIELDS = (
    "positions",
    "velocities",
    "acceleration",
    "saturated",
    "filtered",
    "infeasible",
    "limited",
    "failsafe",
    "info_age",
    "jammed",
    "neighbour",
    "obstacle",
    "target_index",
    "V",
    "V_r",
    "V_o",
)


def trajectory_metadata(scenario, versions: dict, seed: int) -> dict:
    """Schema metadata of a trajectory file: the scenario (YAML), versions and seed (JSON)."""

    return {
        "swarmfield.scenario": scenario_to_yaml(scenario),
        "swarmfield.versions": json.dumps(versions),
        "swarmfield.seed": json.dumps(seed),
    }


def trajectory_table(t: np.ndarray, agents: np.ndarray, arrays: dict):
    """Long-format table of samples ``t`` (S,) for ``agents`` (n,); ``arrays`` map TABLE_FIELDS to (S, n, ...)."""

    S, n = len(t), len(agents)
    cols = {"t": np.repeat(t, n), "agent": np.tile(np.asarray(agents, dtype=np.int32), S)}
    for name, prefix in (("positions", ""), ("velocities", "v"), ("acceleration", "a")):
        for d, axis in enumerate("xyz"):
            cols[prefix + axis] = np.ascontiguousarray(arrays[name][:, :, d]).ravel()
    for name in ("saturated", "filtered", "infeasible", "limited", "failsafe", "info_age", "jammed"):
        cols[name] = np.asarray(arrays[name]).ravel()
    cols["neighbour"] = np.asarray(arrays["neighbour"]).ravel().astype(np.int32)
    cols["obstacle"] = np.asarray(arrays["obstacle"]).ravel().astype(np.int32)
    cols["target_index"] = np.repeat(np.asarray(arrays["target_index"]), n).astype(np.int32)
    for name in ("V", "V_r", "V_o"):
        cols[name] = np.asarray(arrays[name]).ravel()
    return pa.table(cols)


def read_trajectory(path: str | Path):
    """Read a trajectory written by :meth:`SimulationResult.write_parquet`.

    Returns
    -------
    table : pyarrow.Table
    scenario_yaml : str
    versions : dict
    """

    table = pq.read_table(str(path))
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    return table, meta.get("swarmfield.scenario", ""), json.loads(meta.get("swarmfield.versions", "{}"))


def read_result(path: str | Path) -> SimulationResult:
    """Rebuild a (partial) :class:`SimulationResult` from a trajectory file, e.g. to plot it.

    It holds the recorded samples of the recorded agents; the per-agent
    parameters come from the embedded scenario. Fields the file does not
    hold (``desired_acceleration``, ``dV_r``, ``dV_o``) are None.
    """

    table, scenario_yaml, versions = read_trajectory(path)
    scn = load_scenario(yaml.safe_load(scenario_yaml))
    sw = build_swarm(scn)
    agents = np.unique(table.column("agent").to_numpy())
    n = len(agents)
    t = table.column("t").to_numpy()[::n]
    S = len(t)

    def col(name):
        if name not in table.column_names:  # a file from before the column existed
            return None
        return table.column(name).to_numpy().reshape(S, n)

    vec = {
        name: np.stack([col(prefix + a) for a in "xyz"], axis=-1)
        for name, prefix in (("positions", ""), ("velocities", "v"), ("acceleration", "a"))
    }
    steps = np.round(t / scn.dt).astype(int)
    every = int(steps[1] - steps[0]) if S > 1 else 1
    return SimulationResult(
        t=t,
        **vec,
        desired_acceleration=None,
        saturated=col("saturated"),
        neighbour=col("neighbour"),
        obstacle=col("obstacle"),
        target_index=col("target_index")[:, 0],
        V=col("V"),
        V_r=col("V_r"),
        V_o=col("V_o"),
        dV_r=None,
        dV_o=None,
        filtered=col("filtered"),
        infeasible=col("infeasible"),
        limited=col("limited"),
        failsafe=col("failsafe"),
        info_age=col("info_age"),
        jammed=col("jammed"),
        mass=sw.mass,
        security_distance=sw.security_distance,
        obstacle_clearance=sw.obstacle_clearance,
        max_acceleration=sw.max_acceleration,
        obstacles=np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3),
        targets=target_array(scn),
        k=scn.controller.k,
        dt=scn.dt,
        convergence_tolerance=scn.convergence_tolerance,
        scenario=scn,
        seed=scn.seed,
        versions=versions,
        agents=None if n == sw.n and every == 1 else agents,
        record_every=every,
        formation=formation_plan(scn, sw.positions),
    )

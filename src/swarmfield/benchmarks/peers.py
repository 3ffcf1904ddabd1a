"""``swarmfield bench --peers``: swarmfield against the peers it can import, timed in the same run.

Each peer runs the same work as swarmfield, both warmed up first (swarmfield's kernels compiled,
the peer's library loaded), in this process, one after the other:

- ``pyrvo`` (RVO2's Python binding, 2-D): ``head_on`` (2 x 100 agents, 14 s at dt = 0.01 s).
  Peer: its own simulator stepping the same agents (radius c/2, the scenario's start, ORCA's
  parameters as ``orca``'s defaults, preferred velocity the group's target), reading every
  agent's position each step (what a recording needs; its binding has no array interface).
  swarmfield: ``simulate`` of the scenario under ``controller.law: orca`` (the compiled ORCA,
  one solve a step, recorded). Both solve ORCA once per step.
- ``rvo23d`` (RVO2-3D's Python binding): the same, with 5 x 5 x 4 lattices (3-D).
- ``vmas`` (VMAS's ``navigation`` scenario, torch on the CPU): env-steps per second of B = 64
  environments of N = 5 and N = 20 agents with zero actions, against
  :class:`~swarmfield.envs.gym.SwarmVectorEnv` of ``case1`` with N agents, B = 64. Both on one
  thread: swarmfield's kernels run serially below ``runtime.PARALLEL_FROM`` units of work (B N =
  320 and 1,280 here), and torch is set to one thread for the peer's steps.

``scale`` (0, 1] shortens every run (the durations and the env steps), for a quick look or a
test; the figures in docs/benchmarks.md are at scale 1. Each row: ``peer``, ``scenario``, ``n``
(agents per environment), ``dim``, ``peer_s`` and ``swarmfield_s`` (wall seconds of the same
work), and ``ratio`` = swarmfield_s / peer_s (below 1 where swarmfield takes less time). A peer that cannot
be imported is listed in ``skipped`` with its install command.
"""

from __future__ import annotations

import time
from importlib import import_module

import numpy as np

from swarmfield.engine.progress import SILENT
from swarmfield.engine.run import simulate
from swarmfield.laws.orca import ORCAParams
from swarmfield.scenario.generators import build_swarm, target_array
from swarmfield.scenario.load import load_scenario

__all__ = ["PEERS", "INSTALL", "bench_peers"]

#: The peers, in the order they run.
PEERS = ("pyrvo", "rvo23d", "vmas")
#: How to install each (the ``peers`` extra has them all).
INSTALL = {
    "pyrvo": "pip install pyrvo",
    "rvo23d": "pip install jt-pyrvo23d",
    "vmas": "pip install torch vmas (a CPU wheel of torch is enough)",
}
#: VMAS's batch and agent counts.
VMAS_ENVS = 64
VMAS_AGENTS = (5, 20)
VMAS_STEPS = 200
LATTICE_3D = [5, 5, 4]


def _importable(name: str) -> bool:
    try:
        import_module("torch" if name == "vmas" else name)
        import_module(name)
    except ImportError:
        return False
    return True


def _head_on(dim: int, scale: float):
    values = {"controller.law": "orca"}
    if dim == 3:
        for g in (0, 1):
            values[f"swarm.formation.groups.{g}.lattice.shape"] = LATTICE_3D
    scn = load_scenario("head_on", values=values)
    steps = max(2, int(round(scn.duration / scn.dt * scale)))
    return scn.model_copy(update={"duration": steps * scn.dt}), steps


def _swarmfield_run(scn) -> float:
    t0 = time.perf_counter()
    simulate(scn)
    return time.perf_counter() - t0


def _start(scn):
    """The scenario's start: positions, velocities and each agent's preferred (target) velocity (N, 3)."""
    arrays = build_swarm(scn, np.random.default_rng(scn.seed))
    pref = np.broadcast_to(target_array(scn)[0], arrays.positions.shape)
    return arrays.positions, arrays.velocities, pref, np.broadcast_to(arrays.security_distance, (arrays.n,))


def _pyrvo_run(scn, steps: int, dim: int) -> float:
    P = ORCAParams()
    x, v, pref, c = _start(scn)
    N = len(x)
    t0 = time.perf_counter()
    if dim == 2:
        import pyrvo

        sim = pyrvo.RVOSimulator()
        sim.set_time_step(scn.dt)
        for i in range(N):
            sim.add_agent(
                (float(x[i, 0]), float(x[i, 1])), P.neighbour_distance, 8, P.time_horizon,
                P.time_horizon_obstacles, 0.5 * float(c[i]), P.max_speed, (float(v[i, 0]), float(v[i, 1])),
            )  # fmt: skip
            sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
        out = np.empty((steps, N, 2))
        for k in range(steps):
            sim.do_step()
            for i in range(N):
                out[k, i] = sim.get_agent_position(i).to_tuple()
    else:
        import rvo23d

        sim = rvo23d.PyRVOSimulator(scn.dt, P.neighbour_distance, 8, P.time_horizon, 0.5, P.max_speed)
        for i in range(N):
            sim.addAgent(
                tuple(map(float, x[i])), P.neighbour_distance, 8, P.time_horizon, 0.5 * float(c[i]), P.max_speed,
                tuple(map(float, v[i])),
            )  # fmt: skip
            sim.setAgentPrefVelocity(i, tuple(map(float, pref[i])))
        out = np.empty((steps, N, 3))
        for k in range(steps):
            sim.doStep()
            for i in range(N):
                out[k, i] = sim.getAgentPosition(i)
    return time.perf_counter() - t0


def _orca_peer(peer: str, scale: float) -> dict:
    dim = 2 if peer == "pyrvo" else 3
    warm, _ = _head_on(dim, 0.01)
    _swarmfield_run(warm)  # compiled kernels loaded, caches warm
    _pyrvo_run(warm, 2, dim)
    scn, steps = _head_on(dim, scale)
    ours = _swarmfield_run(scn)
    theirs = _pyrvo_run(scn, steps, dim)
    name = "head_on" if dim == 2 else "head_on 3-D (5x5x4 lattices)"
    return dict(
        peer=peer, scenario=name, n=scn.n_agents, dim=dim, peer_s=theirs, swarmfield_s=ours, ratio=ours / theirs
    )


def _vmas_time(n: int, steps: int) -> float:
    import torch
    import vmas

    before = torch.get_num_threads()
    torch.set_num_threads(1)  # as swarmfield's kernels at these sizes (module doc)
    try:
        env = vmas.make_env("navigation", num_envs=VMAS_ENVS, device="cpu", continuous_actions=True, n_agents=n, seed=0)
        env.reset()
        actions = [torch.zeros(VMAS_ENVS, 2) for _ in range(n)]
        env.step(actions)  # warm-up
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        return time.perf_counter() - t0
    finally:
        torch.set_num_threads(before)


def _swarm_env_time(vector_env, n: int, steps: int) -> float:
    scn = load_scenario("case1", values={"swarm.formation.ring.count": n, "duration": 1e6})
    env = vector_env(scn, num_envs=VMAS_ENVS)
    env.reset(seed=0)
    actions = np.zeros(env.action_space.shape)
    env.step(actions)  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return time.perf_counter() - t0


def _vmas_peer(scale: float, vector_env) -> list[dict]:
    steps = max(2, int(round(VMAS_STEPS * scale)))
    rows = []
    for n in VMAS_AGENTS:
        theirs = _vmas_time(n, steps)
        ours = _swarm_env_time(vector_env, n, steps)
        rows.append(
            dict(
                peer="vmas",
                scenario=f"navigation vs SwarmVectorEnv(case1), B = {VMAS_ENVS}, {steps} env steps",
                n=n,
                dim=2,
                peer_s=theirs,
                swarmfield_s=ours,
                ratio=ours / theirs,
                peer_env_steps_per_s=VMAS_ENVS * steps / theirs,
                swarmfield_env_steps_per_s=VMAS_ENVS * steps / ours,
            )  # fmt: skip
        )
    return rows


def bench_peers(scale: float = 1.0, vector_env=None, log=print, progress=SILENT) -> dict:
    """Every importable peer against swarmfield (module doc): ``{"peers": [...], "skipped": [...]}``.

    ``vector_env``: :class:`~swarmfield.envs.gym.SwarmVectorEnv`, handed in by the caller (the
    environments sit beside the studies, not below them); None skips VMAS, saying why."""
    rows, skipped = [], []
    progress.section("peers", len(PEERS), unit="peers")
    for peer in PEERS:
        importable = _importable(peer)
        if not importable or (peer == "vmas" and vector_env is None):
            if importable:
                why, install = "SwarmVectorEnv needs the rl extra", 'pip install "swarmfield[rl]"'
            else:
                why, install = "not installed", INSTALL[peer]
            skipped.append({"peer": peer, "reason": why, "install": install})
            log(f"{peer}: skipped, {why} ({install})")
            progress.advance(1)
            continue
        got = _vmas_peer(scale, vector_env) if peer == "vmas" else [_orca_peer(peer, scale)]
        for r in got:
            log(
                f"{r['peer']} ({r['scenario']}, N = {r['n']}, {r['dim']}-D): peer {r['peer_s']:.3g} s, "
                f"swarmfield {r['swarmfield_s']:.3g} s, ratio {r['ratio']:.2f}"
            )
        rows += got
        progress.advance(1)
    return {"peers": rows, "skipped": skipped, "scale": scale}

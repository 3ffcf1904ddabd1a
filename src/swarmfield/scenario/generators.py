"""Turn a scenario's swarm section into arrays: initial state and parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from swarmfield.config.scenario import Scenario
from swarmfield.config.swarm import Generator, Lattice, RandomBox, Ring
from swarmfield.config.swarm import generator_count as _generator_count
from swarmfield.errors import ScenarioError
from swarmfield.scenario.start_file import read_start

__all__ = ["SwarmArrays", "build_swarm", "ring_formation", "random_formation", "lattice_formation", "target_array"]


@dataclass(frozen=True)
class SwarmArrays:
    """Initial state and per-agent parameters of one swarm of N agents.

    Attributes
    ----------
    positions, velocities : (N, 3) float64, m and m/s
    mass : (N,) kg
    security_distance : (N,) c_i, m
    obstacle_clearance : (N,) b_i, m
    max_acceleration : (N,) u_max/m_i, m/s^2; ``inf`` where unbounded
    """

    positions: np.ndarray
    velocities: np.ndarray
    mass: np.ndarray
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray

    @property
    def n(self) -> int:
        return len(self.positions)


def ring_formation(ring: Ring) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the thesis's ring (Sec. 2.4).

    x_i = r cos(i theta), y_i = r sin(i theta), z_i = 0, theta = 2 pi / N,
    i = 1..N; each agent flies at ``speed`` toward the centre.
    Returns two (N, 3) arrays.
    """
    i = np.arange(1, ring.count + 1)
    angle = 2.0 * np.pi * i / ring.count
    unit = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    positions = ring.radius * unit
    if any(ring.center):  # adding zeros would still be exact, but skip the work
        positions = positions + np.asarray(ring.center)
    return positions, -ring.speed * unit


def lattice_formation(lat: Lattice) -> tuple[np.ndarray, np.ndarray]:
    """A cubic lattice of ``shape`` points, ``spacing`` apart, centred on ``center``; all at ``velocity``.

    Agent order: the last axis fastest. Returns two (N, 3) arrays.
    """
    shape = list(lat.shape) + [1] * (3 - len(lat.shape))
    axes = [lat.spacing * (np.arange(k) - (k - 1) / 2.0) for k in shape]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    positions = grid + np.asarray(lat.center)
    return positions, np.broadcast_to(np.asarray(lat.velocity, dtype=np.float64), positions.shape).copy()


def random_formation(box: RandomBox, rng: np.random.Generator, field: str = "swarm.formation.random"):
    """Uniform in the box, by dart throwing when ``min_separation`` > 0 (seeded by ``rng``).

    Candidates are drawn in batches and accepted in draw order when no
    accepted agent is nearer than the separation, using a grid of cells at
    least that wide (O(N) expected). Raises :class:`ScenarioError` when the
    box cannot hold that many agents at that separation (after 50 batches).
    """
    size = np.asarray(box.size, dtype=np.float64)
    if np.any(size < 0):
        raise ScenarioError(f"{field}.size", "sides must not be negative")
    if box.count > 1 and not np.any(size > 0):
        raise ScenarioError(f"{field}.size", f"a box of no extent puts all {box.count} agents at one point")
    lo = np.asarray(box.center) - size / 2.0
    n = box.count
    if box.min_separation == 0.0:
        positions = lo + rng.random((n, 3)) * size
    else:
        dims_used = size > 0
        vol = float(np.prod(size[dims_used])) if dims_used.any() else 0.0
        d = int(dims_used.sum())
        cell = max(box.min_separation, (vol / n) ** (1.0 / d) if d else box.min_separation)
        ncell = np.maximum(np.floor(size / cell).astype(np.int64), 1)
        if np.prod(ncell.astype(float)) > 8.0 * n + 64:
            cell = box.min_separation * max(1.0, (np.prod(ncell.astype(float)) / (8.0 * n + 64)) ** (1 / 3))
            ncell = np.maximum(np.floor(size / cell).astype(np.int64), 1)
        head = np.full(int(np.prod(ncell)), -1, dtype=np.int64)
        nxt = np.empty(n, dtype=np.int64)
        positions = np.empty((n, 3))
        accepted = 0
        for _ in range(50):
            cand = lo + rng.random((max(2 * (n - accepted), 16), 3)) * size
            accepted = _dart_throw(cand, positions, accepted, (head, nxt), (lo, cell, ncell), box.min_separation)
            if accepted == n:
                break
        else:
            raise ScenarioError(
                f"{field}.min_separation",
                f"could not place {n} agents {box.min_separation} m apart in the box (placed {accepted})",
            )
    velocities = np.broadcast_to(np.asarray(box.velocity, dtype=np.float64), (n, 3)).copy()
    if box.velocity_noise > 0:
        # noise only along the box's extent: a flat box keeps a flat swarm
        velocities += rng.normal(0.0, box.velocity_noise, (n, 3)) * (size > 0)
    return positions, velocities


@njit(cache=True)
def _dart_throw(cand, out, accepted, links, grid, sep):  # pragma: no cover - compiled
    """The candidates at least ``sep`` from every accepted point appended to ``out``: ``links``
    (head, nxt) the accepted points' lists per cell, ``grid`` (lo, cell, ncell); the new count."""
    head, nxt = links
    lo, cell, ncell = grid
    n = out.shape[0]
    sep2 = sep * sep
    for m in range(cand.shape[0]):
        if accepted == n:
            break
        c = np.empty(3, dtype=np.int64)
        for d in range(3):
            c[d] = min(max(np.int64((cand[m, d] - lo[d]) / cell), 0), ncell[d] - 1)
        ok = True
        for dx in range(max(c[0] - 1, 0), min(c[0] + 1, ncell[0] - 1) + 1):
            for dy in range(max(c[1] - 1, 0), min(c[1] + 1, ncell[1] - 1) + 1):
                for dz in range(max(c[2] - 1, 0), min(c[2] + 1, ncell[2] - 1) + 1):
                    j = head[(dx * ncell[1] + dy) * ncell[2] + dz]
                    while j >= 0 and ok:
                        r0 = cand[m, 0] - out[j, 0]
                        r1 = cand[m, 1] - out[j, 1]
                        r2 = cand[m, 2] - out[j, 2]
                        if r0 * r0 + r1 * r1 + r2 * r2 < sep2:
                            ok = False
                        j = nxt[j]
        if ok:
            out[accepted] = cand[m]
            key = (c[0] * ncell[1] + c[1]) * ncell[2] + c[2]
            nxt[accepted] = head[key]
            head[key] = accepted
            accepted += 1
    return accepted


def _generate(g: Generator, rng: np.random.Generator, field: str):
    if g.ring is not None:
        return ring_formation(g.ring)
    if g.lattice is not None:
        return lattice_formation(g.lattice)
    return random_formation(g.random, rng, field + ".random")


def _per_agent(value, n: int, default: float | None = None) -> np.ndarray:
    if value is None:
        value = default
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()


def _check_distinct(positions: np.ndarray, field: str) -> None:
    """Coincident agents are an error (O(N log N): sorts the rows)."""
    order = np.lexsort(positions.T[::-1])
    srt = positions[order]
    same = np.flatnonzero(np.all(srt[1:] == srt[:-1], axis=1))
    if len(same):
        a, b = sorted((int(order[same[0]]), int(order[same[0] + 1])))
        raise ScenarioError(field, f"agents {a} and {b} coincide at {positions[a].tolist()}")


def build_swarm(scn: Scenario, rng: np.random.Generator | None = None) -> SwarmArrays:
    """The arrays of ``scn.swarm`` (see :class:`SwarmArrays`).

    ``rng`` is the run's generator (random formations draw from it); by
    default a fresh one seeded with ``scn.seed``.
    """
    sw = scn.swarm
    if sw.formation is not None:
        rng = np.random.default_rng(scn.seed) if rng is None else rng
        fm = sw.formation
        if fm.groups is None:
            positions, velocities = _generate(fm, rng, "swarm.formation")
        else:
            parts = [_generate(g, rng, f"swarm.formation.groups[{k}]") for k, g in enumerate(fm.groups)]
            positions = np.concatenate([p for p, _ in parts])
            velocities = np.concatenate([v for _, v in parts])
            _check_distinct(positions, "swarm.formation.groups")
    elif sw.start is not None:
        positions, velocities = (a.copy() for a in (sw._start if sw._start is not None else read_start(sw.start)))
    else:
        positions = np.array(sw.positions, dtype=np.float64).reshape(-1, 3)
        velocities = np.array(sw.velocities, dtype=np.float64).reshape(-1, 3)
    n = len(positions)
    c = _per_agent(sw.security_distance, n)
    return SwarmArrays(
        positions=positions,
        velocities=velocities,
        mass=_per_agent(sw.mass, n),
        security_distance=c,
        obstacle_clearance=c.copy() if sw.obstacle_clearance is None else _per_agent(sw.obstacle_clearance, n),
        max_acceleration=_per_agent(sw.max_acceleration, n, default=np.inf),
    )


def target_array(scn: Scenario) -> np.ndarray:
    """The scenario's target velocities, m/s: (K, 3), or (K, N, 3) when a target is given per group."""
    if not scn.per_agent_targets:
        return np.array([t.velocity for t in scn.targets], dtype=np.float64).reshape(-1, 3)

    sizes = (
        [_generator_count(g) for g in scn.swarm.formation.groups]
        if scn.swarm.formation is not None and scn.swarm.formation.groups
        else [scn.n_agents]
    )
    out = np.empty((len(scn.targets), sum(sizes), 3))
    for k, tgt in enumerate(scn.targets):
        if tgt.waypoint is not None:
            out[k] = np.nan  # state-dependent: swarmfield.scenario.targets.current_targets
        elif tgt.groups is None:
            out[k] = tgt.velocity
        else:
            out[k] = np.repeat(np.asarray(tgt.groups, dtype=np.float64), sizes, axis=0)
    return out

"""Helpers shared by the tests (import as ``from helpers import ...``)."""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import numpy as np


def random_state(rng: np.random.Generator, B: int, N: int, spread: float = 10.0):
    """Random positions (B, N, 3) with all pairs at least 1.5 m apart, and velocities."""
    x = np.empty((B, N, 3))
    for b in range(B):
        pts: list[np.ndarray] = []
        while len(pts) < N:
            p = rng.uniform(-spread, spread, 3)
            if all(np.linalg.norm(p - q) > 1.5 for q in pts):
                pts.append(p)
        x[b] = pts
    v = rng.normal(0.0, 5.0, (B, N, 3))
    return x, v


def batch_and_each_alone(scn, scales):
    """``scn``'s start scaled by each of ``scales`` as one batch: (the batch's results, the same batch
    with its metrics on the fly only, each swarm run alone as a batch of one)."""
    from swarmfield.engine.run import simulate, simulate_batch

    one = simulate(scn)
    x0 = np.stack([one.positions[0] * s for s in scales])
    v0 = np.broadcast_to(one.velocities[0], x0.shape).copy()
    alone = [simulate_batch(scn, x0[b : b + 1], v0[b : b + 1])[0] for b in range(len(x0))]
    return simulate_batch(scn, x0, v0), simulate_batch(scn, x0, v0, fields=()), alone


def crossing(side: int, duration: float, offset: float | None = None, **controller) -> dict:
    """Two side x side lattices 2 m apart crossing at 90 degrees at 5 m/s behind the filter, their
    centres ``offset`` (default 2 side + 2 m) before the crossing point (a scenario mapping;
    ``controller`` adds or replaces controller keys)."""
    offset = side * 2.0 + 2.0 if offset is None else offset
    lattice = {"shape": [side, side], "spacing": 2.0}
    return {
        "name": f"cross{side}",
        "description": f"two {side} x {side} lattices crossing at 90 degrees",
        "duration": duration,
        "dt": 0.05,
        "integrator": "rk4",
        "convergence_tolerance": 0.05,
        "swarm": {
            "formation": {
                "groups": [
                    {"lattice": {**lattice, "center": [-offset, 0, 0], "velocity": [5, 0, 0]}},
                    {"lattice": {**lattice, "center": [0, -offset, 0], "velocity": [0, 5, 0]}},
                ]
            },
            "mass": 1.0,
            "security_distance": 1.0,
            "max_acceleration": 10.0,
        },
        "controller": {
            "law": "thesis",
            "k": 5.0,
            "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
            "safety": "cbf",
            **controller,
        },
        "targets": [{"groups": [[5, 0, 0], [0, 5, 0]]}],
    }


def under_a_terminal(argv: list[str], cwd) -> str:
    """Everything ``swarmfield ARGV`` writes to a terminal: stdout and stderr on one pseudo-terminal,
    as a user at a terminal sees them (it must exit 0)."""
    leader, follower = pty.openpty()
    env = {**os.environ, "COLUMNS": "120", "TERM": "xterm-256color"}
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmfield", *argv], stdin=follower, stdout=follower, stderr=follower, cwd=cwd, env=env
    )
    os.close(follower)
    chunks = []
    while True:
        ready, _, _ = select.select([leader], [], [], 120)
        if not ready:  # nothing for two minutes: give up rather than hang the suite
            proc.kill()
            break
        try:
            data = os.read(leader, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(leader)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, text[-2000:]
    return text


def snapshot(folder):
    """Every file below ``folder`` and its bytes (None where ``folder`` is missing): a folder a
    refused command must leave as it was."""
    folder = Path(folder)
    if not folder.exists():
        return None
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}

"""What a run will cost, estimated before it allocates anything, and the refusal of what cannot fit.

A run holds the state and the per-agent parameters (O(N)), the working arrays of one step
(O(N), a few kilobytes per agent on the reference path), and, when the record is kept in
memory, the recorded samples (kept samples x recorded agents x the fields' bytes). A streamed
record (``run --out``) holds one chunk of samples. :func:`check_budget` compares the estimate
with the memory this machine has and refuses, with the estimate and the fix, what would end in
a ``MemoryError`` after minutes of work; it also refuses more than :data:`MAX_STEPS` steps.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from swarmfield.config.scenario import Scenario
from swarmfield.engine.recording import RECORDED_FIELDS, bytes_per_agent_sample, kept_count
from swarmfield.errors import ScenarioError

__all__ = ["MAX_STEPS", "RunEstimate", "step_count", "estimate", "check_budget", "machine_memory"]

#: Most steps a run may take: 10^8 steps of even two agents is about an hour and a half here.
MAX_STEPS = 10**8

#: Working memory of one step per agent and swarm (bytes): neighbours, the law's outputs, the
#: integrator's four stages, the metrics' per-agent accumulators (measured: about 2.5 kB on the
#: reference path at 10^4 agents; rounded up).
WORK_BYTES_PER_AGENT = 4096


@dataclass(frozen=True)
class RunEstimate:
    """The size of a run, before it starts.

    Attributes
    ----------
    steps : number of integration steps.
    agents : agents per swarm.
    kept_samples, recorded_agents : the record's samples and agents.
    record_bytes : memory of the record when it is kept in memory (0 when streamed).
    work_bytes : state, parameters and one step's working arrays.
    """

    steps: int
    agents: int
    kept_samples: int
    recorded_agents: int
    record_bytes: int
    work_bytes: int

    @property
    def total_bytes(self) -> int:
        """What the run needs at its peak, bytes."""
        return self.record_bytes + self.work_bytes


def step_count(duration: float, dt: float) -> int:
    """Number of steps of a run: duration / dt, rounded up unless it is whole to 1e-9."""
    ratio = duration / dt
    return max(1, round(ratio) if abs(ratio - round(ratio)) <= 1e-9 * ratio else math.ceil(ratio))


def estimate(
    scn: Scenario, batch: int = 1, streamed: bool = False, fields: tuple[str, ...] | None = None
) -> RunEstimate:
    """The size of ``scn`` run as ``batch`` swarms, in memory or streamed (``run --out``)."""
    if not math.isfinite(scn.duration / scn.dt):
        raise ScenarioError("duration", f"duration / dt = {scn.duration:g} / {scn.dt:g} steps is not a finite number")
    steps = step_count(scn.duration, scn.dt)
    n = scn.n_agents
    rc = scn.recording
    kept = kept_count(steps, rc.every)
    rec_agents = n if rc.agents is None else len(rc.agents)
    record = (
        0
        if streamed
        else kept * batch * rec_agents * bytes_per_agent_sample(RECORDED_FIELDS if fields is None else fields)
    )
    return RunEstimate(steps, n, kept, rec_agents, record, batch * n * WORK_BYTES_PER_AGENT)


def machine_memory() -> int | None:
    """Memory this process may use, bytes: the machine's available memory (Linux), else its total."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _size(b: float) -> str:
    for unit, scale in (("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}" if b < 1e21 else f"{b:.2e} bytes"
    return f"{b / 1e3:.3g} kB"


def check_budget(
    scn: Scenario,
    batch: int = 1,
    streamed: bool = False,
    fields: tuple[str, ...] | None = None,
    memory: int | None = None,
) -> RunEstimate:
    """Refuse a run that cannot fit in memory or has too many steps; return its estimate.

    Parameters
    ----------
    scn, batch, streamed, fields : as :func:`estimate`.
    memory : bytes available; default :func:`machine_memory`.

    Raises
    ------
    ScenarioError
        Naming the field to change, with the estimate and the fix.
    """
    est = estimate(scn, batch, streamed, fields)
    if est.steps > MAX_STEPS:
        raise ScenarioError(
            "duration",
            f"{scn.duration:g} s at dt = {scn.dt:g} s is {est.steps:.3g} steps, more than the {MAX_STEPS:,} "
            "a run may take: shorten the run or raise dt",
        )
    memory = machine_memory() if memory is None else memory
    if memory is None:
        return est
    if est.work_bytes > memory:
        raise ScenarioError(
            "swarm",
            f"{est.agents:,} agents need about {_size(est.work_bytes)} to step, and this machine has "
            f"{_size(memory)} available: fly fewer agents",
        )
    if est.total_bytes > memory:
        raise ScenarioError(
            "recording",
            f"the record of {est.kept_samples:,} samples x {est.recorded_agents:,} agents needs about "
            f"{_size(est.record_bytes)} in memory, and this machine has {_size(memory)} available: keep fewer "
            "samples or agents (recording.every, recording.agents), or stream it to disk (run --out)",
        )
    return est

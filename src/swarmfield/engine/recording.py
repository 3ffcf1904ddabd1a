"""What a run keeps: which samples, which agents, in memory or streamed to Parquet.

``recording`` in a scenario sets a period (every k-th step; the last step
is always kept) and an optional subset of agents. With ``stream_to`` the
kept samples go to a Parquet file in chunks of ``chunk_samples`` samples,
so memory stays bounded whatever the duration; otherwise they are held in
memory. Either way the metrics are computed on the fly over every step
(:class:`~swarmfield.metrics.base.MetricSet`) whenever the record is not
complete.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmfield.metrics.sample import Samples
from swarmfield.record.result import TABLE_FIELDS, trajectory_table

__all__ = ["Recorder", "RECORDED_FIELDS", "BODY_FIELDS", "kept_count", "bytes_per_agent_sample"]

#: Every per-sample field a run can record (see :class:`~swarmfield.record.result.SimulationResult`).
RECORDED_FIELDS = (
    "positions",
    "velocities",
    "acceleration",
    "desired_acceleration",
    "saturated",
    "neighbour",
    "obstacle",
    "target_index",
    "V",
    "V_r",
    "V_o",
    "dV_r",
    "dV_o",
    "filtered",
    "infeasible",
    "limited",
    "failsafe",
    "info_age",
    "jammed",
    "shortfall",
)

#: A rigid body's fields (``rotorpy``), recorded by default where the swarm has one: its attitude
#: quaternion [x, y, z, w] (body to world) and rotor speeds (rad/s), NaN for the other vehicles' agents.
BODY_FIELDS = ("attitude", "rotor_speeds")

_TRAILING = {
    "attitude": (4,),
    "rotor_speeds": (4,),
    "positions": (3,),
    "velocities": (3,),
    "acceleration": (3,),
    "desired_acceleration": (3,),
}
_DTYPES = {
    "saturated": bool,
    "filtered": bool,
    "infeasible": bool,
    "limited": bool,
    "failsafe": bool,
    "jammed": bool,
    "shortfall": bool,
    "neighbour": np.int64,
    "obstacle": np.int64,
    "target_index": np.int64,
}


def _flags(a, samples: Samples, si: int) -> np.ndarray:
    """A flag at sample si; all false where it does not apply (no filter, point masses, perfect sensing)."""
    return np.zeros(samples.saturated.shape[1:], dtype=bool) if a is None else a[si]


def _neighbour(samples: Samples, si: int) -> np.ndarray:
    nbr, ids = samples.neighbour[si], samples.ids
    return nbr if ids is None else np.where(nbr >= 0, ids[np.maximum(nbr, 0)], -1)


def _info_age(samples: Samples, si: int) -> np.ndarray:
    # with perfect sensing the information is current
    return np.zeros(samples.saturated.shape[1:]) if samples.info_age is None else samples.info_age[si]


def _body(a, samples: Samples, si: int) -> np.ndarray:
    """A rigid body's 4-vector at sample si; NaN where the swarm has no such vehicle."""
    return np.full((*samples.saturated.shape[1:], 4), np.nan) if a is None else a[si]


#: How each recorded field is read from a block at sample si (agents still in the engine's order).
_FIELD = {
    "positions": lambda s, si: s.x[si],
    "velocities": lambda s, si: s.v[si],
    "acceleration": lambda s, si: s.applied[si],
    "desired_acceleration": lambda s, si: s.law.acceleration[si],
    "saturated": lambda s, si: s.saturated[si],
    "neighbour": _neighbour,
    "obstacle": lambda s, si: s.obstacle[si],
    "target_index": lambda s, si: s.target_index[si],
    "filtered": lambda s, si: _flags(s.filtered, s, si),
    "infeasible": lambda s, si: _flags(s.infeasible, s, si),
    "limited": lambda s, si: _flags(s.limited, s, si),
    "failsafe": lambda s, si: _flags(s.failsafe, s, si),
    "info_age": _info_age,
    "jammed": lambda s, si: _flags(s.jammed, s, si),
    "shortfall": lambda s, si: _flags(s.shortfall, s, si),
    "attitude": lambda s, si: _body(s.attitude, s, si),
    "rotor_speeds": lambda s, si: _body(s.rotor_speeds, s, si),
    **{name: (lambda s, si, name=name: getattr(s.law, name)[si]) for name in ("V", "V_r", "V_o", "dV_r", "dV_o")},
}


def kept_count(steps: int, every: int) -> int:
    """Samples a record keeps of samples 0..steps: every ``every``-th, and the last."""
    return steps // every + 1 + (steps % every != 0)


def bytes_per_agent_sample(fields: tuple[str, ...]) -> int:
    """Bytes of one recorded agent at one sample of an in-memory record of ``fields``."""
    total = 0
    for name in fields:
        if name != "target_index":  # one value per sample, not per agent
            total += np.dtype(_DTYPES.get(name, np.float64)).itemsize * int(np.prod(_TRAILING.get(name, ())))
    return total


class Recorder:
    """Keeps the chosen samples and agents of a run of B swarms of N agents.

    Parameters
    ----------
    steps : number of steps (samples are n = 0..steps).
    B, N : batch size and agents per swarm.
    fields : names from :data:`RECORDED_FIELDS`.
    every : keep samples n with n % every == 0, and the last.
    agents : (n,) agent indices to keep, or None for all.
    stream_to : Parquet path, or None to keep the samples in memory (B must be 1 to stream).
    chunk_samples : samples per Parquet row group.
    metadata : schema metadata of the file (scenario, versions, seed).
    """

    def __init__(self, steps, B, N, fields, every=1, agents=None, stream_to=None, chunk_samples=256, metadata=None):
        self.steps, self.B, self.N = steps, B, N
        self.fields = tuple(fields)
        self.every = every
        self.agents = None if agents is None else np.asarray(agents, dtype=np.int64)
        self.n_sel = N if self.agents is None else len(self.agents)
        # which samples are kept is arithmetic (every k-th, and the last): no per-step list or set,
        # so a stream holds O(1) memory in the number of steps
        self.n_kept = kept_count(steps, every)
        self.t = None
        self.stream_to = None if stream_to is None else Path(stream_to)
        self.closed = False  # a stream is closed once, at the end or on an interruption
        self.k = 0
        if self.stream_to is None:
            S = self.n_kept
            self.rec = {
                name: np.empty(
                    (S, B) + ((self.n_sel,) if name != "target_index" else ()) + _TRAILING.get(name, ()),
                    dtype=_DTYPES.get(name, np.float64),
                )
                for name in self.fields
            }
        else:
            if B != 1:
                raise ValueError("streaming to a file records one swarm (B = 1)")
            self.fields = TABLE_FIELDS
            self.chunk = max(1, int(chunk_samples))
            self.buffer: list[tuple[float, dict]] = []
            self.metadata = metadata or {}
            self.writer = None

    def wants(self, n: int) -> bool:
        """Whether sample n is kept."""
        return n % self.every == 0 or n == self.steps

    def update(self, samples: Samples) -> None:
        """Keep the block's samples that are kept ones (the :class:`~swarmfield.engine.progress.Observer`
        contract); un-permutes a permuted state."""
        for si, n in enumerate(samples.n):
            if self.wants(int(n)):
                self.record(samples, si)

    def record(self, samples: Samples, si: int) -> None:
        """Keep sample ``si`` of the block (call only where :meth:`wants`)."""
        inv = samples.inv
        t = float(samples.t[si])
        sel = self.agents if inv is None else (inv if self.agents is None else inv[self.agents])
        take = (lambda a: a) if sel is None else (lambda a: a[:, sel])

        values = {key: _FIELD[key](samples, si) for key in self.fields}
        values = {key: v if key == "target_index" else take(v) for key, v in values.items()}
        if self.stream_to is None:
            for key, arr in values.items():
                self.rec[key][self.k] = arr
        else:
            self.buffer.append((t, {key: np.array(val[0]) for key, val in values.items()}))
            if len(self.buffer) >= self.chunk:
                self._flush()
        self.k += 1

    def _flush(self) -> None:
        if not self.buffer:
            return
        agents = np.arange(self.N) if self.agents is None else self.agents
        t = np.array([t for t, _ in self.buffer])
        arrays = {key: np.stack([vals[key] for _, vals in self.buffer]) for key in self.fields}
        table = trajectory_table(t, agents, arrays).replace_schema_metadata(self.metadata)
        if self.writer is None:
            import pyarrow.parquet as pq  # lazy: only a streamed run writes parquet

            self.writer = pq.ParquetWriter(str(self.stream_to), table.schema)
        self.writer.write_table(table)
        self.buffer = []

    def close(self) -> None:
        """Flush and close a stream (no-op in memory, and the second time)."""
        if self.stream_to is not None and not self.closed:
            self.closed = True
            self._flush()
            if self.writer is not None:
                self.writer.close()

    def arrays(self, b: int) -> dict:
        """In-memory record of swarm ``b``: field -> (S, n, ...) arrays (None for fields not kept)."""
        if self.stream_to is not None:
            return {key: None for key in RECORDED_FIELDS + BODY_FIELDS}
        return {key: (self.rec[key][:, b] if key in self.rec else None) for key in RECORDED_FIELDS + BODY_FIELDS}

    @property
    def times(self) -> np.ndarray:
        """Step indices of the kept samples."""
        kept = np.arange(0, self.steps + 1, self.every)
        return kept if kept[-1] == self.steps else np.append(kept, self.steps)

"""The frames of a video: which samples, and the swarm at each, streamed one frame at a time.

A video shows the run at ``fps`` frames per second of video, each second of
video ``speed`` seconds of simulated time: n = max(2, round(duration fps /
speed)) frames, from t = 0 to t = duration (:func:`frame_times`). Each frame
is the first recorded sample at or after its time.

A frame is read from a Parquet file row group by row group (:func:`iter_frames`),
so memory holds one sample of the swarm, never the run: from a run's
``trajectory.parquet`` when it holds every agent, or else from the
``frames.parquet`` that :class:`FrameStream` writes while the run goes (every
agent's position at the frames' samples only, with its distance to its true
nearest neighbour over its security distance).

The work is bounded before anything is allocated or drawn: a video has at most
:data:`MAX_FRAMES` frames (:func:`frame_count`), and the frames a run streams at most
:data:`MAX_STREAM_BYTES` (:func:`check_stream`); past either, one line names the option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.spatial import cKDTree

from swarmfield.errors import ScenarioError

__all__ = [
    "MAX_FRAMES",
    "MAX_STREAM_BYTES",
    "frame_count",
    "check_stream",
    "frame_times",
    "frame_steps",
    "Frame",
    "FrameStream",
    "iter_frames",
    "extent",
    "nearest_ratio",
    "sample_ratio",
]


#: Frames of one video at most (55 minutes at 30 frames per second; each one is drawn).
MAX_FRAMES = 100_000
#: Bytes of ``frames.parquet`` a run may stream at most (before compression).
MAX_STREAM_BYTES = 4 * 2**30
#: Bytes per agent and frame in ``frames.parquet`` before compression: t, agent, x, y, z, ratio.
STREAM_ROW_BYTES = 8 + 4 + 3 * 4 + 4


def frame_count(duration: float, fps: float = 30.0, speed: float = 1.0) -> int:
    """n = max(2, round(duration fps / speed)), the frames of a video, or a :class:`ScenarioError`
    naming ``--fps`` or ``--speed`` where n is above :data:`MAX_FRAMES` (checked before anything
    is allocated: ``--fps 1e12`` asks for terabytes)."""
    n = duration * fps / speed
    if not math.isfinite(n) or n > MAX_FRAMES:
        raise ScenarioError(
            "--fps" if fps > 30 else "--speed",
            f"--fps {fps:g} at --speed {speed:g} makes {n:.3g} frames of the {duration:g} s run, more than "
            f"{MAX_FRAMES:,}: lower --fps or raise --speed (simulated seconds per second of video)",
        )
    return max(2, int(round(n)))


def check_stream(n_agents: int, frames: int) -> None:
    """Refuse, in one line, a ``frames.parquet`` of more than :data:`MAX_STREAM_BYTES`
    (``n_agents`` agents at each of ``frames`` frames)."""
    size = int(n_agents) * int(frames) * STREAM_ROW_BYTES
    if size > MAX_STREAM_BYTES:
        raise ScenarioError(
            "--video",
            f"{frames:,} frames of {n_agents:,} agents would stream {size / 2**30:.1f} GiB of frames, more than "
            f"{MAX_STREAM_BYTES / 2**30:g} GiB: lower --fps or raise --speed",
        )


def frame_times(duration: float, fps: float = 30.0, speed: float = 1.0) -> np.ndarray:
    """(n,) simulated times of a video's frames (n of :func:`frame_count`), both ends in."""
    return np.linspace(0.0, duration, frame_count(duration, fps, speed))


def frame_steps(times: np.ndarray, dt: float) -> np.ndarray:
    """The step index of each frame's sample: the first sample at or after its time (unique, sorted)."""
    return np.unique(np.ceil(np.asarray(times) / dt - 1e-9).astype(np.int64))


def sample_ratio(samples, si: int) -> np.ndarray:
    """(N,) each agent's distance to its true nearest neighbour over its c_i at sample ``si`` of a
    run's block (swarm 0), in agent order (NaN where it has none)."""
    x, c, nearest = samples.x[si, 0], samples.c[0], samples.nearest[si, 0]
    d = np.linalg.norm(x - x[np.maximum(nearest, 0)], axis=-1)
    ratio = np.where(nearest >= 0, d / c, np.nan)
    return ratio if samples.inv is None else ratio[samples.inv]


@dataclass(frozen=True)
class Frame:
    """The swarm at one frame: time (s), agent ids (n,), positions (n, 3) m, and each agent's
    distance to its nearest neighbour over its own security distance c_i (n,), or None where the
    frame does not hold every agent (a subset's nearest neighbour is not the swarm's)."""

    t: float
    agents: np.ndarray
    positions: np.ndarray
    ratio: np.ndarray | None


def nearest_ratio(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(n,) |x_i - x_nn(i)| / c_i over the finite positions (NaN for a vanished or lonely agent)."""
    out = np.full(len(x), np.nan)
    live = np.isfinite(x).all(axis=1)
    if live.sum() < 2:
        return out
    d, _ = cKDTree(x[live]).query(x[live], k=2)
    out[live] = d[:, 1] / c[live]
    return out


class FrameStream:
    """A run's observer that writes every agent's position at each frame's sample to ``path``.

    One row group per frame (``t``, ``agent``, ``x``, ``y``, ``z`` as float32, and ``ratio``, the
    distance to the true nearest neighbour over c_i): what a video of a swarm too large to record
    needs, a few bytes per agent and frame, while the run's own record keeps what it chose.
    """

    def __init__(self, path: str | Path, times: np.ndarray, dt: float):
        self.path = Path(path)
        # the sample index of each frame: the first sample at or after its time
        self.steps = frame_steps(times, dt)
        self.k = 0
        self.writer = None

    def update(self, samples) -> None:
        for si, n in enumerate(samples.n):
            while self.k < len(self.steps) and self.steps[self.k] < n:
                self.k += 1  # a sample the run never reached (past its end) is not waited for
            if self.k < len(self.steps) and self.steps[self.k] == n:
                self._write(samples, si)
                self.k += 1

    def _write(self, s, si: int) -> None:
        x = s.x[si, 0] if s.inv is None else s.x[si, 0][s.inv]  # back to agent order
        table = pa.table(
            {
                "t": np.full(len(x), float(s.t[si])),
                "agent": np.arange(len(x), dtype=np.int32),
                **{a: x[:, k].astype(np.float32) for k, a in enumerate("xyz")},
                "ratio": sample_ratio(s, si).astype(np.float32),
            }
        )
        if self.writer is None:
            self.writer = pq.ParquetWriter(str(self.path), table.schema)
        self.writer.write_table(table)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def extent(path: str | Path) -> np.ndarray:
    """(2, 3) least and greatest finite x, y, z of a Parquet file, from its row groups' statistics
    (no data is read)."""
    meta = pq.ParquetFile(str(path)).metadata
    names = [meta.schema.column(i).name for i in range(meta.num_columns)]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(meta.num_row_groups):
        rg = meta.row_group(g)
        for k, a in enumerate("xyz"):
            st = rg.column(names.index(a)).statistics
            if st is not None and st.has_min_max:
                lo[k], hi[k] = min(lo[k], float(st.min)), max(hi[k], float(st.max))
    return np.stack([lo, hi])


def iter_frames(path: str | Path, times: np.ndarray, security_distance: np.ndarray | None = None):
    """Yield one :class:`Frame` per entry of ``times``, reading ``path`` a batch of rows at a time.

    ``path``: a ``frames.parquet`` (with ``ratio``) or a ``trajectory.parquet``, whose rows are
    sample by sample. ``security_distance`` (N,): c_i by agent id, to compute the ratio of a
    trajectory that holds every agent (``None``: no ratio). A frame whose time is past the last
    sample shows the last one (an interrupted run ends its video there).
    """
    pf = pq.ParquetFile(str(path))
    have_ratio = "ratio" in pf.schema_arrow.names
    columns = ["t", "agent", "x", "y", "z"] + (["ratio"] if have_ratio else [])
    times = np.asarray(times, dtype=np.float64)
    k = 0
    pending: list[pa.RecordBatch] = []
    current = None
    last = None

    def frame(batches) -> Frame:
        tab = pa.Table.from_batches(batches)
        agents = tab.column("agent").to_numpy()
        x = np.stack([tab.column(a).to_numpy().astype(np.float64) for a in "xyz"], axis=1)
        if have_ratio:
            ratio = tab.column("ratio").to_numpy().astype(np.float64)
        elif security_distance is not None and len(agents) == len(security_distance):
            ratio = nearest_ratio(x, np.asarray(security_distance)[agents])
        else:
            ratio = None
        return Frame(float(tab.column("t")[0].as_py()), agents, x, ratio)

    def due(t: float) -> bool:
        return k < len(times) and t >= times[k] - 1e-9

    for batch in pf.iter_batches(columns=columns, batch_size=65536):
        t = batch.column(0).to_numpy()
        cuts = np.flatnonzero(np.diff(t)) + 1
        for part_start, part_end in zip(np.r_[0, cuts], np.r_[cuts, len(t)]):
            piece = batch.slice(part_start, part_end - part_start)
            ts = float(t[part_start])
            if current is not None and ts != current:  # the sample before is complete
                if due(current):
                    last = frame(pending)
                    while due(current):
                        yield last
                        k += 1
                pending = []
            current = ts
            if due(ts):
                pending.append(piece)
            elif pending and not due(ts):
                pending = []
    if current is not None and pending and due(current):
        last = frame(pending)
    while k < len(times) and last is not None:  # past the record's end: hold its last frame
        yield last
        k += 1

"""Animations of a run: ``swarm.mp4`` (or ``swarm.gif``) through imageio-ffmpeg, which ships ffmpeg.

Each frame shows a 3-D view and a top view of the swarm with trails and the
time; each agent is coloured by its distance to its nearest neighbour over its
own security distance c_i (a colour bar says so), and an agent closer than c_i
to its nearest neighbour is ringed in red and counted; obstacles (with their
clearance) and waypoints are drawn where the scenario has them, and the target
velocities are listed. Above :data:`DENSITY_ABOVE` agents, points give way to
density images (agents per bin, log colour) of the top view and of a side view,
binned frame by frame from the streamed Parquet, with the violating agents
still marked: memory holds one sample, whatever N (:mod:`swarmfield.view.frames`).

The frames are drawn on a matplotlib canvas of its own (no pyplot state, no
display) and piped to ffmpeg as raw RGB, one at a time.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colorbar import ColorbarBase
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from swarmfield.errors import Interrupted, ScenarioError, one_line
from swarmfield.runtime import stop_requested
from swarmfield.view.frames import Frame, extent, iter_frames
from swarmfield.view.plots import plain_text

__all__ = ["DENSITY_ABOVE", "Decor", "VideoOptions", "write_video", "check_video_path", "SIZE", "FPS_RANGE"]

#: Above this many agents in a frame the video draws density images instead of points.
DENSITY_ABOVE = 2000
#: Video frame size, pixels (a multiple of 16 each way, as H.264 wants).
SIZE = (1280, 640)
#: Frames of trail behind each agent (half a second of video at 30 frames per second).
TRAIL = 15
#: The colour scale's range, in units of c_i (1 is the security distance).
RATIO_RANGE = (0.0, 4.0)
#: Density images' bins along each side.
BINS = 320
#: Frames per second of video accepted (ffmpeg reads a rate below the first as 0).
FPS_RANGE = (0.1, 240.0)


@dataclass(frozen=True)
class VideoOptions:
    """A video's frames per second (of video), its speed (simulated seconds per second of video)
    and its format (GIF, the light alternative, instead of H.264 MP4)."""

    fps: float = 30.0
    speed: float = 1.0
    gif: bool = False

    def __post_init__(self):
        for name in ("fps", "speed"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ScenarioError(f"--{name}", f"must be a positive number, got {value!r}")
        lo, hi = FPS_RANGE
        if not lo <= self.fps <= hi:  # the value as given (240.0001 is not "240")
            raise ScenarioError(
                "--fps", f"must be between {lo:g} and {hi:g} frames per second of video, got {self.fps!r}"
            )

    @property
    def suffix(self) -> str:
        """The video file's extension: ``.gif`` or ``.mp4``."""
        return ".gif" if self.gif else ".mp4"


@dataclass(frozen=True)
class Decor:
    """What a video draws besides the agents: the scenario's name (drawn as its characters, never
    as mathtext: :func:`~swarmfield.view.plots.plain_text`), obstacles (K, 3) with their
    clearance radius b (m), waypoints (W, 3), the target velocities (m/s) and the duration (s)."""

    title: str
    obstacles: np.ndarray
    clearance: float
    waypoints: np.ndarray
    velocities: list
    duration: float

    @classmethod
    def of(cls, scn) -> Decor:
        entries = list(scn.commands) if scn.commands else list(scn.targets)
        way = [e.waypoint.position for e in entries if e.waypoint is not None]
        vel = [tuple(e.velocity) for e in entries if e.velocity is not None]
        obs = np.array([o.position for o in scn.obstacles], dtype=float).reshape(-1, 3)
        return cls(
            title=scn.name,
            obstacles=obs,
            clearance=float(scn.swarm.obstacle_clearance) if scn.obstacles else 0.0,
            waypoints=np.array(way, dtype=float).reshape(-1, 3),
            velocities=vel,
            duration=float(scn.duration),
        )


def _limits(lo: np.ndarray, hi: np.ndarray, decor: Decor) -> tuple[np.ndarray, np.ndarray]:
    pts = [lo, hi] + [p for p in decor.obstacles] + [p for p in decor.waypoints]
    lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
    pad = np.maximum(0.05 * (hi - lo), 0.5)
    return lo - pad, hi + pad


class _Canvas:
    """The figure of every frame, drawn once and updated in place (matplotlib's Agg canvas)."""

    def __init__(self, decor: Decor, lo, hi, density: bool, speed: float):
        self.decor, self.density, self.speed = decor, density, speed
        self.lo, self.hi = lo, hi
        self.fig = Figure(figsize=(SIZE[0] / 100, SIZE[1] / 100), dpi=100)
        FigureCanvasAgg(self.fig)
        self.cmap = colormaps["RdYlGn"]
        self.norm = Normalize(*RATIO_RANGE)
        if density:
            self.side = self.fig.add_axes([0.07, 0.12, 0.38, 0.72])
            self.top = self.fig.add_axes([0.53, 0.12, 0.38, 0.72])
            self._density_axes()
        else:
            self.ax3 = self.fig.add_axes([-0.02, 0.04, 0.52, 0.84], projection="3d")
            self.top = self.fig.add_axes([0.61, 0.12, 0.29, 0.72])
            self._point_axes()
        self.clock = self.fig.text(0.01, 0.965, "", fontsize=13, weight="bold", va="top")
        self.count = self.fig.text(0.99, 0.965, "", fontsize=11, ha="right", va="top")
        what = ", ".join(f"v* = ({v[0]:g}, {v[1]:g}, {v[2]:g})" for v in decor.velocities[:3])
        # a name from the user's file: its characters, never mathtext (a `$\\frac{a}{$` would stop the draw)
        self.fig.text(0.5, 0.965, plain_text(decor.title), fontsize=13, ha="center", va="top")
        self.fig.text(0.5, 0.925, what + (" m/s" if what else ""), fontsize=9, ha="center", va="top")
        self.trail: deque = deque(maxlen=TRAIL)
        self.background = None

    def _decorate(self, ax, i: int, j: int) -> None:
        d = self.decor
        for o in d.obstacles:
            ax.plot(o[i], o[j], "ks", ms=7)
            if d.clearance > 0:
                ax.add_patch(_circle((o[i], o[j]), d.clearance))
        if len(d.waypoints):
            ax.plot(d.waypoints[:, i], d.waypoints[:, j], "*", color="C4", ms=14, label="waypoint")

    def _point_axes(self) -> None:
        lo, hi = self.lo, self.hi
        ax3 = self.ax3
        ax3.set_xlim(lo[0], hi[0])
        ax3.set_ylim(lo[1], hi[1])
        ax3.set_zlim(lo[2], hi[2])
        ax3.set_box_aspect(np.maximum(hi - lo, 0.2 * np.max(hi - lo)))
        ax3.set_xlabel("x (m)")
        ax3.set_ylabel("y (m)")
        ax3.set_zlabel("z (m)")
        ax3.set_title("3-D view", fontsize=10)
        d = self.decor
        if len(d.obstacles):
            ax3.scatter(*d.obstacles.T, c="k", marker="s", s=40)
        if len(d.waypoints):
            ax3.scatter(*d.waypoints.T, c="C4", marker="*", s=120)
        self.trail3 = Line3DCollection([], colors="0.55", linewidths=0.8)
        ax3.add_collection3d(self.trail3, autolim=False)
        self.pts3 = ax3.scatter([], [], [], s=30, depthshade=False, edgecolors="none")
        self.bad3 = ax3.scatter([], [], [], s=140, facecolors="none", edgecolors="red", linewidths=1.5)
        top = self.top
        top.set_xlim(lo[0], hi[0])
        top.set_ylim(lo[1], hi[1])
        top.set_aspect("equal", adjustable="box")
        top.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        top.set_title("top view (x-y)", fontsize=10)
        top.grid(True, alpha=0.3)
        self._decorate(top, 0, 1)
        self.trail2 = LineCollection([], colors="0.55", linewidths=0.8)
        top.add_collection(self.trail2)
        self.pts2 = top.scatter([], [], s=30, edgecolors="none")
        self.bad2 = top.scatter([], [], s=140, facecolors="none", edgecolors="red", linewidths=1.5)
        cax = self.fig.add_axes([0.92, 0.12, 0.015, 0.72])
        bar = ColorbarBase(cax, cmap=self.cmap, norm=self.norm)
        bar.set_label("distance to the nearest neighbour / c_i (red ring: below 1)")

    def _density_axes(self) -> None:
        lo, hi = self.lo, self.hi
        self.dnorm = LogNorm(1, 100)
        self.images = {}
        for ax, (i, j), name in ((self.side, (0, 2), "side view (x-z)"), (self.top, (0, 1), "top view (x-y)")):
            img = ax.imshow(
                np.zeros((BINS, BINS)),
                origin="lower",
                extent=(lo[i], hi[i], lo[j], hi[j]),
                cmap="magma",
                norm=self.dnorm,
                aspect="auto",
                interpolation="nearest",
            )
            self.images[(i, j)] = img
            ax.set_xlabel("xyz"[i] + " (m)")
            ax.set_ylabel("xyz"[j] + " (m)")
            ax.set_title(name + ": agents per bin", fontsize=10)
            self._decorate(ax, i, j)
            ax.set_xlim(lo[i], hi[i])
            ax.set_ylim(lo[j], hi[j])
        self.bad = {
            key: ax.scatter([], [], s=8, c="cyan", edgecolors="none")
            for key, ax in (((0, 2), self.side), ((0, 1), self.top))
        }
        cax = self.fig.add_axes([0.93, 0.12, 0.012, 0.72])
        bar = self.fig.colorbar(self.images[(0, 1)], cax=cax)
        bar.set_label("agents per bin (log scale)")

    def draw(self, frame: Frame) -> np.ndarray:
        x, ratio = frame.positions, frame.ratio
        bad = np.zeros(len(x), bool) if ratio is None else np.nan_to_num(ratio, nan=np.inf) < 1.0
        self.clock.set_text(f"t = {frame.t:7.3f} s" + (f"  (x{self.speed:g})" if self.speed != 1 else ""))
        self.count.set_text(
            f"{len(x):,} agents"
            + ("" if ratio is None else f"; {int(bad.sum())} closer than c_i" + (" (cyan)" if self.density else ""))
        )
        if self.density:
            for (i, j), img in self.images.items():
                live = np.isfinite(x[:, i]) & np.isfinite(x[:, j])
                h, _, _ = np.histogram2d(
                    x[live, i], x[live, j], bins=BINS, range=[[self.lo[i], self.hi[i]], [self.lo[j], self.hi[j]]]
                )
                img.set_data(np.ma.masked_equal(h.T, 0))
                # one colour scale for both views, grown (never shrunk) to the densest bin so far
                self.dnorm.vmax = max(self.dnorm.vmax, float(h.max()))
                self.bad[(i, j)].set_offsets(x[bad][:, [i, j]] if bad.any() else np.empty((0, 2)))
        else:
            # unknown (a subset of the swarm: its nearest neighbour may not be recorded): grey
            colours = np.tile([0.5, 0.5, 0.5, 1.0], (len(x), 1)) if ratio is None else self.cmap(self.norm(ratio))
            self.trail.append(x)
            if len(self.trail) > 1 and all(len(p) == len(x) for p in self.trail):
                path = np.stack(self.trail, axis=1)  # (n, L, 3)
                self.trail3.set_segments(list(path))
                self.trail2.set_segments(list(path[:, :, :2]))
            self.pts3._offsets3d = (x[:, 0], x[:, 1], x[:, 2])
            self.pts3.set_facecolors(colours)
            self.pts2.set_offsets(x[:, :2])
            self.pts2.set_facecolors(colours)
            b = x[bad]
            self.bad3._offsets3d = (b[:, 0], b[:, 1], b[:, 2])
            self.bad2.set_offsets(b[:, :2] if len(b) else np.empty((0, 2)))
        if self.density:  # the colour scale can grow: the whole figure is drawn each frame
            self.fig.canvas.draw()
        else:
            self._blit()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def _dynamic(self) -> list:
        return [
            (self.ax3, self.trail3),
            (self.ax3, self.pts3),
            (self.ax3, self.bad3),
            (self.top, self.trail2),
            (self.top, self.pts2),
            (self.top, self.bad2),
            (self.fig, self.clock),
            (self.fig, self.count),
        ]

    def _blit(self) -> None:
        """Draw the axes, ticks and labels once and only the moving artists over them each frame
        (most of a full draw is text that never changes; the views never turn)."""
        canvas = self.fig.canvas
        if self.background is None:
            for _, art in self._dynamic():
                art.set_animated(True)
            canvas.draw()
            self.background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self.background)
        for owner, art in self._dynamic():
            if owner is self.ax3:
                art.do_3d_projection()  # the view's projection, computed by the first full draw
            owner.draw_artist(art)


def _circle(centre, radius):
    return Circle(centre, radius, fill=False, ls="--", color="k", lw=0.8)


def _writer(path: Path, fps: float, gif: bool):
    if gif:  # the light alternative: half size, one palette made from the frames as they come
        chain = f"scale={SIZE[0] // 2}:-2:flags=lanczos,split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse"
        gen = imageio_ffmpeg.write_frames(
            str(path),
            SIZE,
            fps=fps,
            codec="gif",
            pix_fmt_out="rgb8",
            output_params=["-vf", chain, "-loop", "0"],
            macro_block_size=1,
            ffmpeg_log_level="error",
        )
    else:
        gen = imageio_ffmpeg.write_frames(str(path), SIZE, fps=fps, codec="libx264", quality=7, macro_block_size=16)
    gen.send(None)
    return gen


def check_video_path(path: str | Path, video: VideoOptions) -> Path:
    """Refuse, in one line naming ``--out``, a video file ffmpeg would not write as asked: another
    extension than ``.mp4`` (``.gif`` with ``--gif``), a folder, or a folder that does not exist."""
    path = Path(path)
    if path.suffix.lower() != video.suffix:
        other = " (or .gif with --gif)" if not video.gif else ""
        raise ScenarioError("--out", f"expected a {video.suffix} file{other}, got {str(path)!r}")
    if path.is_dir():
        raise ScenarioError("--out", f"{str(path)!r} is a folder: name the video file")
    if not path.absolute().parent.is_dir():
        raise ScenarioError("--out", f"{str(path.parent)!r} is not a folder: make it first")
    return path


def write_video(
    source: str | Path,
    path: str | Path,
    decor: Decor,
    times: np.ndarray,
    video: VideoOptions = VideoOptions(),
    security_distance: np.ndarray | None = None,
    progress=None,
) -> int:
    """Draw one frame per entry of ``times`` from the Parquet ``source`` into ``path``; return the count.

    ``path`` appears whole or not at all: the video is written beside it under a hidden name and
    renamed into place when ffmpeg has closed it. A record that does not read, a frame matplotlib
    cannot draw, or no frame at all is one :class:`~swarmfield.errors.ScenarioError` and no file. A stop asked for by a signal (the CLI's Ctrl-C
    or SIGTERM) ends it between frames with :class:`~swarmfield.errors.Interrupted`.
    """
    path = check_video_path(path, video)
    what = Path(source).name
    try:
        lo, hi = extent(source)
        rows = _first_count(source)
    except (pa.ArrowException, OSError, ValueError) as exc:  # a corrupt or foreign file: one line
        raise ScenarioError(what, f"cannot be read as a run's record: {one_line(str(exc), 200)}") from None
    if not np.isfinite(lo).all():
        lo, hi = np.zeros(3), np.ones(3)
    lo, hi = _limits(lo, hi, decor)
    canvas = _Canvas(decor, lo, hi, density=rows > DENSITY_ABOVE, speed=video.speed)
    tmp = path.with_name(f".{path.name}.part{os.getpid()}{path.suffix}")
    try:
        tmp.touch()  # a folder that cannot be written to: one line here, not ffmpeg's broken pipe
    except OSError as exc:
        raise ScenarioError("--out", f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    gen = None
    count = 0
    try:
        gen = _writer(tmp, video.fps, video.gif)
        frames = iter_frames(source, times, security_distance)
        while True:
            try:
                frame = next(frames, None)
            except (pa.ArrowException, KeyError, ValueError) as exc:  # a row group that does not read
                raise ScenarioError(what, f"cannot be read as a run's record: {one_line(str(exc), 200)}") from None
            if frame is None:
                break
            if (signum := stop_requested()) is not None:  # Ctrl-C or SIGTERM through the CLI
                raise Interrupted(signum, frame.t)
            try:
                pixels = canvas.draw(frame)
            except (ValueError, TypeError, RuntimeError, OverflowError) as exc:  # matplotlib's: one line
                raise ScenarioError(
                    "video", f"cannot draw the frame at t = {frame.t:g} s: {one_line(str(exc), 200)}"
                ) from None
            gen.send(pixels.tobytes())
            count += 1
            if progress is not None:
                progress.advance(1)
        if count == 0:  # ffmpeg would close an empty, unplayable file: nothing to show is said, not written
            raise ScenarioError(
                what, "holds no sample at the video's times (its t column has no finite value); no video written"
            )
        gen.close()
        os.replace(tmp, path)
    except OSError as exc:  # ffmpeg stopped (a full disk): its first line, not its traceback
        said = str(exc).split("FFMPEG COMMAND")[0].strip() or exc.strerror or type(exc).__name__
        raise ScenarioError("--out", f"ffmpeg could not write {str(path)!r}: {one_line(said, 200)}") from None
    finally:
        if gen is not None:
            gen.close()
        tmp.unlink(missing_ok=True)
    return count


def _first_count(source) -> int:
    """Agents per sample of a Parquet trajectory or frame file (rows of its first sample)."""
    pf = pq.ParquetFile(str(source))
    for batch in pf.iter_batches(columns=["t"], batch_size=1 << 20):
        t = batch.column(0).to_numpy()
        return int(np.argmax(t != t[0])) or len(t)
    return 0

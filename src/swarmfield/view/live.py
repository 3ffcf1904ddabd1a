"""The live 3-D view of ``run --view``: the run streamed to the rerun viewer as it simulates.

Needs the ``view`` extra (rerun-sdk: ``pip install "swarmfield[view]"``, in a clone ``".[view]"``). Logged on the
timeline ``sim_time`` (simulated seconds), at most :data:`RATE` times per simulated second
and at the last sample:

- ``swarm/agents``: every agent's position, coloured by its distance to its nearest neighbour
  over c_i (red below 1, green from 3 up), radius c_i / 2;
- ``swarm/velocity``: each agent's velocity arrow (m/s drawn as m);
- ``swarm/violations``: the agents closer than c_i to their nearest neighbour, ringed larger;
- ``obstacles`` (static): the obstacles, radius their clearance;
- ``metrics/min_distance`` (m), ``metrics/velocity_error`` (max_i |v_i - v*_i|, m/s) and
  ``metrics/violations`` (agents closer than c_i): scalar plots.

With a display the viewer is spawned; without one (or when it cannot start) the stream is saved
to a ``.rrd`` recording that ``rerun FILE.rrd`` opens later. The recording is written to a new
hidden file beside it and renamed into place when the view closes (:meth:`LiveView.close`), so a
file already there is refused unless ``force`` (and then replaced, never written through: a link
is replaced by the file, its target left alone).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.extras import require
from swarmfield.view.frames import sample_ratio
from swarmfield.view.output import file_stem, new_file_beside

__all__ = ["LiveView", "RATE", "has_display"]

#: Samples logged per simulated second at most (the last sample is always logged).
RATE = 30.0


def has_display() -> bool:
    """Whether a viewer window can open here (an X11 or Wayland display, or macOS / Windows)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def _colours(ratio: np.ndarray) -> np.ndarray:
    """(n, 3) uint8: red below 1 c_i, through yellow, to green at 3 c_i and beyond; grey when unknown."""
    r = np.clip((np.nan_to_num(ratio, nan=-1.0) - 1.0) / 2.0, 0.0, 1.0)
    out = np.stack([255 * np.minimum(1.0, 2 * (1 - r)), 255 * np.minimum(1.0, 2 * r), np.full_like(r, 40)], axis=1)
    out[np.isnan(ratio)] = 128
    return out.astype(np.uint8)


class LiveView:
    """A run's observer that logs it to rerun (:func:`open` makes one)."""

    def __init__(self, rec, scn, saved: Path | None, part: Path | None = None, force: bool = False):
        import rerun as rr

        self.rr, self.rec, self.saved = rr, rec, saved
        self.part, self.force = part, force  # the hidden file the stream goes to until close
        self.every = max(1, int(round(1.0 / (RATE * scn.dt))))
        self.last = int(round(scn.duration / scn.dt))
        obstacles = np.array([o.position for o in scn.obstacles], dtype=float).reshape(-1, 3)
        if len(obstacles):
            clear = float(scn.swarm.obstacle_clearance)
            rec.log("obstacles", rr.Points3D(obstacles, radii=clear, colors=[20, 20, 20]), static=True)

    @classmethod
    def open(cls, scn, save_to: str | Path | None = None, spawn: bool | None = None, force: bool = False) -> LiveView:
        """Start the viewer (``spawn``; default: where there is a display) or save to ``save_to``
        (default ``<scenario name>.rrd`` in the current folder, the name made one plain file name by
        :func:`~swarmfield.view.output.file_stem`; a folder gets ``swarm.rrd`` in it).

        A file (or link) already at that path is a :class:`ScenarioError` naming it, unless
        ``force``."""
        rr = require("rerun", "--view")  # rerun-sdk
        if spawn is None:
            spawn = has_display()
        # the scenario's name makes the file's name only, in the current folder (view.output.file_stem)
        path = Path(save_to) if save_to is not None else Path(f"{file_stem(scn.name)}.rrd")
        if path.suffix != ".rrd":
            path = path / "swarm.rrd"
        if not spawn and not force and (path.exists() or path.is_symlink()):
            raise ScenarioError("--view", f"{str(path)!r} exists: --force replaces it (or move it away)")
        rec = rr.RecordingStream("swarmfield", recording_id=f"{scn.name}-seed{scn.seed}")
        if hasattr(rec, "send_recording_name"):  # the viewer's name for the recording (newer rerun)
            rec.send_recording_name(scn.name)
        if spawn:
            try:
                rec.spawn()
                return cls(rec, scn, None)
            except Exception:  # noqa: BLE001 - no viewer binary or no window: save instead
                if not force and (path.exists() or path.is_symlink()):
                    raise ScenarioError(
                        "--view", f"{str(path)!r} exists: --force replaces it (or move it away)"
                    ) from None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, part = new_file_beside(path, ".part")  # a link planted at the path is never followed
            os.close(fd)
            rec.save(part)
        except OSError as exc:
            raise ScenarioError("--view", f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        return cls(rec, scn, path, Path(part), force)

    def update(self, samples) -> None:
        rr, rec = self.rr, self.rec
        for si, n in enumerate(samples.n):
            n = int(n)
            if n % self.every and n != self.last:
                continue
            order = np.arange(samples.x.shape[2]) if samples.inv is None else samples.inv  # agent order
            x, v, c = samples.x[si, 0][order], samples.v[si, 0][order], samples.c[0][order]
            ratio = np.full(len(x), np.nan) if samples.nearest is None else sample_ratio(samples, si)
            rec.set_time("sim_time", duration=float(samples.t[si]))
            rec.log("swarm/agents", rr.Points3D(x, radii=c / 2, colors=_colours(ratio)))
            rec.log("swarm/velocity", rr.Arrows3D(origins=x, vectors=v, colors=[90, 120, 200]))
            bad = np.nan_to_num(ratio, nan=np.inf) < 1.0
            rec.log("swarm/violations", rr.Points3D(x[bad], radii=c[bad], colors=[255, 0, 0]))
            rec.log(
                "metrics/min_distance", rr.Scalars(float(np.nanmin(ratio * c)) if np.isfinite(ratio).any() else 0.0)
            )
            if samples.v_target is not None:
                err = v - np.broadcast_to(samples.v_target[si, 0], v.shape)[order]
                rec.log("metrics/velocity_error", rr.Scalars(float(np.nanmax(np.linalg.norm(err, axis=-1)))))
            rec.log("metrics/violations", rr.Scalars(float(bad.sum())))

    def close(self, keep: bool = True) -> None:
        """Flush the stream and put the recording in place (``keep``) or remove it; the recording
        is complete on disk after this (a partial one where the run was stopped)."""
        if hasattr(self.rec, "flush"):
            self.rec.flush()
        if hasattr(self.rec, "disconnect"):
            self.rec.disconnect()
        part, self.part = self.part, None
        if part is None or not part.exists():
            return
        if not keep:
            part.unlink(missing_ok=True)
            return
        try:
            if self.force:
                os.replace(part, self.saved)  # replaces a link itself, never its target
            else:
                os.link(part, self.saved)  # fails where a file appeared meanwhile: never overwritten
                part.unlink()
        except FileExistsError:
            raise ScenarioError(
                "--view", f"{str(self.saved)!r} appeared during the run; the recording is kept as {str(part)!r}"
            ) from None
        except OSError:  # a file system without hard links: the check at open stands
            os.replace(part, self.saved)

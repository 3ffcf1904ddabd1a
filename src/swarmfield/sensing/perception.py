"""What an agent knows of its neighbours when sensing and communication are imperfect.

``sensing: {position_noise, velocity_noise, latency, loss, timeout, failsafe}``

With a ``sensing`` block the controller is sampled (zero-order hold, at
``controller.sample_period``, else every step) and each agent works from a
*frame*: its neighbours' positions and velocities as last received. At each
sample n, for every agent:

1. the frame on offer is the swarm as it was ``latency`` samples earlier
   (the neighbours chosen then, from the positions then, as
   :func:`swarmfield.sensing.neighbourhood.sense` does), each neighbour's position and
   velocity plus independent noise per axis: Gaussian of standard deviation ``position_noise``
   (m) and ``velocity_noise`` (m/s) (``noise: gaussian``, the default), or uniform within plus or
   minus them (``noise: uniform``: a bounded error, never beyond the stated value);
2. with probability ``loss`` the whole frame is lost, and the agent keeps the
   last one it received (hold last value);
3. the age of its information is the time from the sample whose state its
   frame shows to now: (samples since the frame it holds was received +
   latency) x the sample period, s, once ``latency`` samples exist (before
   that the frame shows the start); recorded (``info_age``);
4. if the age exceeds ``timeout`` (s), the agent's failsafe takes over:
   ``hold`` (zero acceleration: keep the velocity) or ``brake`` (the bound
   against its own velocity), whatever the law and the filter said; recorded
   (``failsafe``) and counted (:func:`swarmfield.metrics.motion.failsafe_count`).

With ``predict: true`` each agent dead-reckons its neighbours: it places
each at x_j + v_j age, its received position carried forward by its received
velocity over the age of the information (latency compensation; exact for
neighbours flying at constant velocity, noise aside). Without it the frame
is used as received, so that a latency of tau reads a neighbour flying at
v about v tau behind where it is.

The agent's own position and velocity are exact and current; the obstacles
(a known map) too. Every draw is keyed (:mod:`swarmfield.sensing.keyed_noise`):
a function of the key (one draw of the run's generator), the agent's id, the
sample, the neighbour slot and the axis, so a seed fixes everything and
relabelling the agents only relabels their noise.
Before ``latency`` samples exist the oldest state (the start) is used.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from swarmfield.sensing.keyed_noise import keyed_normal, keyed_uniform
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["Perception"]


@dataclass
class Perception:
    """The frames of every agent; see the module docstring. Parameters as in ``sensing``."""

    position_noise: float
    velocity_noise: float
    latency: int
    loss: float
    timeout: float | None
    failsafe: str
    period: float
    predict: bool = False
    noise: str = "gaussian"  # or "uniform": each component within +-the stated noise
    ids: np.ndarray | None = None  # (N,) the agents' ids, by which the noise is keyed (default: index)
    history: deque = field(default_factory=deque)
    frame: Neighbourhood | None = None
    xj: np.ndarray | None = None
    vj: np.ndarray | None = None
    held: np.ndarray | None = None  # (B, N) samples since the held frame was received
    stamp: np.ndarray | None = None  # (B, N) the sample whose state the held frame shows
    samples: int = 0  # samples so far
    key: int | None = None  # of the keyed noise (drawn from the run's generator at the first sample)

    def update(self, x: np.ndarray, v: np.ndarray, sense_at, rng: np.random.Generator) -> None:
        """Receive (or lose) this sample's frames. ``sense_at(x, v)`` is the loop's perfect sensing."""
        self.history.append((x.copy(), v.copy()))
        while len(self.history) > self.latency + 1:
            self.history.popleft()
        shown = max(self.samples - self.latency, 0)  # the sample whose state is on offer
        self.samples += 1
        x_then, v_then = self.history[0]
        nb = sense_at(x_then, v_then)
        B, N, K = nb.index.shape
        j = np.maximum(nb.index, 0)
        b = np.arange(B)[:, None, None]
        xj = x_then[b, j]
        vj = v_then[b, j]
        if self.key is None:
            self.key = int(rng.integers(0, 2**63))  # the run's generator fixes the key, the key every draw
        n = self.samples - 1  # this sample
        ids = np.arange(N) if self.ids is None else self.ids
        agent = ids[None, :, None, None]
        slot = np.arange(K)[None, None, :, None]
        axis = np.arange(3)[None, None, None, :]
        # keyed draws need no stream kept in step, so a factor at zero draws nothing
        present = nb.present[..., None]
        if self.position_noise > 0:
            xj = xj + self.position_noise * self._unit_noise(agent, n, slot, axis, 0)
        if self.velocity_noise > 0:
            vj = vj + self.velocity_noise * self._unit_noise(agent, n, slot, axis, 1)
        xj = np.where(present, xj, 0.0)
        vj = np.where(present, vj, 0.0)
        if self.loss > 0:
            lost = np.broadcast_to(keyed_uniform(self.key, ids[None, :], n, 0, 0, 2) < self.loss, (B, N)).copy()
        else:
            lost = np.zeros((B, N), dtype=bool)
        if self.frame is None:  # the first frame is always received
            lost[:] = False
            self.frame, self.xj, self.vj, self.held = nb, xj, vj, np.zeros((B, N), dtype=np.int64)
            self.stamp = np.full((B, N), shown, dtype=np.int64)
            return
        if self.frame.index.shape[2] < K:  # the filter's search grew (safety.coverage): old frames widened, empty
            self._widen(K)
        keep = lost[..., None]
        self.frame = replace(
            nb,
            index=np.where(keep, self.frame.index, nb.index),
            present=np.where(keep, self.frame.present, nb.present),
            c_pair=np.where(keep, self.frame.c_pair, nb.c_pair),
            max_acceleration_j=np.where(keep, self.frame.max_acceleration_j, nb.max_acceleration_j),
        )
        self.xj = np.where(keep[..., None], self.xj, xj)
        self.vj = np.where(keep[..., None], self.vj, vj)
        self.held = np.where(lost, self.held + 1, 0)
        self.stamp = np.where(lost, self.stamp, shown)

    def _widen(self, K: int) -> None:
        """The frames held so far with slots up to K, the new ones empty (an agent that loses this
        sample's frame keeps what it had)."""
        extra = K - self.frame.index.shape[2]

        def pad(a, value):
            width = [(0, 0)] * a.ndim
            width[2] = (0, extra)
            return np.pad(a, width, constant_values=value)

        f = self.frame
        self.frame = replace(
            f,
            index=pad(f.index, -1),
            present=pad(f.present, False),
            c_pair=pad(f.c_pair, 0.0),
            max_acceleration_j=pad(f.max_acceleration_j, 1.0),
        )
        self.xj, self.vj = pad(self.xj, 0.0), pad(self.vj, 0.0)

    def _unit_noise(self, *indices) -> np.ndarray:
        """Keyed noise of unit scale: standard normal, or uniform on (-1, 1) (``noise: uniform``)."""
        if self.noise == "uniform":
            return 2.0 * keyed_uniform(self.key, *indices) - 1.0
        return keyed_normal(self.key, *indices)

    @property
    def age(self) -> np.ndarray:
        """(B, N) age of each agent's neighbour information, s: from the sample its frame shows to now."""
        return (self.samples - 1 - self.stamp) * self.period

    @property
    def in_failsafe(self) -> np.ndarray:
        """(B, N) whose information is older than the timeout."""
        if self.timeout is None:
            return np.zeros(self.held.shape, dtype=bool)
        return self.age > self.timeout + 1e-12

    def neighbourhood(self, x: np.ndarray, v: np.ndarray, v_target: np.ndarray, p_o: np.ndarray) -> Neighbourhood:
        """The frame seen from the agents' own current state."""
        present = self.frame.present[..., None]
        xj = self.xj + self.vj * self.age[..., None, None] if self.predict else self.xj
        p = np.where(present, x[:, :, None, :] - xj, 0.0)
        w = np.where(present, v[:, :, None, :] - self.vj, 0.0)
        return replace(
            self.frame,
            x=x,
            v=v,
            v_target=v_target,
            p=p,
            w=w,
            v_j=self.vj,
            p_o=p_o,
            age=self.age,
            predicted=self.predict,
        )

    def override(self, applied: np.ndarray, v: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The failsafe's command where it is active; returns (command, active)."""
        active = self.in_failsafe
        if not active.any():
            return applied, active
        if self.failsafe == "hold":
            safe = np.zeros_like(applied)
        else:
            speed = np.sqrt(np.einsum("bnk,bnk->bn", v, v))
            bound = np.broadcast_to(bound, speed.shape)
            # the bound against the velocity; in the last period only what stops it
            mag = np.minimum(bound, speed / self.period)
            safe = -v * (mag / np.maximum(speed, 1e-300))[..., None]
        return np.where(active[..., None], safe, applied), active

"""Convergence, control effort and per-agent counts (Eqs. 2.41-2.42 for t_c)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmfield.metrics.base import Metric, MetricContext, evaluate_record, restore_order
from swarmfield.metrics.sample import Samples

if TYPE_CHECKING:
    from swarmfield.record.result import SimulationResult

__all__ = [
    "Convergence",
    "Liveness",
    "ControlEffort",
    "SaturatedFraction",
    "InfeasibleCount",
    "LimitedCount",
    "FailsafeCount",
    "JamTime",
    "convergence_time",
    "control_effort",
    "saturated_fraction",
    "infeasible_count",
    "limited_count",
    "failsafe_count",
    "ShortfallCount",
    "filter_shortfall_count",
    "jam_time",
]


class Convergence(Metric):
    """``convergence_time`` t_c (Eqs. 2.41-2.42), s: the least sample time t_n such that
    max_i |v_i - v*|^2 <= eps at every sample from t_n to the end of the run, v* being the
    *final* target. None if the run never switched to the final target or is not converged at
    its last sample. A vanished agent (NaN) has no velocity to converge; a sample with no agent
    left is not converged (the whole swarm vanishing is not convergence)."""

    keys = ("convergence_time",)
    quantities = {
        "convergence_time": ("convergence time t_c", "s"),
    }
    table = {"convergence_time": "convergence_time"}

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.last_bad = np.full(ctx.B, -1)  # last sample at which the swarm was not converged
        self.samples = 0

    def update(self, s: Samples) -> None:
        bad = (s.velocity_error > self.ctx.eps) | (s.target_index != len(self.ctx.targets) - 1)  # (S, B)
        bad |= ~np.isfinite(s.x[..., 0]).any(axis=2)  # nobody left: no swarm to call converged
        any_bad = bad.any(axis=0)
        last = s.S - 1 - np.argmax(bad[::-1], axis=0)
        self.last_bad = np.where(any_bad, s.n[last], self.last_bad)
        self.samples = int(s.n[-1]) + 1

    def result(self, b: int, ids=None) -> dict:
        lb = int(self.last_bad[b])
        return {"convergence_time": None if lb == self.samples - 1 else float((lb + 1) * self.ctx.dt)}


class Liveness(Metric):
    """``liveness``: the fraction of the agents present at the end of the run whose velocity is within
    the convergence tolerance of v* (under the final target) at the last sample: |v_i - v*_i|^2 <= eps.

    The per-agent form of ``convergence_time``'s test at the last sample: 1 when every agent got
    through, less when some are still held back (a jam behind a safety filter, a swarm still
    manoeuvring when the run ends). None when no agent is left.
    """

    keys = ("liveness",)
    quantities = {
        "liveness": ("agents at v* at the end", "fraction"),
    }
    table = {"liveness": "liveness"}

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.ok = np.zeros((ctx.B, ctx.N), dtype=bool)
        self.present = np.zeros((ctx.B, ctx.N), dtype=bool)

    def update(self, s: Samples) -> None:
        ee = s.velocity_errors[-1]  # (B, N): only the last sample of the run counts, so the block's last one
        final = np.asarray(s.target_index[-1]) == len(self.ctx.targets) - 1  # (B,)
        self.present = np.isfinite(s.x[-1, ..., 0])
        self.ok = (ee <= self.ctx.eps) & np.broadcast_to(np.reshape(final, (-1, 1)), ee.shape) & self.present

    def result(self, b: int, ids=None) -> dict:
        n = int(self.present[b].sum())
        return {"liveness": None if n == 0 else float(self.ok[b].sum() / n)}


class ControlEffort(Metric):
    """``control_effort``: the integral of |u_i|/m_i dt per agent (trapezoidal rule over the samples), m/s."""

    keys = ("control_effort",)
    quantities = {
        "control_effort": ("control effort, the mean of the integral of |u|/m", "m/s"),
    }
    table = {"control_effort": "control_effort (m/s)"}
    per_agent = frozenset(keys)

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.total = np.zeros((ctx.B, ctx.N))
        self.prev: np.ndarray | None = None  # |a| at the last sample of the previous block

    def update(self, s: Samples) -> None:
        a = s.anorm
        if self.prev is not None:  # the step from the previous block's last sample
            self.total += 0.5 * self.ctx.dt * (self.prev + a[0])
        if len(a) > 1:
            self.total += 0.5 * self.ctx.dt * (a[1:] + a[:-1]).sum(axis=0)
        self.prev = a[-1]

    def permute(self, perm: np.ndarray) -> None:
        self.total = self.total[:, perm]
        self.prev = None if self.prev is None else self.prev[:, perm]

    def result(self, b: int, ids=None) -> dict:
        return {"control_effort": restore_order(self.total[b], ids).tolist()}

    @classmethod
    def columns(cls, values: dict) -> dict:
        e = values["control_effort"]
        return {"control_effort_mean": float(np.mean(e)) if len(e) else 0.0}


class _FlagCount(Metric):
    """Per agent, the samples t_n with n < T (the last sample starts no step) at which a flag was set."""

    flag: str = ""

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.count = np.zeros((ctx.B, ctx.N), dtype=np.int64)
        self.pending: np.ndarray | None = None  # the last sample's flags: counted once a step follows it
        self.steps = 0

    def update(self, s: Samples) -> None:
        self.steps = int(s.n[-1])
        flags = getattr(s, self.flag)
        if self.pending is not None:
            self.count += self.pending
        if flags is None:  # never set in this run (no filter, point masses, perfect sensing)
            self.pending = None
            return
        if len(flags) > 1:
            self.count += flags[:-1].sum(axis=0)
        self.pending = flags[-1].astype(np.int64)

    def permute(self, perm: np.ndarray) -> None:
        self.count = self.count[:, perm]
        self.pending = None if self.pending is None else self.pending[:, perm]

    def _counts(self, b: int, ids) -> np.ndarray:
        return restore_order(self.count[b], ids)


class SaturatedFraction(_FlagCount):
    """``saturated_fraction``: the fraction of steps during which each agent's bound was active (sampled at t_n, n < T)."""

    flag = "saturated"
    keys = ("saturated_fraction",)
    quantities = {
        "saturated_fraction": ("saturated samples", "fraction"),
    }
    table = {"saturated_fraction": "saturated_fraction"}
    per_agent = frozenset(keys)

    def result(self, b: int, ids=None) -> dict:
        return {"saturated_fraction": (self._counts(b, ids) / max(self.steps, 1)).tolist()}

    @classmethod
    def columns(cls, values: dict) -> dict:
        f = values["saturated_fraction"]
        return {"saturated_time_mean": float(np.mean(f) * values["duration"]) if len(f) else 0.0}


class _Count(_FlagCount):
    def result(self, b: int, ids=None) -> dict:
        return {self.keys[0]: [int(c) for c in self._counts(b, ids)]}

    @classmethod
    def columns(cls, values: dict) -> dict:
        counts = np.asarray(values[cls.keys[0]], dtype=np.int64)
        stem = cls.keys[0].removesuffix("_count")
        return {f"{stem}_samples": int(counts.sum()), f"{stem}_agents": int((counts > 0).sum())}


class InfeasibleCount(_Count):
    """``infeasible_count``: per agent, the samples t_n (n < T) at which the safety filter was infeasible."""

    flag = "infeasible"
    keys = ("infeasible_count",)
    quantities = {
        "infeasible_count": ("infeasible filter solves", "count"),
    }
    table = {"infeasible_count": "infeasible_count (safety filter)"}
    per_agent = frozenset(keys)


class LimitedCount(_Count):
    """``limited_count``: per agent, the samples t_n (n < T) at which a vehicle limit changed the command."""

    flag = "limited"
    keys = ("limited_count",)
    quantities = {
        "limited_count": ("vehicle-limited commands", "count"),
    }
    table = {"limited_count": "limited_count (vehicle limits)"}
    per_agent = frozenset(keys)


class FailsafeCount(_Count):
    """``failsafe_count``: per agent, the samples t_n (n < T) at which its sensing failsafe was in command."""

    flag = "failsafe"
    keys = ("failsafe_count",)
    quantities = {
        "failsafe_count": ("failsafe agent-samples", "count"),
    }
    table = {"failsafe_count": "failsafe_count (sensing timeout)"}
    per_agent = frozenset(keys)


class ShortfallCount(_Count):
    """``filter_shortfall_count``: per agent, the samples t_n (n < T) at which its sensing could not
    give every neighbour within the filter's reach and it braked (:mod:`swarmfield.safety.coverage`)."""

    flag = "shortfall"
    keys = ("filter_shortfall_count",)
    quantities = {
        "filter_shortfall_count": ("filter shortfalls", "count"),
    }
    table = {"filter_shortfall_count": "filter_shortfall_count (sensing short of the filter's reach)"}
    per_agent = frozenset(keys)


class JamTime(_FlagCount):
    """``jam_time``: agent-seconds spent jammed (:mod:`swarmfield.safety.jams`): the steps t_n
    (n < T) at which an agent was jammed, times dt, summed over the agents (0 without a filter)."""

    flag = "jammed"
    keys = ("jam_time",)
    quantities = {
        "jam_time": ("time jammed", "agent-s"),
    }
    table = {"jam_time": "jam_time (agent-s)"}

    def result(self, b: int, ids=None) -> dict:
        return {"jam_time": float(self.count[b].sum() * self.ctx.dt)}


def convergence_time(result: SimulationResult) -> float | None:
    """t_c of a whole record (:class:`Convergence`), with the scenario's tolerance."""
    return evaluate_record(result, ["convergence_time"]).convergence_time


def control_effort(result: SimulationResult) -> np.ndarray:
    """:class:`ControlEffort` of a whole record, (N,) m/s."""
    return np.asarray(evaluate_record(result, ["control_effort"]).control_effort)


def saturated_fraction(result: SimulationResult) -> np.ndarray:
    """:class:`SaturatedFraction` of a whole record, (N,)."""
    return np.asarray(evaluate_record(result, ["saturated_fraction"]).saturated_fraction)


def infeasible_count(result: SimulationResult) -> np.ndarray:
    """:class:`InfeasibleCount` of a whole record, (N,) int (zero without a filter)."""
    return np.asarray(evaluate_record(result, ["infeasible_count"]).infeasible_count, dtype=np.int64)


def limited_count(result: SimulationResult) -> np.ndarray:
    """:class:`LimitedCount` of a whole record, (N,) int (zero for point masses)."""
    return np.asarray(evaluate_record(result, ["limited_count"]).limited_count, dtype=np.int64)


def failsafe_count(result: SimulationResult) -> np.ndarray:
    """:class:`FailsafeCount` of a whole record, (N,) int (zero with perfect sensing)."""
    return np.asarray(evaluate_record(result, ["failsafe_count"]).failsafe_count, dtype=np.int64)


def filter_shortfall_count(result: SimulationResult) -> np.ndarray:
    """:class:`ShortfallCount` of a whole record, (N,) int (zero where sensing covers the filter's reach)."""
    return np.asarray(evaluate_record(result, ["filter_shortfall_count"]).filter_shortfall_count, dtype=np.int64)


def jam_time(result: SimulationResult) -> float:
    """:class:`JamTime` of a whole record, agent-seconds."""
    return float(evaluate_record(result, ["jam_time"]).jam_time)

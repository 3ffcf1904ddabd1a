"""A run advanced one control period at a time, by the loop's own command or a caller's.

:func:`~swarmfield.engine.run.simulate` runs a scenario from start to end. A learning
environment (:mod:`swarmfield.envs`), a bridge to vehicles or one process per agent needs the same
run cut at its controller samples, with the command of each period chosen from outside. A
:class:`Stepper` is that run: built by the same :func:`~swarmfield.engine.run._build` (the same
swarm, loop, plant, faults, targets and observers) and advanced by the same two halves of a step
(:func:`~swarmfield.engine.run.begin_step`, :func:`~swarmfield.engine.run.end_step`), so a stepper
that always takes the loop's command gives :func:`simulate`'s trajectory, bit for bit.

The controller is sampled: a command is chosen at t = n T (T the scenario's
``controller.sample_period``, else its step dt) and held over the period, as a digital
controller does. A scenario with no sample period and the loop closed inside the Runge-Kutta
stages runs here with T = dt (its ``controller.sample_period`` is set so, and the result says so).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.run import _build, _finish, _observe, begin_step, end_step
from swarmfield.record.result import SimulationResult
from swarmfield.registry import SATURATIONS

__all__ = ["Stepper", "Controller", "Replay", "sampled"]


def sampled(scn: Scenario) -> Scenario:
    """``scn`` with a sampled controller: its own ``controller.sample_period``, else dt."""
    if scn.controller.sample_period is not None:
        return scn
    controller = scn.controller.model_copy(update={"sample_period": scn.dt})
    return scn.model_copy(update={"controller": controller})


class Stepper:
    """One run of ``scn`` (B swarms) advanced a control period at a time.

    Parameters
    ----------
    scn : the scenario (made sampled by :func:`sampled`).
    positions, velocities : (B, N, 3), optional; default the scenario's own start (B = 1).
    fields : recorded fields (default none: nothing is recorded, see ``simulate_batch``).
    metrics : metrics kept on the fly (default none); ``None`` for every one.
    observers : more watchers of every sample.

    Attributes
    ----------
    n : the step at which the next command is chosen; t : its time, s.
    evaluation : the loop's :class:`~swarmfield.engine.loop.Evaluation` at the current sample
        (its ``applied``: the command the scenario's own controller would give).
    now : the :class:`~swarmfield.engine.loop.StepInput` at the current sample (v* in force).
    """

    def __init__(
        self,
        scn: Scenario,
        positions: np.ndarray | None = None,
        velocities: np.ndarray | None = None,
        fields: tuple[str, ...] = (),
        metrics: list[str] | None = (),
        observers: tuple = (),
    ):
        self.scenario = sampled(scn)
        self._run = _build(
            self.scenario, positions, velocities, fields, None, None if metrics is None else list(metrics)
        )
        self._run.observers.extend(observers)
        self.hold = self._run.hold_every
        self.period = self.hold * self.scenario.dt
        self.saturation = SATURATIONS.get(self.scenario.controller.saturation, "controller.saturation")
        self.max_acceleration = np.broadcast_to(self._run.arrays.max_acceleration, self.x.shape[:2])
        self.n = 0
        self.done = False
        self._sample()

    # -- state -------------------------------------------------------------------------------------

    @property
    def x(self) -> np.ndarray:
        """Positions now, (B, N, 3), m (a read-only view)."""
        view = self._run.y[0].view()
        view.flags.writeable = False
        return view

    @property
    def v(self) -> np.ndarray:
        """Velocities now, (B, N, 3), m/s (a read-only view)."""
        view = self._run.y[1].view()
        view.flags.writeable = False
        return view

    @property
    def t(self) -> float:
        return self.n * self.scenario.dt

    @property
    def steps(self) -> int:
        """The run's integrator steps (its duration over dt)."""
        return self._run.steps

    @property
    def security_distance(self) -> np.ndarray:
        return self._run.c

    @property
    def vanished(self) -> np.ndarray:
        """(N,) bool: the agents a ``vanish`` fault has removed by the current sample."""
        faults = getattr(self._run.loop, "faults", None)
        if faults is None:
            return np.zeros(self.x.shape[1], dtype=bool)
        return np.array(faults.active("vanish", self.t), dtype=bool)

    @property
    def rng(self) -> np.random.Generator:
        """The run's one generator (what a caller draws, it draws from here, in order)."""
        return self._run.rng

    def _sample(self) -> None:
        self.now, self.evaluation, self._gone, _ = begin_step(self._run, self.n)

    # -- stepping ----------------------------------------------------------------------------------

    def saturate(self, acceleration: np.ndarray) -> np.ndarray:
        """``acceleration`` (B, N, 3) bounded by u_max/m as the scenario's saturation does (Eq. 2.40)."""
        return self.saturation(np.asarray(acceleration, dtype=np.float64), self.max_acceleration)[0]

    def advance(self, command: np.ndarray | None = None) -> bool:
        """Hold ``command`` (B, N, 3), m/s^2 (default: the loop's own) over one control period.

        The command is applied as given (:meth:`saturate` bounds it). Returns False once the run
        has reached its end (its last sample observed); advancing then raises.
        """
        if self.done:
            raise RuntimeError("the run has ended; build a new Stepper")
        if command is not None:
            command = np.array(command, dtype=np.float64).reshape(self.evaluation.applied.shape)
        run, now, ev, gone = self._run, self.now, self.evaluation, self._gone
        for k in range(self.hold):
            if k:
                now, ev, gone, _ = begin_step(run, self.n)
            if not end_step(run, self.n, now, ev, gone, k == 0, command if k == 0 else None):
                self.done = True
                return False
            self.n += 1
        if self.n >= run.steps:
            # the run's last sample: observed, no step follows it
            now, ev, gone, at_sample = begin_step(run, self.n)
            end_step(run, self.n, now, ev, gone, at_sample)
            self.done = True
            return False
        self._sample()
        return True

    def result(self) -> list[SimulationResult]:
        """The run so far as results (one per swarm), as :func:`simulate` returns them."""
        return _finish(self._run)


class Controller:
    """The scenario's controller (law, filter, sensing model, saturation) on states measured elsewhere.

    What a bridge to vehicles runs at each control tick: ``command(x, v, t)`` evaluates every
    agent's law on the swarm's measured state, each agent with only what it senses (its
    neighbourhood, the sensing model's frames), and returns the commanded accelerations. The
    target schedule advances on the measured positions, as in a run.

    Parameters
    ----------
    scn : the scenario (made sampled by :func:`sampled`); x0, v0 : (N, 3) the start.
    """

    def __init__(self, scn: Scenario, x0: np.ndarray, v0: np.ndarray):
        self.scenario = sampled(scn)
        x0 = np.asarray(x0, dtype=np.float64)[None]
        v0 = np.asarray(v0, dtype=np.float64)[None]
        self._run = _build(self.scenario, x0, v0, (), None, [])
        self.period = self._run.hold_every * self.scenario.dt
        self.plant = self._run.plant
        self._ticked = False

    def command(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        """The commanded accelerations (N, 3), m/s^2, at measured positions and velocities (N, 3), time t (s)."""
        run = self._run
        xb = np.asarray(x, dtype=np.float64)[None]
        vb = np.asarray(v, dtype=np.float64)[None]
        if self._ticked:  # the step boundary at t, as a run advances its targets after each step
            run.targets.advance(np.stack([xb, vb]), t)
        self._ticked = True
        now = run.targets.now(t, xb)
        if self.scenario.sensing is not None:
            run.loop.perceive(xb, vb, run.rng, now)
        return np.array(run.loop.evaluate(xb, vb, now).applied[0])

    def setpoint_rate(self, a: np.ndarray, v: np.ndarray, s: np.ndarray) -> np.ndarray:
        """s' under command ``a``: how the vehicle model moves its velocity setpoint (N, 3), m/s^2."""
        if self.plant is None:
            return np.asarray(a, dtype=np.float64)
        state = np.stack([np.zeros_like(v), v, s])[:, None]
        return self.plant.rates(state, np.asarray(a, dtype=np.float64)[None])[2][0]


class Replay:
    """A run's recorder and metrics fed a trajectory flown elsewhere (agent processes, vehicles).

    ``sample(n, x, v, applied)`` for every step n = 0..T in order: the state measured at t_n and
    the command that was held from it; the loop is evaluated there for what the record keeps
    beside the state (the law's outputs, the sensed neighbour), exactly as the simulator records
    a run. :meth:`result` is the run's :class:`~swarmfield.record.result.SimulationResult`, whose
    metrics are computed as ``swarmfield run`` computes them.
    """

    def __init__(self, scn: Scenario, x0: np.ndarray, v0: np.ndarray):
        self.scenario = sampled(scn)
        self._run = _build(self.scenario, np.asarray(x0, float)[None], np.asarray(v0, float)[None], None, None)

    def sample(self, n: int, x: np.ndarray, v: np.ndarray, applied: np.ndarray) -> None:
        run = self._run
        t = n * self.scenario.dt
        y = np.stack([np.asarray(x, float), np.asarray(v, float)])[:, None]
        if n:
            run.targets.advance(y, t)  # the step boundary at t_n, as after a simulator's step
        run.y = y
        now = run.targets.now(t, y[0])
        if n % run.hold_every:
            now = replace(now, sampled=False)
        ev = run.loop.evaluate(y[0], y[1], now)
        _observe(run, n, t, now, ev, np.asarray(applied, float)[None], None)
        run.t_done = t

    def result(self) -> SimulationResult:
        return _finish(self._run)[0]

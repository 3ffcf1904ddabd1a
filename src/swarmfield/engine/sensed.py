"""The closed loop for laws that sense a neighbourhood, and for any law behind a safety filter.

One evaluation, for every agent of every swarm at once:

1. ``nb = sense(x, v, ...)``             k nearest within range, and obstacles (:mod:`swarmfield.sensing`);
                                          the law sees ``controller.neighbours`` of them, the
                                          filter ``controller.cbf.neighbours``
2. ``a_nom = law(nb)``                    the nominal command (the thesis's law sees slot 0 only)
3. ``a, filtered, infeasible = safety(a_nom, nb)``   optional (:mod:`swarmfield.safety`); a jammed
                                          agent's a_nom first turned right (:mod:`swarmfield.safety.jams`)
4. ``a, active = saturate(a, u_max/m)``   Eq. 2.40

It meets the :class:`~swarmfield.engine.loop.Loop` contract; the step's
time (for faults) and target index (for formation shapes) arrive in its
:class:`~swarmfield.engine.loop.StepInput`. It runs every law and filter, at any N.

A law with a compiled form (:meth:`~swarmfield.laws.base.Law.compiled`: ``gradient_apf``,
``olfati_saber``, ``reynolds``, ``formation`` with the built-in potentials), run without a filter,
with perfect sensing, no faults and point obstacles, skips steps 1-2's arrays: the k nearest from
``k_nearest`` (the compiled cell list for large swarms) and the law from
:func:`~swarmfield.laws.kernels.neighbourhood_law`, which reads each neighbour's state in place.
Behind the filter with exact sensing (no robust bounds; any form with an ``indexed`` method:
``backup``, ``braking``, ``exponential``), such a law runs the same way,
and so does the thesis's law (the fused path's per-agent law, given each agent's nearest), and so
does the filter (:meth:`~swarmfield.safety.filter.BackupForm.indexed`: each agent forms its
pairs from the positions and the neighbour indices as it filters, the same numbers as from the
neighbourhood's arrays): no (B, N, K, 3) array is made. ``compiled=False``
(``controller.engine: reference``) keeps the numpy law, the reference. Every other filter path
builds the neighbourhood's arrays around compiled per-agent problems (see ``docs/benchmarks.md``).

A small swarm (all pairs) on either compiled path runs whole blocks of steps in one compiled call
(:attr:`~swarmfield.engine.sensed_compiled.CompiledSensing.run_steps`, :mod:`swarmfield.engine.batch_kernels`): the same k nearest, law,
jam rule, filter, saturation and jam timers for every swarm of a batch, bit for bit these numbers.

This module holds the loop and its numpy path; the compiled paths, the agent order they keep and
the blocks are :class:`~swarmfield.engine.sensed_compiled.CompiledSensing`, which the loop inherits.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from swarmfield.engine.loop import Evaluation, StepInput, closed_loop_rhs
from swarmfield.engine.sensed_compiled import CompiledSensing
from swarmfield.laws.base import LawOutput, Observation
from swarmfield.registry import SAFETY_FORMS
from swarmfield.safety.backup import TOLERANCE
from swarmfield.safety.coverage import brake_command, covered, shortfall
from swarmfield.safety.filter import BackupForm
from swarmfield.safety.saturation import saturate_norm
from swarmfield.sensing.neighbourhood import KNearest, Neighbourhood, obstacle_offsets, sense

__all__ = ["SensingLoop", "DEFAULT_NEIGHBOURS"]

#: Neighbours sensed when ``controller.neighbours`` is not given.
DEFAULT_NEIGHBOURS = 8


def thesis_observation(
    nb: Neighbourhood, obstacles: np.ndarray, shaped: bool = False
) -> tuple[Observation, np.ndarray]:
    """The thesis's view of a neighbourhood: the nearest neighbour and the nearest obstacle
    (for spheres and cylinders, its nearest surface point)."""
    j = nb.index[..., 0]
    has_j = j >= 0
    if len(obstacles):
        d2 = np.einsum("bnmk,bnmk->bnm", nb.p_o, nb.p_o)
        oidx = np.argmin(d2, axis=2)  # first minimum: ties to the lowest index
        if shaped:
            x_o = nb.x - np.take_along_axis(nb.p_o, oidx[..., None, None], axis=2)[:, :, 0]
        else:
            x_o = obstacles[oidx]
    else:
        oidx = np.full(j.shape, -1, dtype=np.int64)
        x_o = np.zeros_like(nb.x)
    obs = Observation(
        x=nb.x,
        v=nb.v,
        v_target=nb.v_target,
        x_j=nb.x - nb.p[..., 0, :],
        v_j=nb.v_j[..., 0, :],
        has_j=has_j,
        c=nb.c,
        x_o=x_o,
        has_o=oidx >= 0,
        b=nb.b,
    )
    return obs, oidx


@dataclass(frozen=True)
class SensingLoop(CompiledSensing):
    """Sensing, law, optional safety filter and saturation, with the swarm's parameters.

    Parameters
    ----------
    law : a thesis law (``law(obs: Observation) -> LawOutput``) or a
        neighbourhood law (``senses = "neighbourhood"``, ``law(nb) -> (B, N, 3)``).
    neighbours : k, how many nearest neighbours the law senses.
    safety : callable ``(a_nom, nb) -> (a, filtered, infeasible)`` or None.
    safety_neighbours : how many nearest neighbours the filter senses.
    security_distance, obstacle_clearance, max_acceleration : (B, N)
    obstacles : (M, 3), m
    sensing_range : m
    formation : :class:`~swarmfield.laws.shapes.FormationSchedule` or None; the
        law then sees each agent's slot and its neighbours' (or the spacing).
    compiled : run the law's compiled form where it has one and nothing else needs the
        neighbourhood's arrays (see the module doc); False: always the numpy law.
    """

    law: object
    neighbours: int
    safety: object
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray
    obstacles: np.ndarray
    sensing_range: float = np.inf
    saturate: object = saturate_norm
    safety_neighbours: int = 0
    perception: object = None
    faults: object = None
    geometry: object = None
    formation: object = None
    jams: object = None
    compiled: bool = True
    reorder: bool = False
    filter_max_speed: float | None = None
    filter_capacity: int | None = None

    @cached_property
    def coverage(self) -> tuple[float, float] | None:
        """(T, c) where the filter guards every neighbour within reach (the ``backup`` form,
        :mod:`swarmfield.safety.coverage`): its period and the largest pair distance with margin
        and tolerance; else None (the filter guards its k nearest)."""
        if self.safety is None or getattr(self.safety, "neighbours", None) is None:
            return None
        if type(SAFETY_FORMS.get(self.safety.form, "controller.cbf.form")) is not BackupForm:
            return None
        c = float(np.max(self.security_distance)) + self.safety.margin + TOLERANCE
        return float(self.safety.period), c

    def _nearest(self, x: np.ndarray, v: np.ndarray, max_acceleration) -> np.ndarray:
        """The search's answer (B, N, K), its capacity grown (doubled, never shrunk) until every
        agent's last slot is empty or beyond the largest reach it could need: a fixed k never leaves
        out a neighbour the filter must guard. The capacity changes no answer, only how many slots."""
        index = self.search(x)
        if self.coverage is None:
            return index
        T, c = self.coverage
        N = x.shape[1]
        top = N - 1 if self.filter_capacity is None else max(self.filter_capacity, self.search.k)
        while index.shape[2] < min(top, N - 1) and not covered(x, v, max_acceleration, index, c, T):
            k = min(2 * index.shape[2], top, N - 1)
            self.__dict__["search"] = KNearest(k, self.sensing_range, rank=self.search.rank)
            index = self.search(x)
        return index

    def _filter_slots(self, K: int) -> int:
        """How many of the sensed slots the filter is given: all of them where it guards what is in
        reach (at most ``filter_capacity``), else its k nearest."""
        if self.coverage is None:
            return min(self.safety_neighbours, K)
        return K if self.filter_capacity is None else min(self.filter_capacity, K)

    def _shortfall(self, x, v, max_acceleration, index):
        """The agents whose sensing cannot give every neighbour within reach (:func:`~swarmfield.safety.coverage.shortfall`), or None."""
        if self.coverage is None:
            return None
        T, c = self.coverage
        return shortfall(
            x, v, max_acceleration, index, c, T, self.sensing_range, self.filter_max_speed, self.filter_capacity
        )

    def _answer_shortfall(self, short, nominal, held, infeasible, v, max_acceleration):
        """Shortfall agents brake (which keeps their share of every pair, sensed or not)."""
        if short is None or not short.any():
            return nominal, held, infeasible, None if short is None else short
        T = self.coverage[0]
        nominal = np.where(short[..., None], brake_command(v, max_acceleration, T), nominal)
        return nominal, held | short, infeasible, short

    @cached_property
    def search(self) -> KNearest:
        """The run's k-nearest search (k: the law's and the filter's, the larger; exact, cached)."""
        return KNearest(max(self.neighbours, self.safety_neighbours), self.sensing_range)

    def _sense(self, x: np.ndarray, v: np.ndarray, v_target=None) -> Neighbourhood:
        vt = np.zeros((x.shape[0], 1, 3)) if v_target is None else v_target
        index = self._nearest(x, v, self.max_acceleration)
        return sense(
            x,
            v,
            vt,
            max(self.neighbours, self.safety_neighbours),
            self.sensing_range,
            self.security_distance,
            self.obstacle_clearance,
            self.max_acceleration,
            self.obstacles,
            self.geometry,
            search=lambda _x: index,
        )

    def _with_faults(self, nb: Neighbourhood, t: float) -> Neighbourhood:
        """Vanished agents' own rows zeroed (nobody senses them already); biased agents' own state offset."""
        gone = self.faults.active("vanish", t)[None, :]
        if gone.any():
            z3 = lambda a: np.where(gone[..., None], 0.0, a)  # noqa: E731
            z4 = lambda a: np.where(gone[..., None, None], 0.0, a)  # noqa: E731
            nb = replace(
                nb,
                x=z3(nb.x),
                v=z3(nb.v),
                p=z4(nb.p),
                w=z4(nb.w),
                v_j=z4(nb.v_j),
                p_o=z4(nb.p_o),
                present=nb.present & ~gone[..., None],
                p_oc=None if nb.p_oc is None else z4(nb.p_oc),
            )
        biased = self.faults.active("bias", t)
        if biased.any():
            x, v = self.faults.bias_own(nb.x, nb.v, t)
            nb = replace(
                nb,
                x=x,
                v=v,
                p=nb.p + (x - nb.x)[:, :, None, :],
                w=nb.w + (v - nb.v)[:, :, None, :],
                p_o=nb.p_o + (x - nb.x)[:, :, None, :],
                p_oc=None if nb.p_oc is None else nb.p_oc + (x - nb.x)[:, :, None, :],
            )
        return nb

    def perceive(self, x: np.ndarray, v: np.ndarray, rng: np.random.Generator, now: StepInput) -> None:
        """A sample's frames (imperfect sensing only, :mod:`swarmfield.sensing.perception`)."""
        if self.perception is not None:
            self.perception.update(x, v, self._sense, rng)

    @cached_property
    def direct(self):
        """The law's own compiled evaluation from the state (``law.direct``: ``orca``, which finds its
        neighbours with the cell list at any N), where nothing else needs the neighbourhood's arrays."""
        plain = self.perception is None and self.faults is None and self.geometry is None and self.safety is None
        fn = getattr(self.law, "direct", None)
        if not (self.compiled and plain and self.jams is None and self.formation is None):
            return None
        return fn

    def _evaluate_direct(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation:
        u, index = self.direct(
            x, v, now.v_target, self.security_distance, self.obstacle_clearance, self.neighbours, self.sensing_range
        )
        nan = np.full(x.shape[:2], np.nan)  # V_i of Eq. 2.44 belongs to the thesis's law
        out = LawOutput(acceleration=u, V=nan, V_r=nan, V_o=nan, dV_r=nan, dV_o=nan)
        if len(self.obstacles):
            d = x[:, :, None, :] - np.asarray(self.obstacles)[None, None]
            oidx = np.argmin(np.einsum("bnmk,bnmk->bnm", d, d), axis=2)
        else:
            oidx = np.full(x.shape[:2], -1, dtype=np.int64)
        applied, active = self.saturate(u, self.max_acceleration)
        return Evaluation(applied, active, index[..., 0], oidx, out)

    def evaluate(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation:
        """Evaluate at positions ``x`` and velocities ``v`` (B, N, 3)."""
        if self.direct is not None:
            return self._evaluate_direct(x, v, now)
        if self.kernel is not None:
            return self._evaluate_compiled(x, v, now)
        if self.filter_kernel is not None:
            return self._evaluate_filtered(x, v, now)
        v_target = now.v_target
        if self.perception is None:
            sensed = self._sense(x, v, v_target)
        else:
            p_o = obstacle_offsets(x, self.obstacles, self.geometry)
            sensed = self.perception.neighbourhood(x, v, v_target, p_o)
            if self.geometry is not None:  # the map is known: the shapes from the own current position
                sensed = replace(sensed, p_oc=x[:, :, None, :] - self.geometry.centres[None, None])
        if self.faults is not None:
            sensed = self._with_faults(sensed, now.t)
        nb = sensed.first(self.neighbours)  # the law sees its own k; the filter may see more
        if self.formation is not None:
            nb = self.formation.attach(nb, now.target_index)
        if getattr(self.law, "senses", "nearest") == "neighbourhood":
            nominal = self.law(nb)
            nan = np.full(x.shape[:2], np.nan)
            # V_i of Eq. 2.44 belongs to the thesis's law; other laws have none.
            out = LawOutput(acceleration=nominal, V=nan, V_r=nan, V_o=nan, dV_r=nan, dV_o=nan)
            if len(self.obstacles):
                oidx = np.argmin(np.einsum("bnmk,bnmk->bnm", nb.p_o, nb.p_o), axis=2)
            else:
                oidx = np.full(x.shape[:2], -1, dtype=np.int64)
        else:
            obs, oidx = thesis_observation(nb, self.obstacles, self.geometry is not None)
            out = self.law(obs)
            nominal = out.acceleration
        filtered = infeasible = jammed = short = None
        if self.safety is not None:
            ruled = None
            if self.jams is not None:  # the right-hand rule replaces the nominal command; the filter still checks it
                nominal, ruled = self.jams.perturb(nominal, sensed, now.t)
            guarded = sensed.first(self._filter_slots(sensed.index.shape[2]))
            nominal, held, infeasible = self.safety(nominal, guarded)
            short = self._shortfall(x, v, self.max_acceleration, guarded.index)
            nominal, held, infeasible, short = self._answer_shortfall(
                short, nominal, held, infeasible, v, self.max_acceleration
            )
            # recorded: the safety layer changed the law's command (the Lyapunov check skips it)
            filtered = held if ruled is None else held | ruled
        applied, active = self.saturate(nominal, self.max_acceleration)
        if self.faults is not None:
            applied = self.faults.override(applied, now.t)
        if self.jams is not None:
            if now.sampled:
                self.jams.observe(now.t, held, applied, v, v_target, self.max_acceleration)  # the filter's own hold
            jammed = self.jams.jammed
        if self.perception is None:
            return Evaluation(
                applied, active, nb.nearest, oidx, out, filtered, infeasible, jammed=jammed, shortfall=short
            )
        applied, failsafe = self.perception.override(applied, v, self.max_acceleration)
        return Evaluation(
            applied,
            active,
            nb.nearest,
            oidx,
            out,
            filtered,
            infeasible,
            failsafe=failsafe,
            info_age=self.perception.age,
            jammed=jammed,
            shortfall=short,
        )

    def advance(self, method, y: np.ndarray, dt: float, now: StepInput, applied: np.ndarray) -> np.ndarray:
        """One step of ``method`` from ``y`` (2, B, N, 3), the loop closed at every stage."""
        return method.step(closed_loop_rhs(self, now), now.t, y, dt, f0=np.stack([y[1], applied]))

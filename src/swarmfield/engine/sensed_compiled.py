"""The sensed loop's compiled paths (:class:`~swarmfield.engine.sensed.SensingLoop` inherits them).

The law's compiled form without a filter (:attr:`CompiledSensing.kernel`), a compiled law or the
thesis's behind a filter that forms its pairs in place (:attr:`CompiledSensing.filter_kernel`), the
agent order they keep (cell order, for memory locality) and blocks of steps in one compiled call
for small swarms (:attr:`CompiledSensing.run_steps`, :mod:`swarmfield.engine.batch_kernels`). The
module doc of :mod:`swarmfield.engine.sensed` says when each runs; the numbers are those of the
numpy path, bit for bit or to rounding as it says.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from swarmfield.engine import batch_kernels as bk
from swarmfield.engine.fused import FusedThesisLoop
from swarmfield.engine.loop import Block, Evaluation, StepInput
from swarmfield.laws.base import LawOutput, runs_fused
from swarmfield.laws.kernels import family_code, law_params, neighbourhood_law, tracked_neighbourhood_law
from swarmfield.registry import SAFETY_FORMS
from swarmfield.runtime import kernel_array, threads_for
from swarmfield.safety.backup import FALLBACKS, ITERATIONS, TOLERANCE
from swarmfield.safety.filter import BackupForm, PairwiseForm
from swarmfield.safety.saturation import saturate_component, saturate_norm
from swarmfield.sensing.cells import build_index, cell_size
from swarmfield.sensing.neighbourhood import BRUTE_FORCE_UP_TO, KNearest

__all__ = ["CompiledSensing", "ALL_PAIRS_UP_TO"]

#: Up to this many agents a swarm behind the ``backup`` form runs in compiled blocks, which sense
#: every other agent so that the filter can guard all in reach (larger: step by step, the search
#: growing as needed).
ALL_PAIRS_UP_TO = 64


class _CellOrder:
    """The agent order the compiled path keeps (internal index -> agent, ``ids``) and the per-agent
    parameters in it: the loop's own fields stay in agent order."""

    def __init__(self, loop):
        B, N = np.shape(loop.security_distance)[0], np.shape(loop.max_acceleration)[-1]
        shape = (B, N)
        self.ids = np.arange(N, dtype=np.int64)
        self.c = kernel_array(loop.security_distance, np.float64, shape)
        self.b = kernel_array(loop.obstacle_clearance, np.float64, shape)
        self.max_acceleration = kernel_array(loop.max_acceleration, np.float64, shape)
        # made once, not at every evaluation (a million agents' NaN slots are 24 MB): no formation
        # shape (slots and spacing NaN), and no Lyapunov function
        self.no_shape = (np.full((B, N, 3), np.nan), np.full(B, np.nan))
        self.no_potential = np.full(shape, np.nan)
        self.no_potential.flags.writeable = False

    def permute(self, perm: np.ndarray) -> None:
        self.ids = self.ids[perm]
        self.c = np.ascontiguousarray(self.c[:, perm])
        self.b = np.ascontiguousarray(self.b[:, perm])
        self.max_acceleration = np.ascontiguousarray(self.max_acceleration[:, perm])


class _NearestOnly:
    """What the jam rule reads of a neighbourhood (:meth:`~swarmfield.safety.jams.JamMonitor.perturb`):
    slot 0's presence and offset, and the own velocity. The offsets are made only if read: the rule
    reads them only while some agent is under it (a (B, N, 3) array at every step otherwise)."""

    def __init__(self, x: np.ndarray, v: np.ndarray, index: np.ndarray):
        self.x, self.v, self.nearest = x, v, index[..., 0]
        self.present = (self.nearest >= 0)[..., None]

    @cached_property
    def p(self) -> np.ndarray:
        has = self.present[..., 0]
        xj = np.take_along_axis(self.x, np.where(has, self.nearest, 0)[..., None], axis=1)
        return np.where(has[..., None], self.x - xj, 0.0)[:, :, None, :]


class CompiledSensing:
    """The compiled paths of :class:`~swarmfield.engine.sensed.SensingLoop`, which holds the fields they read."""

    @cached_property
    def order(self) -> _CellOrder:
        """The compiled path's agent order and per-agent parameters in it (see :meth:`preferred_order`)."""
        return _CellOrder(self)

    # With the compiled law, or a compiled law or the thesis's behind the in-place filter, the
    # simulator may keep the state permuted into cell order, as for the fused thesis law
    # (engine.fused): a neighbour then sits near its agent in memory, which at a million agents is
    # most of the cost of reading it. Ties still go to the lowest original index.
    def preferred_order(self, x: np.ndarray) -> np.ndarray | None:
        """A permutation into cell order (one swarm, a compiled path, ``reorder``), else None."""
        compiled = self.kernel is not None or self.filter_kernel is not None
        if not self.reorder or not compiled or x.shape[0] != 1:
            return None
        if x.shape[1] <= BRUTE_FORCE_UP_TO or not np.isfinite(x).all():
            return None
        xs = np.ascontiguousarray(x[0])
        return build_index(xs, cell_size(xs))[1]

    def permute(self, perm: np.ndarray) -> None:
        """Reorder like the state: new internal k is old internal perm[k]."""
        self.order.permute(perm)
        k = max(self.neighbours, self.safety_neighbours, self.search.k)  # the capacity it grew to
        self.__dict__["search"] = KNearest(k, self.sensing_range, rank=self.order.ids)
        # the thesis's nominal law behind the filter holds the per-agent parameters it was made with
        self.__dict__.pop("filter_kernel", None)
        if self.jams is not None:
            self.jams.permute(perm)
        if self.formation is not None:  # each agent's slot follows it (the law reads slots in place)
            self.__dict__["_slots"] = np.ascontiguousarray(self._slots[:, perm])

    @cached_property
    def kernel(self) -> np.ndarray | None:
        """The law's compiled form (a :data:`~swarmfield.laws.kernels.LAW_PARAMS` record), where this
        loop runs it (see the module doc), else None."""
        plain = self.perception is None and self.faults is None and self.geometry is None and self.safety is None
        if not (self.compiled and plain and self.jams is None):
            return None
        compiled = getattr(self.law, "compiled", None)
        return None if compiled is None else compiled()

    def _evaluate_compiled(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation:
        """Steps 1, 2 and 4 of the module doc with the compiled law."""
        B, N, _ = x.shape
        x = np.ascontiguousarray(x)
        v = np.ascontiguousarray(v)
        with threads_for(B * N * self.neighbours):
            return self._compiled_law(x, v, now, self.kernel, self.order)

    def _compiled_law(self, x, v, now, law, order: _CellOrder) -> Evaluation:
        tracked = self._tracked_law(x, v, now, law, order)
        if tracked is None:
            index = self.search(x)  # without a filter, k is the law's own
            u, oidx = self._law_kernel(x, v, now, law, index, order)
        else:
            index, u, oidx = tracked
        nan = order.no_potential  # V_i of Eq. 2.44 belongs to the thesis's law: read-only NaNs, made once
        out = LawOutput(acceleration=u, V=nan, V_r=nan, V_o=nan, dV_r=nan, dV_o=nan)
        applied, active = self.saturate(u, order.max_acceleration)
        return Evaluation(applied, active, index[..., 0], oidx, out)

    def _law_inputs(self, x, v, now, order: _CellOrder) -> tuple[tuple, tuple]:
        """The law kernels' swarm (x, v, v*, c, b, obstacles) and shape (slots, spacing)."""
        B = x.shape[0]
        slot, spacing = order.no_shape if self.formation is None else self._shape(now)
        vt = np.ascontiguousarray(np.broadcast_to(now.v_target, (B, np.shape(now.v_target)[-2], 3)), dtype=np.float64)
        obst = np.ascontiguousarray(self.obstacles, dtype=np.float64).reshape(-1, 3)
        return (x, v, vt, order.c, order.b, obst), (slot, spacing)

    def _law_kernel(self, x, v, now, law, index, order: _CellOrder):
        """The compiled law's commands (B, N, 3) and nearest obstacles (B, N) from neighbours ``index``."""
        B, N, _ = x.shape
        u = np.empty((B, N, 3))
        oidx = np.empty((B, N), dtype=np.int64)
        swarm, shape = self._law_inputs(x, v, now, order)
        neighbourhood_law(law, swarm, index, shape, (u, oidx))
        return u, oidx

    def _tracked_law(self, x, v, now, law, order: _CellOrder):
        """(index, u, oidx) from one pass that finds the k nearest among the search's candidate lists
        and runs the law (:func:`~swarmfield.laws.kernels.tracked_neighbourhood_law`: the search's own
        answers, then the law), where the search tracks one swarm and its lists still hold; else None
        (the caller searches, which builds the lists again where needed). One parallel pass a stage
        instead of three: on a busy machine each costs a wake-up of the threads."""
        tracker = self.search.tracker_for(x)
        tracked = None if tracker is None else tracker.tracked(x.shape[1])
        if tracked is None:
            return None
        N = x.shape[1]
        u = np.empty((1, N, 3))
        oidx = np.empty((1, N), dtype=np.int64)
        swarm, shape = self._law_inputs(x, v, now, order)
        tracked_neighbourhood_law(law, swarm, tracked, shape, (u, oidx))
        if not tracker.accept(tracked[-1], N):
            return None
        return tracked[-2], u, oidx

    @cached_property
    def _slots(self) -> np.ndarray:
        """The formation's slots of every entry (E, N, 3) in the internal agent order (see :meth:`permute`)."""
        return self.formation.plan.slots

    def _shape(self, now: StepInput) -> tuple[np.ndarray, np.ndarray]:
        """The formation's slots (B, N, 3) and spacing (B,) under the entries in force (NaN: none)."""
        slot = np.ascontiguousarray(self._slots[now.target_index], dtype=np.float64)
        return slot, np.ascontiguousarray(self.formation.plan.spacing[now.target_index], dtype=np.float64)

    @cached_property
    def filter_kernel(self):
        """``(nominal, form)`` where this loop runs the law compiled and the filter in place (see the
        module doc), else None: ``nominal(x, v, now, index)`` gives the law's command, its
        :class:`~swarmfield.laws.base.LawOutput` and the nearest obstacles from the neighbours ``index``."""
        plain = self.perception is None and self.faults is None and self.geometry is None
        if not (self.compiled and plain and self.safety is not None and getattr(self.safety, "robust", 1) is None):
            return None
        form = SAFETY_FORMS.get(self.safety.form, "controller.cbf.form")
        if not hasattr(form, "indexed"):
            return None
        if runs_fused(self.law):  # the law's nominal command from the fused path's per-agent law
            if family_code(self.law.repulsive) is None or family_code(self.law.obstacle) is None:
                return None
            order = self.order
            fused = FusedThesisLoop(
                self.law, order.c, order.b, order.max_acceleration, self.obstacles, self.sensing_range
            )

            def thesis(x, v, now, index):
                ev = fused.evaluate_given(x, v, now, np.array(index[..., 0]))
                return ev.law.acceleration, ev.law, ev.obstacle

            return thesis, form
        compiled = getattr(self.law, "compiled", None)
        law = None if compiled is None else compiled()
        if law is None:
            return None

        def neighbourhood(x, v, now, index):
            k = min(self.neighbours, index.shape[2])
            u, oidx = self._law_kernel(x, v, now, law, np.ascontiguousarray(index[..., :k]), self.order)
            nan = self.order.no_potential  # V_i of Eq. 2.44 belongs to the thesis's law
            return u, LawOutput(acceleration=u, V=nan, V_r=nan, V_o=nan, dV_r=nan, dV_o=nan), oidx

        return neighbourhood, form

    def _evaluate_filtered(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation:
        """Steps 1-4 of the module doc with the compiled law and the in-place filter."""
        nominal_of, form = self.filter_kernel
        order = self.order
        B, N, _ = x.shape
        x = np.ascontiguousarray(x)
        v = np.ascontiguousarray(v)
        with threads_for(B * N * self.search.k):
            # the law's k and the filter's, the larger, nearest first; more where more are in reach
            index = self._nearest(x, v, order.max_acceleration)
        u, out, oidx = nominal_of(x, v, now, index)
        nominal, ruled = u, None
        if self.jams is not None:  # the right-hand rule reads the nearest neighbour only
            nominal, ruled = self.jams.perturb(nominal, _NearestOnly(x, v, index), now.t)
        ks = self._filter_slots(index.shape[2])
        fidx = index if ks == index.shape[2] else np.ascontiguousarray(index[..., :ks])
        nominal, held, infeasible = form.indexed(
            nominal, x, v, fidx, order.c, order.max_acceleration, order.b, self.obstacles, self.safety,
        )  # fmt: skip
        short = self._shortfall(x, v, order.max_acceleration, fidx)
        nominal, held, infeasible, short = self._answer_shortfall(
            short, nominal, held, infeasible, v, order.max_acceleration
        )
        filtered = held if ruled is None else held | ruled
        applied, active = self.saturate(nominal, order.max_acceleration)
        jammed = None
        if self.jams is not None:
            if now.sampled:
                self.jams.observe(now.t, held, applied, v, now.v_target, order.max_acceleration)
            jammed = self.jams.jammed
        return Evaluation(
            applied, active, index[..., 0], oidx, out, filtered, infeasible, jammed=jammed, shortfall=short
        )

    @property
    def block_hold(self) -> int | None:
        """How a block's steps run: the command held over each step (1) behind the filter, else
        the loop closed at every stage (None); the simulator's own step (``engine.run``)."""
        return None if self.safety is None else 1

    @cached_property
    def run_steps(self):
        """:meth:`_run_steps` where this loop's steps can run in compiled blocks, else None.

        Blocks take small swarms (all pairs) with perfect sensing, no faults, point obstacles and a
        built-in saturation (a formation's shape too, which one target entry keeps), running a
        compiled law (:attr:`kernel`), or a compiled law or the thesis's behind the ``backup``,
        ``braking`` or ``exponential`` form (:attr:`filter_kernel`).
        """
        N = np.shape(self.max_acceleration)[-1]
        if N > BRUTE_FORCE_UP_TO:
            return None
        if self.saturate is not saturate_norm and self.saturate is not saturate_component:
            return None
        if self.kernel is not None:
            return self._run_steps
        if self.filter_kernel is None:
            return None
        if self.coverage is not None and (N - 1 > ALL_PAIRS_UP_TO or self._checks_shortfall):
            return None  # the blocks guard all pairs of small swarms and answer no shortfall
        form = self.filter_kernel[1]
        if type(form) is not BackupForm and not (
            type(form) is PairwiseForm and form.kind in ("braking", "exponential")
        ):
            return None
        return self._run_steps

    @property
    def _checks_shortfall(self) -> bool:
        """Whether some agent's sensing may fall short (a capacity, or a finite range with a speed bound)."""
        ranged = np.isfinite(self.sensing_range) and self.filter_max_speed is not None
        return self.filter_capacity is not None or bool(ranged)

    def _law_codes(self) -> tuple[int, np.ndarray, np.ndarray]:
        """The law's code and parameters for :func:`~swarmfield.engine.batch_kernels.run_sensed_steps`."""
        law = self.law
        if runs_fused(law):
            printed = 1.0 if law.chain_rule == "printed" else 0.0
            codes = (family_code(law.repulsive), law.k_r, law.p, family_code(law.obstacle), law.k_o, law.s, law.k)
            return bk.THESIS, law_params(), np.array([*codes, printed], dtype=np.float64)
        prm = law.compiled()
        return int(prm["law"][0]), prm, np.zeros(8)

    def _filter_codes(self) -> tuple[int, np.ndarray]:
        """The filter's code and parameters for the batch loop (its module doc)."""
        if self.safety is None:
            return bk.FILTER_NONE, np.zeros(10)
        g, form = self.safety, self.filter_kernel[1]  # the form itself, whatever name it is registered under
        code = bk.FILTER_BACKUP if type(form) is BackupForm else bk.FILTER_PAIRWISE
        prm = [g.margin, g.period, TOLERANCE, ITERATIONS, FALLBACKS[g.fallback], g.rate, g.share]
        # the pairwise forms have no braking trajectory to weigh blends on: their least is stop
        prm += [getattr(form, "kind", None) == "exponential", g.fallback != "drop"]
        # the backup form's always-guarded nearest; it also guards every pair in reach (all are sensed)
        prm += [g.neighbours if g.neighbours is not None else np.iinfo(np.int32).max]
        return code, np.array(prm, dtype=np.float64)

    def _jam_state(self, B: int, N: int):
        """The jam detector's switch, parameters and (B, N) state, kept in place by the blocks."""
        jams = self.jams
        if jams is None:
            return False, np.zeros(7), np.zeros((B, N)), np.full((B, N), -np.inf), np.zeros((B, N), dtype=np.bool_)
        jams._start((B, N))
        for name in ("timer", "until", "jammed"):  # contiguous and writable: the kernel writes them
            setattr(jams, name, kernel_array(getattr(jams, name)))
        prm = np.array([jams.after, jams.command, jams.hold, jams.speed, jams.gain, jams.eps, jams.period])
        return jams.rule == "right_hand", prm, jams.timer, jams.until, jams.jammed

    def _run_steps(self, method, y, dt, now: StepInput, S: int, step_last: bool = True, n0: int = 0):
        """S samples and steps of every swarm in one compiled call (no Python per step).

        ``y`` (2, B, N, 3) is the state at sample ``n0``; what ``now`` holds (v*, the target entry
        and with it a formation's shape) holds over the block.
        Returns the state after the block's steps (after S - 1 without ``step_last``) and the
        samples (:class:`~swarmfield.engine.loop.Block`): the same numbers as S evaluations and
        steps of the simulator, bit for bit.
        """
        x = np.array(y[0], dtype=np.float64, order="C")
        v = np.array(y[1], dtype=np.float64, order="C")
        B, N, _ = x.shape
        order = self.order
        vt = kernel_array(now.v_target, np.float64, (B, np.shape(now.v_target)[-2], 3))
        obst = np.ascontiguousarray(self.obstacles, dtype=np.float64).reshape(-1, 3)
        slot, spacing = order.no_shape if self.formation is None else self._shape(now)
        kl, ks = self.neighbours, self.safety_neighbours if self.safety is not None else 0
        if self.coverage is not None:
            ks = N - 1  # every pair sensed: the filter guards those within reach (safety.coverage)
        K = max(1, min(max(kl, ks), N - 1))
        law, prm, tp = self._law_codes()
        filt, fprm = self._filter_codes()
        jam, jprm, timer, until, jammed = self._jam_state(B, N)
        A = np.array(method.A, dtype=np.float64).reshape(method.stages, method.stages)
        bw = np.array(method.b, dtype=np.float64)
        xs, vs, a, desired = (np.empty((S, B, N, 3)) for _ in range(4))
        active = np.empty((S, B, N), dtype=np.bool_)
        nbr, near, oidx = (np.empty((S, B, N), dtype=np.int64) for _ in range(3))
        thesis = law == bk.THESIS
        diag = (S, B, N) if thesis else (1, 1, 1)
        V, Vr, Vo, dVr, dVo = (np.empty(diag) for _ in range(5))
        flags = (S, B, N) if filt != bk.FILTER_NONE else (1, 1, 1)
        filtered, infeasible, jam_out = (np.zeros(flags, dtype=np.bool_) for _ in range(3))
        with threads_for(B * N * N * method.stages):
            bk.run_sensed_steps(
                (x, v),
                (vt, order.c, order.b, order.max_acceleration, obst, slot, spacing),
                (K, min(kl, K), min(ks, K), float(self.sensing_range) ** 2),
                (law, prm, tp, self.saturate is saturate_component),
                (filt, fprm, jam, jprm, timer, until, jammed),
                (int(n0), float(dt), A, bw, step_last),
                (xs, vs, a, active, nbr, near, oidx, desired, V, Vr, Vo, dVr, dVo),
                (filtered, infeasible, jam_out),
            )
        if not thesis:  # V_i of Eq. 2.44 belongs to the thesis's law
            V = Vr = Vo = dVr = dVo = np.broadcast_to(order.no_potential, (S, B, N))
        out = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        if filt == bk.FILTER_NONE:
            ev = Evaluation(a, active, nbr, oidx, out)
        else:
            ev = Evaluation(a, active, nbr, oidx, out, filtered, infeasible, jammed=jam_out)
        return np.stack([x, v]), Block(xs, vs, ev, nearest=near)

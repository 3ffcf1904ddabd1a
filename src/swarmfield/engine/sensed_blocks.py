"""Blocks of steps of small swarms on the sensed loop, in one compiled call each
(:func:`~swarmfield.engine.batch_kernels.run_sensed_steps`): what :class:`~swarmfield.engine.sensed.SensingLoop`
hands the kernel (its law's, filter's and jam rule's codes and parameters) and what it makes of the
block's samples. The same numbers as the loop's own evaluations and steps, bit for bit.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from swarmfield.engine import batch_kernels as bk
from swarmfield.engine.loop import Block, Evaluation, StepInput
from swarmfield.laws.base import LawOutput
from swarmfield.laws.kernels import family_code, law_params
from swarmfield.laws.thesis import ThesisLaw
from swarmfield.runtime import kernel_array, threads_for
from swarmfield.safety.backup import ITERATIONS, TOLERANCE, BackupForm
from swarmfield.safety.filter import PairwiseForm
from swarmfield.safety.saturation import saturate_component, saturate_norm
from swarmfield.sensing.neighbourhood import BRUTE_FORCE_UP_TO

__all__ = ["SensedBlocks", "ALL_PAIRS_UP_TO"]

#: Up to this many agents a swarm behind the ``backup`` form runs in compiled blocks, which sense
#: every other agent so that the filter can guard all in reach (larger: step by step, the search
#: growing as needed).
ALL_PAIRS_UP_TO = 64


class SensedBlocks:
    """The block runs of :class:`~swarmfield.engine.sensed.SensingLoop` (a base it takes its
    fields and its compiled paths from: ``kernel``, ``filter_kernel``, ``order``, ``coverage``)."""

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
        if isinstance(law, ThesisLaw):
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
        prm = [g.margin, g.period, TOLERANCE, ITERATIONS, g.fallback == "drop", g.rate, g.share]
        prm += [getattr(form, "kind", None) == "exponential", g.fallback == "stop"]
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
                x, v, vt, order.c, order.b, order.max_acceleration, obst, slot, spacing, K, min(kl, K), min(ks, K),
                float(self.sensing_range) ** 2, law, prm, tp, self.saturate is saturate_component,
                filt, fprm, jam, jprm, timer, until, jammed, int(n0), float(dt), A, bw, step_last,
                xs, vs, a, active, nbr, near, oidx, desired, V, Vr, Vo, dVr, dVo, filtered, infeasible, jam_out,
            )  # fmt: skip
        if not thesis:  # V_i of Eq. 2.44 belongs to the thesis's law
            V = Vr = Vo = dVr = dVo = np.broadcast_to(order.no_potential, (S, B, N))
        out = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        if filt == bk.FILTER_NONE:
            ev = Evaluation(a, active, nbr, oidx, out)
        else:
            ev = Evaluation(a, active, nbr, oidx, out, filtered, infeasible, jammed=jam_out)
        return np.stack([x, v]), Block(xs, vs, ev, nearest=near)

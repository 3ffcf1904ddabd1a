"""The thesis's closed loop, compiled (numba): for small swarms and for large ones.

Same mathematics as the reference path (:class:`~swarmfield.engine.loop.ClosedLoop`
with :class:`~swarmfield.laws.thesis.ThesisLaw`): nearest neighbour (ties to the
lowest index), nearest obstacle, Eq. 2.46 with the exact chain rule, then
Eq. 2.40. :class:`FusedThesisLoop` finds neighbours by all pairs and runs
whole Runge-Kutta steps in one call; :class:`FusedCellLoop` takes them from
the exact cell list (:mod:`swarmfield.sensing.cells`) and evaluates the law in
parallel. Both share one per-agent law (:mod:`swarmfield.engine.fused_kernels`). Built-in potential
families only (a user-registered family runs on the reference path). They
agree with the reference to rounding (held to 1e-12 relative by
``tests/engine/test_fused.py``), not always bit for bit.

Select with ``controller.engine: fused``; ``auto`` (the default) picks it
whenever it applies.
"""

from __future__ import annotations

import numpy as np

from swarmfield.engine.fused_kernels import (
    closed_loop,
    rk_step,
    run_steps,
)
from swarmfield.engine.fused_stage import first_stage, law_given_neighbours, stage_and_combine
from swarmfield.engine.loop import Block, Evaluation, StepInput, closed_loop_rhs
from swarmfield.laws.base import LawOutput
from swarmfield.laws.kernels import family_code
from swarmfield.runtime import kernel_array
from swarmfield.sensing.cells import NeighbourTracker, build_index, cell_size

__all__ = ["family_code", "FusedThesisLoop", "FusedCellLoop"]


def _targets(v_target, B: int) -> np.ndarray:
    """v* as the kernels take it: (B, 1, 3), or (B, N, 3) with one per agent (per-group targets)."""
    v_target = np.asarray(v_target, dtype=np.float64)
    return np.ascontiguousarray(np.broadcast_to(v_target, (B, v_target.shape[-2], 3)))


class FusedThesisLoop:
    """Drop-in for :class:`~swarmfield.engine.loop.ClosedLoop` (thesis law, brute force).

    Parameters
    ----------
    law : ThesisLaw with built-in families (its ``chain_rule`` exact or printed).
    security_distance, obstacle_clearance, max_acceleration : (B, N)
    obstacles : (M, 3)
    saturation : ``norm`` (Eq. 2.40) or ``component``.
    """

    def __init__(
        self,
        law,
        security_distance,
        obstacle_clearance,
        max_acceleration,
        obstacles,
        sensing_range=np.inf,
        saturation: str = "norm",
    ):
        self.law = law
        self.codes = (family_code(law.repulsive), family_code(law.obstacle))
        if None in self.codes:
            raise ValueError("the fused engine needs built-in potential families")
        self.c = kernel_array(security_distance, np.float64)
        self.b = kernel_array(obstacle_clearance, np.float64)
        self.bound = kernel_array(max_acceleration, np.float64)
        self.obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self.R2 = float(sensing_range) ** 2
        # the readings of the text kept for study (docs/method.md): bit 1 the chain rule as printed
        # (R1), bit 2 component-wise saturation (R4)
        self.mode = (1 if law.chain_rule == "printed" else 0) | (2 if saturation == "component" else 0)
        # what every kernel takes after the per-agent arrays, fixed for the run: the obstacles, the
        # law's tuple (repulsive family, k_r, p, obstacle family, k_o, s, k), the squared sensing
        # range and the mode
        law_tuple = (self.codes[0], float(law.k_r), int(law.p), self.codes[1], float(law.k_o), int(law.s), float(law.k))
        self.scene = (self.obstacles, law_tuple, self.R2, self.mode)

    @property
    def per_agent(self):
        """(c, b, bound) (B, N): the kernels' per-agent parameters (in the state's order)."""
        return (self.c, self.b, self.bound)

    def evaluate(self, x, v, now: StepInput):
        """Same contract as :meth:`~swarmfield.engine.loop.ClosedLoop.evaluate`."""
        v_target = now.v_target
        x = np.ascontiguousarray(x)
        v = np.ascontiguousarray(v)
        B, N, _ = x.shape
        vt = _targets(v_target, B)
        a = np.empty((B, N, 3))
        desired = np.empty((B, N, 3))
        active = np.empty((B, N), dtype=np.bool_)
        nbr = np.empty((B, N), dtype=np.int64)
        oidx = np.empty((B, N), dtype=np.int64)
        V, Vr, Vo, dVr, dVo = (np.empty((B, N)) for _ in range(5))
        closed_loop((x, v), vt, self.per_agent, self.scene, (a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo))
        out = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        return Evaluation(a, active, nbr, oidx, out)

    def advance(self, method, y, dt, now: StepInput, applied):
        """One step of ``method`` (a Butcher table) from state ``y`` (2, B, N, 3).

        ``applied`` is the acceleration at (t, y), the first stage.
        """
        B = y.shape[1]
        vt = _targets(now.v_target, B)
        A = np.array(method.A, dtype=np.float64).reshape(method.stages, method.stages)
        bw = np.array(method.b, dtype=np.float64)
        state = (np.ascontiguousarray(y[0]), np.ascontiguousarray(y[1]))
        x, v = rk_step(state, vt, self.per_agent, self.scene, (A, bw, float(dt)), np.ascontiguousarray(applied))
        return np.stack([x, v])

    def evaluate_given(self, x, v, now: StepInput, nbr: np.ndarray):
        """The evaluation at ``x``, ``v`` (B, N, 3) whose nearest neighbours ``nbr`` (B, N) are known
        (one beyond the sensing range is dropped, in place); the law in parallel over agents."""
        x = np.ascontiguousarray(x)
        v = np.ascontiguousarray(v)
        B, N, _ = x.shape
        vt_all = _targets(now.v_target, B)
        a, desired = np.empty((B, N, 3)), np.empty((B, N, 3))
        active = np.empty((B, N), dtype=np.bool_)
        oidx = np.empty((B, N), dtype=np.int64)
        V, Vr, Vo, dVr, dVo = (np.empty((B, N)) for _ in range(5))
        for bb in range(B):
            one = slice(bb, bb + 1)
            outputs = (a[one], active[one], oidx[one], desired[one], V[one], Vr[one], Vo[one], dVr[one], dVo[one])
            per_agent = (self.c[one], self.b[one], self.bound[one])
            law_given_neighbours((x[one], v[one]), vt_all[one], nbr[one], per_agent, self.scene, outputs)
        out = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        return Evaluation(a, active, nbr, oidx, out)

    #: Its blocks close the loop at every stage (no held command).
    block_hold = None

    def run_steps(self, method, y, dt, now: StepInput, S: int, step_last: bool = True, n0: int = 0):
        """S samples and steps of every swarm in one compiled call (no Python per step).

        ``y`` (2, B, N, 3) is the state at the first sample (step ``n0``); what ``now`` holds (v*)
        holds over the whole block. Returns the state after the block's steps (after S - 1 steps
        without ``step_last``) and the samples (:class:`~swarmfield.engine.loop.Block`). The same
        numbers as S calls of :meth:`evaluate` and :meth:`advance`, bit for bit.
        """
        x = np.array(y[0], dtype=np.float64, order="C")
        v = np.array(y[1], dtype=np.float64, order="C")
        B, N, _ = x.shape
        vt = _targets(now.v_target, B)
        A = np.array(method.A, dtype=np.float64).reshape(method.stages, method.stages)
        bw = np.array(method.b, dtype=np.float64)
        xs, vs, a, desired = (np.empty((S, B, N, 3)) for _ in range(4))
        active = np.empty((S, B, N), dtype=np.bool_)
        nbr, oidx, near = (np.empty((S, B, N), dtype=np.int64) for _ in range(3))
        V, Vr, Vo, dVr, dVo = (np.empty((S, B, N)) for _ in range(5))
        samples = (xs, vs, a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo, near)
        run_steps((x, v), vt, self.per_agent, self.scene, (A, bw, float(dt)), step_last, samples)
        law = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        return np.stack([x, v]), Block(xs, vs, Evaluation(a, active, nbr, oidx, law), near)


class FusedCellLoop(FusedThesisLoop):
    """The thesis law, compiled and parallel over agents, with cell-list neighbours (for large N).

    Neighbours come from one :class:`~swarmfield.sensing.cells.NeighbourTracker` per
    swarm, exact at every evaluation (so at every Runge-Kutta stage); the
    law then runs in parallel over agents. Same contract as
    :class:`~swarmfield.engine.loop.ClosedLoop`.
    """

    run_steps = None  # blocks of steps are for all-pairs swarms; the cell list's trackers step one at a time

    def __init__(self, *args, reorder: bool = True, **kwargs):
        super().__init__(*args, **kwargs)
        # per-agent targets arrive in agent order: the state is then kept in agent order too
        self.reorder = reorder
        self.ids = np.arange(self.c.shape[1], dtype=np.int64)  # internal index -> original agent index
        self.trackers = [NeighbourTracker() for _ in range(self.c.shape[0])]

    # The simulator may keep the state permuted into cell order, so that an
    # agent's neighbour sits near it in memory (about 10 times fewer cache
    # misses at a million agents). Ties still go to the lowest *original* index.
    def preferred_order(self, x):
        """A permutation of the agents (internal indices, in cell order) for one swarm, else None."""
        if x.shape[0] != 1 or x.shape[1] < 2 or not self.reorder:
            return None
        xs = np.ascontiguousarray(x[0])
        return build_index(xs, cell_size(xs))[1]

    def permute(self, perm):
        """Reorder the per-agent parameters like the state: new internal k is old internal perm[k]."""
        self.c = np.ascontiguousarray(self.c[:, perm])
        self.b = np.ascontiguousarray(self.b[:, perm])
        self.bound = np.ascontiguousarray(self.bound[:, perm])
        self.ids = self.ids[perm]
        self.trackers = [NeighbourTracker(rank=self.ids) for _ in range(self.c.shape[0])]

    def evaluate(self, x, v, now: StepInput):
        """Same contract as :meth:`~swarmfield.engine.loop.ClosedLoop.evaluate`."""
        x = np.ascontiguousarray(x)
        B, N, _ = x.shape
        nbr = np.empty((B, N), dtype=np.int64)
        for bb in range(B):
            nbr[bb] = self.trackers[bb].nearest(x[bb])
        return self.evaluate_given(x, v, now, nbr)

    def advance(self, method, y, dt, now: StepInput, applied):
        """One step of ``method``, neighbours and law re-evaluated (exactly) at every stage.

        For tables whose A has only a subdiagonal (RK4, Euler) each stage is one compiled pass
        after its neighbours: the law, that stage's share of the step and the next stage's state
        (:func:`~swarmfield.engine.fused_stage.stage_and_combine`), in two stage-state buffers
        that take turns. Other tables take the generic path.
        """
        A = np.array(method.A, dtype=np.float64).reshape(method.stages, method.stages)
        if np.any(np.tril(A, -2) != 0):
            return method.step(closed_loop_rhs(self, now), now.t, y, dt, f0=np.stack([y[1], applied]))
        x0, v0 = np.ascontiguousarray(y[0]), np.ascontiguousarray(y[1])
        B = x0.shape[0]
        S = method.stages
        out = np.empty((2, *x0.shape))
        acc_x, acc_v = out[0], out[1]
        acc_x[:] = x0
        acc_v[:] = v0
        # Scratch reused across stages and steps (fresh memory costs page faults): two stage
        # states, written and read in turn (an agent's next state cannot overwrite the state its
        # neighbours still read). The kernel only reads the neighbours: the tracker's own array.
        if getattr(self, "_scratch_shape", None) != x0.shape:
            self._scratch = [(np.empty_like(x0), np.empty_like(v0)) for _ in range(2)]
            self._scratch_shape = x0.shape
        states = self._scratch
        vt = _targets(now.v_target, B)
        applied = np.ascontiguousarray(applied)
        nan = float("nan")
        for bb in range(B):
            one = slice(bb, bb + 1)
            acc = (acc_x[one], acc_v[one])
            x0b, v0b = x0[one], v0[one]
            wn = dt * A[1, 0] if S > 1 else nan
            first_stage(applied[one], (x0b, v0b, *acc, states[1][0][one], states[1][1][one]), (dt * method.b[0], wn))
            per_agent = (self.c[one], self.b[one], self.bound[one])
            for st in range(1, S):
                xs, vs = states[st % 2][0][one], states[st % 2][1][one]
                nx, nv = states[(st + 1) % 2][0][one], states[(st + 1) % 2][1][one]
                nbr = self.trackers[bb].nearest(xs[0])[None]
                wn = dt * A[st + 1, st] if st + 1 < S else nan
                step = (x0b, v0b, *acc, nx, nv)
                stage_and_combine((xs, vs), vt[one], nbr, per_agent, self.scene, step, (dt * method.b[st], wn))
        return out

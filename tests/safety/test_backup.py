"""The safety filter's ``backup`` form: braking trajectories, the bounds it relies on, invariance."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.motion import infeasible_count
from swarmfield.metrics.summary import summary
from swarmfield.safety.backup import backup_filter
from swarmfield.safety.braking import braking_gap, braking_trajectory, deviation_gain
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense

A_MAX, T = 10.0, 0.05


def _held_then_braking(x, v, u, a, T, taus):
    """Reference: u held for T (exact constant-acceleration motion), then the backup."""
    out = np.empty((len(taus), 3))
    x1, v1 = x + v * T + 0.5 * u * T * T, v + u * T
    after = braking_trajectory(x1, v1, a, T, np.maximum(taus - T, 0.0))
    for m, tau in enumerate(taus):
        out[m] = x + v * tau + 0.5 * u * tau * tau if tau <= T else after[m]
    return out


def test_braking_trajectory_is_the_backup_command_stepped_by_hand():
    v0 = np.array([3.0, -4.0, 1.0])  # 5.099 m/s: 10 full periods at 10 m/s^2, then a partial one
    x, v = np.zeros(3), v0.copy()
    taus = np.arange(0, 15) * T
    traj = braking_trajectory(np.zeros(3), v0, A_MAX, T, taus)
    for m in range(14):
        np.testing.assert_allclose(traj[m], x, atol=1e-12)
        s = np.linalg.norm(v)
        u = -A_MAX * v / s if s >= A_MAX * T else (-v / T if s > 0 else np.zeros(3))
        x, v = x + v * T + 0.5 * u * T * T, v + u * T
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    # it stops on the line of its velocity, a little beyond the continuous braking distance |v|^2/2a
    stop = traj[-1]
    np.testing.assert_allclose(np.cross(stop, v0), 0.0, atol=1e-12)
    s0 = np.linalg.norm(v0)
    assert s0**2 / (2 * A_MAX) < np.linalg.norm(stop) <= s0**2 / (2 * A_MAX) + A_MAX * T * T / 8 + 1e-12


def test_a_held_command_stays_within_the_deviation_bound():
    rng = np.random.default_rng(11)
    taus = np.linspace(0, 2.0, 4001)
    for _ in range(300):
        v = rng.normal(scale=rng.choice([0.05, 1.0, 6.0]), size=3)
        u = rng.normal(size=3)
        u *= A_MAX * rng.random() / np.linalg.norm(u)
        s = np.linalg.norm(v)
        ub = -A_MAX * v / s if s >= A_MAX * T else -v / T
        dev = _held_then_braking(np.zeros(3), v, u, A_MAX, T, taus) - braking_trajectory(np.zeros(3), v, A_MAX, T, taus)
        bound = deviation_gain(s, A_MAX, T) * np.linalg.norm(u - ub)
        assert np.linalg.norm(dev, axis=1).max() <= bound * (1 + 1e-9) + 1e-12


def test_braking_gap_is_a_lower_bound_within_its_tolerance():
    rng = np.random.default_rng(5)
    taus = np.linspace(0, 3.0, 30001)
    for _ in range(200):
        p = rng.normal(scale=3.0, size=3)
        vi, vj = rng.normal(scale=4.0, size=3), rng.normal(scale=4.0, size=3)
        ai, aj = A_MAX, rng.choice([A_MAX, 4.0])
        true = np.linalg.norm(
            braking_trajectory(p, vi, ai, T, taus) - braking_trajectory(np.zeros(3), vj, aj, T, taus), axis=1
        ).min()
        lb = braking_gap(p, vi, ai, vj, aj, T, tolerance=1e-3)
        assert true - 2.5e-3 <= lb <= true + 1e-9


def _adversarial_run(rng, N, dims, steps, k=16):
    """N agents under random nominal commands at the bound, behind the filter, integrated exactly."""
    side = np.sqrt(N) * 1.6 if dims == 2 else N ** (1 / 3) * 1.6
    x = np.zeros((1, N, 3))
    pts = []
    while len(pts) < N:  # a random start, no two closer than 1.3 m
        cand = rng.uniform(0, side, size=3) * np.array([1, 1, dims == 3])
        if all(np.linalg.norm(cand - q) >= 1.3 for q in pts):
            pts.append(cand)
    x[0] = pts
    v = np.zeros((1, N, 3))
    c = np.ones((1, N))
    amax = np.full((1, N), A_MAX)
    worst = np.inf
    for _ in range(steps):
        nb = sense(x, v, np.zeros((1, 1, 3)), k, np.inf, c, np.zeros((1, N)), amax, np.zeros((0, 3)))
        # every agent pushes toward the crowd's centre at the bound, plus noise: a law made to collide
        centre = x.mean(axis=1, keepdims=True)
        nom = (centre - x) + rng.normal(scale=0.5, size=x.shape)
        nom[..., 2] *= dims == 3
        nom *= A_MAX / np.maximum(np.linalg.norm(nom, axis=-1, keepdims=True), 1e-12)
        u, status = backup_filter(nom, nb, T)
        assert (status != 2).all()
        assert np.all(np.linalg.norm(u, axis=-1) <= A_MAX * (1 + 1e-12))
        for s in np.linspace(0, T, 6)[1:]:  # the distances inside the period too
            xs = x[0] + v[0] * s + 0.5 * u[0] * s * s
            d = np.linalg.norm(xs[:, None] - xs[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            worst = min(worst, d.min())
        x, v = x + v * T + 0.5 * u * T * T, v + u * T
    return worst


@pytest.mark.parametrize("dims", [2, 3])
def test_no_pair_ever_closes_below_c_under_a_law_made_to_collide(dims):
    worst = _adversarial_run(np.random.default_rng(dims), N=40, dims=dims, steps=120)
    assert worst >= 1.0


def test_agents_at_rest_on_the_boundary_can_still_move_apart():
    # two agents at rest c + 3 mm apart: braking keeps them there for ever; the filter must let them
    # part (it never blocks a move that opens the gap, though near the boundary its error margins
    # let it through only in part at first)
    x = np.array([[[0.0, 0.0, 0.0], [1.003, 0.0, 0.0]]])
    v = np.zeros((1, 2, 3))
    apart = np.array([[[-A_MAX, 0, 0], [A_MAX, 0, 0]]])

    def filt(nom):
        nb = sense(
            x,
            v,
            np.zeros((1, 1, 3)),
            1,
            np.inf,
            np.ones((1, 2)),
            np.zeros((1, 2)),
            np.full((1, 2), A_MAX),
            np.zeros((0, 3)),
        )
        return backup_filter(nom, nb, T)

    u, status = filt(-apart)  # pushing together: held back
    assert (status == 1).all() and np.all(np.abs(u[..., 0]) < 0.1 * A_MAX)
    first, _ = filt(apart)
    assert np.all(first[..., 0] * apart[..., 0] > 0)  # some of the opening move at once
    for _ in range(10):
        u, status = filt(apart)
        x, v = x + v * T + 0.5 * u * T * T, v + u * T
    np.testing.assert_array_equal(u, apart)  # and all of it within 0.5 s
    assert (status == 0).all()


@pytest.mark.heavy
def test_the_crossing_lattices_at_small_scale_have_no_violation():
    # lattices_90 with 20 x 20 agents per lattice: without the filter 2,000+ violating pairs (measured)
    n, half = 20, 38
    cen = 2 * half + 6
    over = [
        f"swarm.formation.groups.0.lattice.shape=[{n},{n}]",
        f"swarm.formation.groups.1.lattice.shape=[{n},{n}]",
        f"swarm.formation.groups.0.lattice.center=[{-cen},0,0]",
        f"swarm.formation.groups.1.lattice.center=[0,{-cen},0]",
        "duration=30",
        "controller.safety=cbf",
    ]
    s = summary(simulate(load_scenario("lattices_90", over)))
    assert not s.security_violation and s.min_distance >= 1.0
    assert sum(s.infeasible_count) == 0


def test_an_unsafe_start_is_reported_infeasible():
    # Case I at 5 m: braking alone from 10 m/s takes 5 m; the ring cannot stop 1 m apart
    res = simulate(load_scenario("case1", ["controller.safety=cbf", "swarm.formation.ring.radius=5.0", "duration=1.5"]))
    assert infeasible_count(res).sum() > 0
    assert summary(res).security_violation


@pytest.mark.parametrize("N, K", [(40, 8), (700, 16)])
def test_the_filter_from_indices_is_the_filter_from_the_neighbourhoods_arrays(N, K):
    """The in-place form (no (B, N, K, 3) arrays) gives the gathered form's numbers, bit for bit."""
    from swarmfield.safety.backup import backup_filter
    from swarmfield.safety.backup_indexed import backup_filter_indexed
    from swarmfield.sensing.neighbourhood import sense

    rng = np.random.default_rng(N)
    B = 2
    x = rng.uniform(0.0, (N * 40.0) ** (1 / 3), (B, N, 3))
    v = rng.normal(0.0, 3.0, (B, N, 3))
    desired = rng.normal(0.0, 5.0, (B, N, 3))
    c = rng.uniform(0.8, 1.2, (B, N))
    a = rng.uniform(5.0, 10.0, (B, N))
    b = np.ones((B, N))
    obstacles = np.array([[5.0, 5.0, 5.0], [1.0, 2.0, 3.0]])
    nb = sense(x, v, np.zeros((B, 1, 3)), K, 12.0, c, b, a, obstacles)
    for fallback in ("stop", "drop", "least"):
        u1, s1 = backup_filter(desired, nb, 0.01, 0.1, fallback=fallback)
        u2, s2 = backup_filter_indexed(desired, x, v, nb.index, c, a, b, obstacles, 0.01, 0.1, fallback=fallback)
        np.testing.assert_array_equal(u1, u2)
        np.testing.assert_array_equal(s1, s2)
        assert 0 < np.count_nonzero(s1) < s1.size  # some commands changed, not all
    # both ways through the in-place form: agents that every cheap bound clears (no arrays made),
    # and agents that go on to sample their pairs
    cleared = _cleared(desired, x, v, nb.index, c, a, b, obstacles, 0.01, 0.1)
    assert 0 < cleared.sum() < cleared.size


def _cleared(desired, x, v, index, c, a, b, obstacles, period, margin):
    from numba import njit

    from swarmfield.safety.backup import TOLERANCE
    from swarmfield.safety.backup_indexed import passes_cheap_bounds
    from swarmfield.sensing.neighbourhood import obstacle_offsets

    @njit
    def each(u, x, v, a, index, c, margin, p_o, b, vert, T, tol, N):
        k0 = index.shape[1]  # every slot guarded
        state, sensed, obstacles, search = (
            (u, np.zeros(3), x, v, a, c),
            (index, k0, margin, N),
            (p_o, b, vert),
            (T, tol),
        )
        return np.array([passes_cheap_bounds(m, state, sensed, obstacles, search) for m in range(len(x))])

    B, N, K = index.shape
    M = len(obstacles)
    return each(
        desired.reshape(-1, 3), x.reshape(-1, 3), v.reshape(-1, 3), a.reshape(-1), index.reshape(-1, K),
        c.reshape(-1), margin, obstacle_offsets(x, obstacles).reshape(-1, M, 3), (b[..., None] + margin).reshape(-1, M),
        np.zeros(M, dtype=np.bool_), period, TOLERANCE, N,
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["braking", "exponential"])
def test_the_pairwise_forms_from_indices_are_the_numpy_forms(kind):
    """The braking and exponential rows made in place and solved in one compiled call: the numpy
    form's commands to 1e-12 (the dot products summed in another order), the same flags."""
    from swarmfield.safety.filter import CBFFilter, PairwiseForm

    rng = np.random.default_rng(7)
    B, N = 2, 600
    x = rng.uniform(0.0, (N * 20.0) ** (1 / 3), (B, N, 3))
    v = rng.normal(0.0, 3.0, (B, N, 3))
    desired = rng.normal(0.0, 5.0, (B, N, 3))
    c = rng.uniform(0.8, 1.2, (B, N))
    a = rng.uniform(5.0, 10.0, (B, N))
    b = np.ones((B, N))
    obstacles = np.array([[5.0, 5.0, 5.0], [1.0, 2.0, 3.0]])
    nb = sense(x, v, np.zeros((B, 1, 3)), 16, 12.0, c, b, a, obstacles)
    form = PairwiseForm(kind)
    for fallback in ("stop", "drop", "least"):
        gains = CBFFilter(form=kind, rate=2.0, share=0.5, margin=0.1, fallback=fallback, period=0.01)
        u1, f1, i1 = form(desired, nb, gains)
        u2, f2, i2 = form.indexed(desired, x, v, nb.index, c, a, b, obstacles, gains)
        np.testing.assert_allclose(u2, u1, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(f1, f2)
        np.testing.assert_array_equal(i1, i2)
        assert 0 < i1.sum() < f1.sum() < f1.size  # some solved, some infeasible, some left alone


@pytest.mark.parametrize(
    "law, form",
    [("thesis", "backup"), ("olfati_saber", "backup"), ("formation", "backup"), ("thesis", "braking"),
     ("reynolds", "exponential")],
)  # fmt: skip
def test_a_filtered_run_on_the_compiled_path_is_the_reference_run(law, form):
    from swarmfield.engine.build import make_loop

    sets = ["controller.safety=cbf", f"controller.law={law}", f"controller.cbf.form={form}", "duration=1.5",
            "swarm.formation.ring.count=12", "swarm.formation.ring.radius=6", "obstacles=[{position: [-4, -1, 0]}]"]  # fmt: skip
    if law == "formation":
        sets.append("targets.0.formation={spacing: 2.0}")
    scn = load_scenario("case1", sets)
    ones = np.ones((1, 12))
    loop = make_loop(scn, security_distance=ones, obstacle_clearance=ones, max_acceleration=10 * ones,
                     obstacles=np.zeros((1, 3)), sensing_range=np.inf)  # fmt: skip
    assert loop.filter_kernel is not None  # the in-place path is the one that runs
    fast = simulate(scn)
    ref = simulate(load_scenario("case1", [*sets, "controller.engine=reference"]))
    assert fast.filtered.any()
    # backup: the same numbers bit for bit; the pairwise forms sum their dot products in another order
    tol = 1e-12 if form == "backup" else 1e-9
    for field in ("positions", "velocities", "acceleration"):
        np.testing.assert_allclose(getattr(fast, field), getattr(ref, field), rtol=0, atol=tol, err_msg=field)
    np.testing.assert_array_equal(fast.filtered, ref.filtered)
    np.testing.assert_array_equal(fast.neighbour, ref.neighbour)


def test_least_opens_the_ring_that_braking_drives_into_one_point():
    # Case I at 5 m: every agent brakes radially from 10 m/s over exactly 5 m, so the symmetric ring
    # braking meets at the centre; the least-violating blend turns each off that line
    over = ["controller.safety=cbf", "swarm.formation.ring.radius=5.0", "duration=1.5"]
    stop = summary(simulate(load_scenario("case1", [*over, "controller.cbf.fallback=stop"])))
    least = summary(simulate(load_scenario("case1", over)))  # the default
    assert stop.min_distance < 1e-6
    assert least.min_distance > 0.2 and len(least.violating_pairs) < len(stop.violating_pairs)


def test_least_moves_agents_at_rest_inside_each_other_apart():
    # at rest 0.5 m apart (c = 1): braking is no motion, for good; the nominal command opens the gap
    x = np.array([[[0.0, 0, 0], [0.5, 0, 0]]])
    v = np.zeros((1, 2, 3))
    nb = sense(x, v, np.zeros((1, 1, 3)), 1, np.inf, np.ones((1, 2)), np.ones((1, 2)), np.full((1, 2), A_MAX),
               np.zeros((0, 3)))  # fmt: skip
    desired = np.array([[[-A_MAX, 0, 0], [A_MAX, 0, 0]]])
    u, status = backup_filter(desired, nb, T, fallback="stop")
    np.testing.assert_array_equal(status, [[2, 2]])
    np.testing.assert_array_equal(u, 0.0)
    u, status = backup_filter(desired, nb, T, fallback="least")
    np.testing.assert_array_equal(status, [[2, 2]])
    np.testing.assert_array_equal(u, desired)
    # a nominal command that closes the gap is not taken: the way out, away from the neighbour, is
    u, _ = backup_filter(-desired, nb, T, fallback="least")
    np.testing.assert_array_equal(u, desired)


def test_least_keeps_every_pair_that_was_not_lost():
    """Random crowds with some pairs started inside c, pushed together at the bound: each step, no pair
    whose braking gap cleared c (by the tolerances) is inside c after it; the lost ones are left to the blend."""
    rng = np.random.default_rng(11)
    N, steps, c = 24, 40, 1.0
    for trial in range(3):
        x = rng.uniform(0, 8.0, size=(1, N, 3)) * np.array([1, 1, 0])
        x[0, 1] = x[0, 0] + [0.4, 0, 0]  # a pair already inside c
        v = rng.normal(scale=2.0, size=(1, N, 3)) * np.array([1, 1, 0])
        amax = np.full((1, N), A_MAX)
        lost_seen = 0
        for _ in range(steps):
            nb = sense(x, v, np.zeros((1, 1, 3)), N - 1, np.inf, np.full((1, N), c), np.zeros((1, N)), amax,
                       np.zeros((0, 3)))  # fmt: skip
            centre = x.mean(axis=1, keepdims=True)
            nom = (centre - x) + rng.normal(scale=0.5, size=x.shape)
            nom[..., 2] = 0.0
            nom *= A_MAX / np.maximum(np.linalg.norm(nom, axis=-1, keepdims=True), 1e-12)
            u, status = backup_filter(nom, nb, T, fallback="least")
            lost_seen += int((status == 2).sum())
            gap = lambda xs, vs, i, j: braking_gap(xs[0, i] - xs[0, j], vs[0, i], A_MAX, vs[0, j], A_MAX, T, 1e-4)  # noqa: E731
            before = {(i, j): gap(x, v, i, j) for i in range(N) for j in range(i + 1, N)}
            x, v = x + v * T + 0.5 * u * T * T, v + u * T
            for (i, j), g in before.items():
                if g >= c + 5e-3:
                    assert gap(x, v, i, j) >= c - 1e-3, (trial, i, j, g)
        assert lost_seen > 0  # the fallback was exercised

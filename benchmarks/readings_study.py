"""Table 2.1 under each reading of the thesis's text (docs/method.md, "The readings study").

    python benchmarks/readings_study.py           ->  the Markdown of that section, every number rerun
    python benchmarks/readings_study.py --quick   ->  a coarser radius grid (0.5 m), for a look

Case I (the built-in ``case1``) with each potential, one reading changed at a time from the
project's own (exact chain rule, Eq. 2.40, RK4 at 1 ms, Eq. 2.42 as printed, a violation when a pair
is closer than c): t_c at r = 8 m, the least distance there, and r_min on a grid of radii. Then the
readings of the convergence criterion and of the collision accounting, which change how a run is
scored, not the run. Last, the geometry behind r_min under Eq. 2.40: each agent keeps to one ray in
the frame that moves at v*, and while saturated it brakes at u_max/m; the least distance of that
braking, against the start radius. Nothing here is tuned: the thesis's numbers are printed beside ours.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from swarmfield import simulate
from swarmfield.metrics.distances import min_distance, security_violation
from swarmfield.metrics.motion import convergence_time
from swarmfield.reproduction.chapter2 import POTENTIAL_NAMES, THESIS_TABLE_2_1, THESIS_TEXT_2_5, case1_scenario
from swarmfield.studies.rmin import parse_radii, r_min_from_curve, rmin

#: One reading changed at a time from ours (dotted path -> value, as ``--set`` takes them).
RUN_READINGS = [
    ("ours: exact chain rule, Eq. 2.40, RK4 1 ms", {}),
    ("chain rule as printed (Eq. 2.26)", {"controller.chain_rule": "printed"}),
    ("component-wise saturation (after Eq. 2.39)", {"controller.saturation": "component"}),
    (
        "printed chain rule and component-wise saturation",
        {"controller.chain_rule": "printed", "controller.saturation": "component"},
    ),
    ("RK4 at 10 ms", {"dt": 0.01}),
    ("explicit Euler at 1 ms", {"integrator": "euler"}),
    ("explicit Euler at 10 ms", {"integrator": "euler", "dt": 0.01}),
    ("controller sampled every 10 ms (zero-order hold), RK4 1 ms", {"controller.sample_period": 0.01}),
]

#: Fig. 2.2's printed start (m), agents 1..5.
FIG_2_2 = np.array([[2.4721, 7.6085], [-6.4721, 4.7023], [-6.4721, -4.7023], [2.4721, -7.6085], [8.0, 0.0]])


def fmt(x, digits: int = 3) -> str:
    return "none" if x is None else f"{x:.{digits}f}"


def squared_error(res) -> np.ndarray:
    """max_i |v_i - v*|^2 at each sample (one target in Case I)."""
    e = res.velocities - np.asarray(res.targets, dtype=float).reshape(-1, 3)[-1]
    return np.einsum("snk,snk->sn", e, e).max(axis=1)


def last_entry(t: np.ndarray, ok: np.ndarray):
    """The least sample time from which ``ok`` holds at every later sample (Eq. 2.42), or None."""
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if not len(bad) else t[bad[-1] + 1])


def first_entry(t: np.ndarray, ok: np.ndarray):
    """The first sample time at which ``ok`` holds (the swarm may leave the tolerance again)."""
    hit = np.flatnonzero(ok)
    return float(t[hit[0]]) if len(hit) else None


def section_runs(radii, c: float) -> dict:
    print("## Readings of the run: t_c, the least distance at r = 8 m and r_min\n")
    print(f"r_min on the grid {radii[0]:g}..{radii[-1]:g} m (step {radii[1] - radii[0]:g} m), a violation when a pair")
    print(f"is closer than c = {c:g} m at a sample; t_c by Eq. 2.42 (eps = 0.05 m^2/s^2, every later sample).\n")
    print("| reading | potential | t_c (s) | least distance at 8 m (m) | violation at 8 m | r_min (m) | wall (s) |")
    print("|---|---|---|---|---|---|---|")
    ours = {}
    for label, over in RUN_READINGS:
        for pot in POTENTIAL_NAMES:
            t0 = time.perf_counter()
            res = simulate(case1_scenario(pot, over))
            cur = rmin(case1_scenario(pot, over), radii)
            if not over:
                ours[pot] = (res, cur)
            md = min_distance(res)
            print(
                f"| {label} | {pot} | {fmt(convergence_time(res))} | {fmt(md.distance, 4)} "
                f"| {'yes' if security_violation(res).violated else 'no'} | {fmt(cur.r_min, 1)} "
                f"| {time.perf_counter() - t0:.1f} |",
                flush=True,
            )
    print("\nThe thesis: Table 2.1 t_c = " + " / ".join(f"{THESIS_TABLE_2_1[p]['t_c']}" for p in POTENTIAL_NAMES))
    print("s and r_min = " + " / ".join(f"{THESIS_TABLE_2_1[p]['r_min']}" for p in POTENTIAL_NAMES) + " m; the text of")
    print(
        "Sec. 2.5 t_c = "
        + " / ".join(f"{THESIS_TEXT_2_5[p]}" for p in POTENTIAL_NAMES)
        + " s (gradient / gaussian / sinusoidal).\n"
    )
    return ours


def section_criterion(ours: dict, eps: float) -> None:
    print("## Readings of the convergence criterion (the same runs, scored three ways)\n")
    print(
        "| potential | Eq. 2.42: max_i e_i.e_i <= eps from t_c on (ours) | the same, first entry | |e_i| <= eps "
        "(eps on the norm) from t_c on | Table 2.1 | Sec. 2.5 text |"
    )
    print("|---|---|---|---|---|---|")
    for pot in POTENTIAL_NAMES:
        res = ours[pot][0]
        e2, t = squared_error(res), res.t
        mine = last_entry(t, e2 <= eps)
        assert mine == convergence_time(res), (mine, convergence_time(res))  # the metric is Eq. 2.42
        print(
            f"| {pot} | {fmt(mine)} | {fmt(first_entry(t, e2 <= eps))} | {fmt(last_entry(t, e2 <= eps**2))} "
            f"| {THESIS_TABLE_2_1[pot]['t_c']} | {THESIS_TEXT_2_5[pot]} |"
        )
    print()


def section_collision(ours: dict, c: float) -> None:
    print("## Readings of the collision accounting (the same r_min grids, scored four ways)\n")
    print(
        "| potential | d < c, every larger radius safe (ours) | d <= c | d < c, the smallest safe radius alone "
        "| d < c/2 | Table 2.1 |"
    )
    print("|---|---|---|---|---|---|")
    for pot in POTENTIAL_NAMES:
        cur = ours[pot][1]
        r, d = cur.radii, cur.min_distance
        assert r_min_from_curve(r, d < c) == cur.r_min
        safe = r[~(d < c)]
        print(
            f"| {pot} | {fmt(cur.r_min, 1)} | {fmt(r_min_from_curve(r, d <= c), 1)} "
            f"| {fmt(float(safe.min()) if len(safe) else None, 1)} | {fmt(r_min_from_curve(r, d < c / 2), 1)} "
            f"| {THESIS_TABLE_2_1[pot]['r_min']} |"
        )
    print()


def section_start() -> None:
    scn = case1_scenario("sinusoidal")
    res = simulate(case1_scenario("sinusoidal", {"duration": 0.001}))
    x0 = res.positions[0, :, :2]
    print("## The start\n")
    print("The text fixes it (x_i = r cos(i 2pi/N), y_i = r sin(i 2pi/N), i = 1..N, all at 10 m/s toward the centre);")
    print(
        f"ours is {scn.n_agents} agents whose largest distance from Fig. 2.2's printed coordinates is "
        f"{np.abs(x0 - FIG_2_2).max():.1e} m (they are printed to 1e-4 m). No other reading of the start was run.\n"
    )


def braking_distance(r: float, taus=None, umax: float = 10.0, speed: float = 10.0, vstar=(-5.0, -1.0)):
    """The least pairwise distance of Case I's pentagon of radius ``r`` when every agent keeps to its
    ray in the frame moving at v* and brakes at ``umax`` (after coasting ``taus[i]`` s, 0 by default)."""
    n = 5
    i = np.arange(1, n + 1)
    x = r * np.c_[np.cos(2 * np.pi * i / n), np.sin(2 * np.pi * i / n)]
    d = -speed * x / np.linalg.norm(x, axis=1, keepdims=True) - np.asarray(vstar)
    L = np.linalg.norm(d, axis=1)
    t = np.linspace(0.0, 3.0, 1501)[:, None]
    tau = np.zeros(n) if taus is None else np.asarray(taus, dtype=float)
    brake = np.minimum(np.maximum(t - tau, 0.0), L / umax)
    a = L * np.minimum(t, tau) + L * brake - 0.5 * umax * brake**2  # advance along each ray (S, n)
    p = x[None] + (d / L[:, None])[None] * a[..., None]
    dist = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return float(dist.min())


def section_geometry(radii) -> None:
    print("## Why r_min stays near 8 m under Eq. 2.40\n")
    # 1. each agent keeps to its ray in the frame moving at v*
    print(
        "| run at r = 8 m | largest distance of an agent from its ray x_i(0) + s (v_i(0) - v*) in the frame moving at v* (m) "
        "| agents 2 and 3 (the closest pair) saturated from t = 0 until (s) |"
    )
    print("|---|---|---|")
    paths = {}
    for label, over in (("Eq. 2.40", {}), ("component-wise", {"controller.saturation": "component"})):
        for pot in POTENTIAL_NAMES:
            res = simulate(case1_scenario(pot, over))
            vstar = np.asarray(res.targets, dtype=float).reshape(-1, 3)[-1]
            y = res.positions - vstar[None, None] * res.t[:, None, None]
            d = res.velocities[0] - vstar
            u = d / np.linalg.norm(d, axis=1, keepdims=True)
            rel = y - y[0][None]
            off = rel - np.einsum("snk,nk->sn", rel, u)[..., None] * u[None]
            sat = res.saturated[:-1]
            until = [float(res.t[np.argmin(sat[:, i])]) if not sat[:, i].all() else float(res.t[-1]) for i in (1, 2)]
            paths[(label, pot)] = res
            print(f"| {pot}, {label} | {np.linalg.norm(off, axis=-1).max():.1e} | {until[0]:.3f} / {until[1]:.3f} |")
    same = max(
        float(np.abs(paths[("Eq. 2.40", p)].positions[:200] - paths[("Eq. 2.40", "gradient")].positions[:200]).max())
        for p in POTENTIAL_NAMES
    )
    print(
        f"\nOver the first 0.2 s (every agent saturated) the three potentials' paths differ by at most {same:.1e} m.\n"
    )
    # 2. braking at u_max/m along the rays, against r
    full = {r: braking_distance(r) for r in radii}
    cross = [r for r in radii if full[r] >= 1.0]
    print("Every agent braking at u_max/m = 10 m/s^2 along its ray from t = 0 (what each law commands while")
    print("saturated), and, for comparison, the best of a family where each agent first holds its speed for")
    print("0, 0.2 or 0.4 s (3^5 combinations; no law of Eq. 2.16 does that from this start, where it is saturated):\n")
    print("| r (m) | least distance, all braking from t = 0 (m) | best least distance, some holding first (m) |")
    print("|---|---|---|")
    for r in [r for r in radii if 7.3 <= r <= 8.5]:
        best = max(braking_distance(r, taus) for taus in itertools.product((0.0, 0.2, 0.4), repeat=5))
        print(f"| {r:.1f} | {full[r]:.4f} | {best:.4f} |")
    print(f"\nAll braking from t = 0 stays outside c = 1 m from r = {min(cross):.1f} m on this grid." if cross else "")
    # where the rays of agents 2 and 3 cross, against how far braking at u_max/m takes each
    x0 = 8.0 * np.c_[np.cos(2 * np.pi * np.arange(1, 6) / 5), np.sin(2 * np.pi * np.arange(1, 6) / 5)]
    d = -10.0 * x0 / 8.0 - np.array([-5.0, -1.0])
    s_cross = np.linalg.solve(np.c_[d[1], -d[2]], x0[2] - x0[1])  # x0[1] + s d[1] = x0[2] + u d[2]
    along = s_cross * np.linalg.norm(d[1:3], axis=1)
    stop = np.linalg.norm(d[1:3], axis=1) ** 2 / 20.0
    print(f"At r = 8 m the rays of agents 2 and 3 cross {along[0]:.2f} and {along[1]:.2f} m along them; braking at")
    print(f"u_max/m from t = 0 stops them {stop[0]:.2f} and {stop[1]:.2f} m along, short of the crossing.")
    # 3. the simulator with the hardest braking a law of the family gives: Q-guidance at a huge gain
    hard = rmin(case1_scenario("none", {"controller.k": 1000.0}), radii)
    print(
        f"(the simulator, Q-guidance with k = 1000 s^-1 so that it is saturated until v*: r_min = {fmt(hard.r_min, 1)} m).\n"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 0.5 m grid of radii instead of 0.1 m")
    args = ap.parse_args()
    radii = parse_radii("6:10:0.5" if args.quick else "6:10:0.1")
    t0 = time.perf_counter()
    ours = section_runs(radii, 1.0)
    section_criterion(ours, 0.05)
    section_collision(ours, 1.0)
    section_start()
    section_geometry(radii)
    print(f"Wall time {time.perf_counter() - t0:.0f} s.")


if __name__ == "__main__":
    main()

"""The closed loop along simulated trajectories: Eq. 2.15, the chain rule, Q-guidance, t_c."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.distances import min_distance
from swarmfield.metrics.lyapunov import lyapunov_nonincreasing
from swarmfield.metrics.motion import convergence_time
from swarmfield.scenario.load import load_scenario


def _steady_mask(res, need_unsaturated: bool):
    """Samples n with the same neighbour (and target) at n-1, n, n+1."""
    nb = res.neighbour
    same = (nb[:-2] == nb[1:-1]) & (nb[1:-1] == nb[2:])
    same &= (res.target_index[:-2] == res.target_index[2:])[:, None]
    if need_unsaturated:
        sat = res.saturated
        same &= ~sat[:-2] & ~sat[1:-1] & ~sat[2:]
    return same


@pytest.mark.parametrize("potential", ["gaussian", "sinusoidal", "gradient"])
def test_dVr_dt_is_the_derivative_of_V_r_along_the_trajectory(case1_runs, potential):
    """Central differences of the recorded V_r equal the law's dV_r/dt, to O(dt^2).

    Tolerance: 1e-4 of the run's largest |dV_r/dt| (the O(dt^2) truncation
    of the central difference at dt = 1 ms is about 1e-6 of it here).
    """
    res = case1_runs[potential]
    fd = (res.V_r[2:] - res.V_r[:-2]) / (2 * res.dt)
    mask = _steady_mask(res, need_unsaturated=False)
    mask &= np.isfinite(res.dV_r[1:-1]) & (np.abs(res.V_r[1:-1]) < 1e6)
    scale = np.max(np.abs(res.dV_r[1:-1][mask]))
    assert scale > 0.1  # the test is not vacuous: the potential does act
    err = np.abs(fd - res.dV_r[1:-1])[mask]
    assert err.max() <= 1e-4 * scale


@pytest.mark.parametrize("potential", ["gaussian", "sinusoidal", "gradient"])
def test_lyapunov_rate_is_minus_k_error_squared_when_unsaturated(case1_runs, potential):
    """Eq. 2.15: dV_i/dt = -k |v_i - v*|^2 wherever the bound is inactive, between switches.

    Tolerance: 1e-4 of the largest k |e|^2 over the compared samples.
    Compared where V_r < 1e6: beyond that (the gradient potential holding an
    agent on the sphere) V_i = V_a (1 + V_r) multiplies the rounding of a
    tiny V_a by a huge factor, and a finite difference of it is noise.
    """
    res = case1_runs[potential]
    e = res.velocities - res.target_velocity[:, None, :]
    rate = -res.k * np.einsum("snk,snk->sn", e, e)
    fd = (res.V[2:] - res.V[:-2]) / (2 * res.dt)
    mask = _steady_mask(res, need_unsaturated=True)
    mask &= np.max(np.stack([res.V_r[:-2], res.V_r[1:-1], res.V_r[2:]]), axis=0) < 1e6
    assert mask.sum() > 1000
    scale = np.max(np.abs(rate[1:-1][mask]))
    err = np.abs(fd - rate[1:-1])[mask]
    assert err.max() <= 1e-4 * scale
    assert lyapunov_nonincreasing(res)


def test_q_guidance_decays_as_exp_minus_k_t():
    """No repulsion, no bound: v_i - v* = e_0 exp(-k t) (Eq. 2.17). Tolerance 1e-9 relative (RK4, dt = 1 ms)."""
    scn = load_scenario("case1", ["controller.repulsive=null", "swarm.max_acceleration=null", "duration=2.0"])
    res = simulate(scn)
    e = res.velocities - res.targets[0]
    expected = e[0][None] * np.exp(-scn.controller.k * res.t)[:, None, None]
    np.testing.assert_allclose(e, expected, rtol=1e-9, atol=1e-12)
    assert not res.saturated.any()


def test_bounded_q_guidance_tc_matches_closed_form():
    """With the bound and no repulsion: |e| falls at u_max until k|e| = u_max, then as exp(-k t).

    t_c = max_i [(|e_i(0)| - u_max/k)/u_max + ln((u_max/k)/sqrt(eps))/k], within 2 dt.
    """
    scn = load_scenario("case1", ["controller.repulsive=null"])
    res = simulate(scn)
    k, umax, eps = scn.controller.k, 10.0, scn.convergence_tolerance
    e0 = np.linalg.norm(res.velocities[0] - res.targets[0], axis=1)
    assert np.all(e0 > umax / k)
    t_closed = np.max((e0 - umax / k) / umax + np.log((umax / k) / np.sqrt(eps)) / k)
    assert abs(convergence_time(res) - t_closed) <= 2 * scn.dt


@pytest.mark.parametrize("potential", ["gradient", "gaussian", "sinusoidal"])
def test_halving_dt_changes_little(case1_runs, potential):
    """Halving dt moves Case I's t_c by at most 2 dt and its minimum distance by at most 1e-3 m."""
    coarse = case1_runs[potential]
    fine = simulate(load_scenario("case1", [f"controller.repulsive.type={potential}", "dt=0.0005"]))
    assert abs(convergence_time(fine) - convergence_time(coarse)) <= 2 * coarse.dt
    assert abs(min_distance(fine).distance - min_distance(coarse).distance) <= 1e-3


def test_euler_converges_to_rk4_at_first_order():
    """Explicit Euler's error in the final state halves with dt (order 1); RK4 is the reference."""
    ref = simulate(load_scenario("obstacles", ["dt=0.0005", "duration=1.0"]))
    errs = []
    for dt in (0.002, 0.001):
        eu = simulate(load_scenario("obstacles", [f"dt={dt}", "duration=1.0", "integrator=euler"]))
        errs.append(np.abs(eu.positions[-1] - ref.positions[-1]).max())
    assert 1.6 < errs[0] / errs[1] < 2.4


def test_sampled_controller_holds_the_command():
    """controller.sample_period = 5 dt: the applied acceleration changes only every 5 steps."""
    res = simulate(load_scenario("case1", ["controller.sample_period=0.005", "duration=0.5"]))
    a = res.acceleration
    changes = np.flatnonzero(np.any(a[1:] != a[:-1], axis=(1, 2))) + 1
    assert len(changes) > 10
    assert np.all(changes % 5 == 0)


def test_a_chained_table_folds_each_stage_in_at_once_with_the_general_steps_numbers_bit_for_bit():
    """RK4 and Euler keep one stage at a time (memory); the numbers are the general path's."""
    from swarmfield.dynamics.integrators import EULER, RK4, ExplicitRungeKutta

    heun3 = ExplicitRungeKutta(
        "heun3", ((0, 0, 0), (1 / 3, 0, 0), (0, 2 / 3, 0)), (1 / 4, 0, 3 / 4), (0, 1 / 3, 2 / 3), 3
    )
    kutta3 = ExplicitRungeKutta(  # its third stage reads the first: not chained
        "kutta3", ((0, 0, 0), (0.5, 0, 0), (-1.0, 2.0, 0)), (1 / 6, 2 / 3, 1 / 6), (0, 0.5, 1), 3
    )
    assert RK4.chained and EULER.chained and heun3.chained and not kutta3.chained
    rng = np.random.default_rng(0)
    y = rng.normal(size=(2, 3, 50, 3))
    w = rng.normal(size=(2, 3, 50, 3))

    def rhs(t, s):
        return np.sin(s * w + t) * np.cos(s)  # rounding on every element, so any reordering shows

    for method in (RK4, EULER, heun3):
        for f0 in (None, rhs(0.1, y)):
            got = method.step(rhs, 0.1, y, 0.01, f0=f0)
            np.testing.assert_array_equal(got, method._step_general(rhs, 0.1, y, 0.01, f0))
            assert got is not y

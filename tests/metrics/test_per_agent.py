"""The compiled per-agent quantities of a block of samples against their numpy forms, on one thread
and on every thread (sizes either side of ``PARALLEL_FROM``), vanished agents included."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.metrics.per_agent import (
    lyapunov_increases,
    lyapunov_increases_reference,
    nearest_distances,
    nearest_distances_reference,
    norms,
    norms_reference,
    velocity_errors,
    velocity_errors_reference,
)
from swarmfield.runtime import PARALLEL_FROM

SIZES = [(3, 2, 5), (2, 1, PARALLEL_FROM + 37)]  # (S, B, N): one thread, then every thread


def _block(S, B, N, rng):
    x = rng.normal(size=(S, B, N, 3)) * 10
    x[0, 0, 1] = np.nan  # a vanished agent
    nearest = rng.integers(-1, N, size=(S, B, N))
    return x, nearest


@pytest.mark.parametrize("S,B,N", SIZES)
def test_nearest_distances_equal_the_numpy_form_bit_for_bit(S, B, N, all_threads):
    x, nearest = _block(S, B, N, np.random.default_rng(1))
    got = nearest_distances(x, nearest)
    want = nearest_distances_reference(x, nearest)
    np.testing.assert_array_equal(got, want)
    assert np.isinf(got[nearest < 0]).all() and np.isinf(got[0, 0, 1])
    i = np.flatnonzero(nearest[0, 0] >= 0)[2]
    assert got[0, 0, i] == pytest.approx(np.linalg.norm(x[0, 0, i] - x[0, 0, nearest[0, 0, i]]), rel=1e-15)


@pytest.mark.parametrize("S,B,N", SIZES)
@pytest.mark.parametrize("per_agent", [False, True])
def test_velocity_errors_equal_the_numpy_form_bit_for_bit(S, B, N, per_agent, all_threads):
    rng = np.random.default_rng(2)
    v = rng.normal(size=(S, B, N, 3))
    v[1, 0, 3] = np.nan
    vt = rng.normal(size=(S, B, N if per_agent else 1, 3))
    got = velocity_errors(v, vt)
    np.testing.assert_array_equal(got, velocity_errors_reference(v, vt))
    assert got[1, 0, 3] == 0.0  # a vanished agent has no velocity to be in error
    assert got[0, 0, 0] == pytest.approx(np.sum((v[0, 0, 0] - vt[0, 0, 0]) ** 2), rel=1e-15)


@pytest.mark.parametrize("S,B,N", SIZES)
def test_norms_equal_the_numpy_form_bit_for_bit(S, B, N, all_threads):
    a = np.random.default_rng(5).normal(size=(S, B, N, 3))
    a[0, 0, 2] = np.nan
    got = norms(a)
    np.testing.assert_array_equal(got, norms_reference(a))
    assert np.isnan(got[0, 0, 2]) and got[1, 0, 0] == pytest.approx(np.linalg.norm(a[1, 0, 0]), rel=1e-15)


def _lyapunov_block(S, B, N, rng):
    V = np.cumsum(-rng.random((S, B, N)), axis=0) + 100.0  # non-increasing ...
    V[2:, 0, 0] += 1.0  # ... but for one rise (agent 0 of swarm 0, into sample 2)
    V[1, 0, 2] = np.nan  # an overflowed value: not shown to decrease
    return {
        "V": V,
        "nbr": np.zeros((S, B, N), dtype=np.int64),
        "obs": np.full((S, B, N), -1),
        "tidx": np.zeros((S, B), dtype=np.int64),
        "noise": np.full((S, B, N), 1e-12),
        "excluded": np.zeros((S, B, N), dtype=bool),
    }


@pytest.mark.parametrize("S,B,N", [(4, 2, 5), (3, 1, PARALLEL_FROM + 5)])
def test_lyapunov_increases_equal_the_numpy_form(S, B, N, all_threads):
    now = _lyapunov_block(S, B, N, np.random.default_rng(3))
    got = lyapunov_increases(now, None, 1e-9)
    np.testing.assert_array_equal(got, lyapunov_increases_reference(now, None, 1e-9))
    assert got[0, 0] and got[0, 2] and not got[0, 1] and got.sum() == 2
    # the rise is forgiven where the agent is excluded, has switched neighbour or the target changed
    for field, change in (("excluded", True), ("nbr", 7)):
        other = {k: a.copy() for k, a in now.items()}
        other[field][2, 0, 0] = change
        assert not lyapunov_increases(other, None, 1e-9)[0, 0]
        np.testing.assert_array_equal(
            lyapunov_increases(other, None, 1e-9), lyapunov_increases_reference(other, None, 1e-9)
        )
    switched = {k: a.copy() for k, a in now.items()}
    switched["tidx"][2:, 0] = 1
    assert not lyapunov_increases(switched, None, 1e-9)[0, 0]


def test_lyapunov_increases_across_blocks_equal_the_whole_block():
    S, B, N = 6, 2, 5
    whole = _lyapunov_block(S, B, N, np.random.default_rng(4))
    want = lyapunov_increases_reference(whole, None, 1e-9)
    for cut in range(1, S):  # the rise (sample 1 -> 2) on either side of the cut or across it
        first = {k: a[:cut] for k, a in whole.items()}
        second = {k: a[cut:] for k, a in whole.items()}
        last = {k: a[-1:] for k, a in first.items()}
        got = lyapunov_increases(first, None, 1e-9) | lyapunov_increases(second, last, 1e-9)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(
            lyapunov_increases_reference(second, last, 1e-9), lyapunov_increases(second, last, 1e-9)
        )

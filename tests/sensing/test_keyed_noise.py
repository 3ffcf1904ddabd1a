"""Keyed noise is standard normal (and uniform), independent across keys and indices, and fixed by them."""

from __future__ import annotations

import numpy as np
from scipy import stats

from swarmfield.sensing.keyed_noise import keyed_normal, keyed_uniform


def test_the_normal_passes_a_kolmogorov_smirnov_test_and_has_unit_moments():
    z = keyed_normal(12345, np.arange(200)[:, None], np.arange(500)[None, :]).ravel()
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 5 / np.sqrt(z.size) and abs(z.std() - 1.0) < 0.01


def test_the_uniform_is_uniform_and_neighbouring_indices_are_uncorrelated():
    u = keyed_uniform(7, np.arange(100_000))
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.02
    w = keyed_uniform(8, np.arange(100_000))  # the next key
    assert abs(np.corrcoef(u, w)[0, 1]) < 0.02


def test_values_are_fixed_by_key_and_indices_only():
    a = keyed_normal(1, np.array([3, 1, 2]), 5)
    b = keyed_normal(1, np.array([1, 2, 3]), 5)
    np.testing.assert_array_equal(a, b[[2, 0, 1]])  # relabelling the inputs relabels the outputs
    assert not np.array_equal(keyed_normal(2, np.array([1, 2, 3]), 5), b)

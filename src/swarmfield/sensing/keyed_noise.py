"""Noise keyed by who draws it: each value a function of (key, agent, sample, slot, axis, draw).

Drawn in index order from one stream, agent i's noise depends on how many agents come before it,
so relabelling a swarm changes every agent's noise, and with it the run. Keyed noise does not:
the value an agent sees at a sample is fixed by the run's key (one draw of the run's generator)
and the agent's own id, so relabelling only relabels, and a swarm in a batch sees the noise it
would see alone.

The hash is SplitMix64's finaliser (Steele, Lea and Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014), chained over the key and the indices; the top 53 bits give a uniform
on (0, 1), and the Box-Muller transform a standard normal. It is a counter-based generator in the
spirit of Philox (Salmon et al., SC 2011), for which numpy has no vectorised keyed form.
"""

from __future__ import annotations

import numpy as np

__all__ = ["keyed_uniform", "keyed_normal"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser: a bijection of uint64 that scatters every input bit."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def _hash(key: int, indices: tuple[np.ndarray, ...]) -> np.ndarray:
    with np.errstate(over="ignore"):  # uint64 arithmetic wraps, as the hash intends
        h = np.full(np.broadcast_shapes(*(np.shape(i) for i in indices)), np.uint64(key % 2**64))
        for i in indices:
            h = _mix(h + (np.asarray(i).astype(np.uint64) + np.uint64(1)) * _GOLDEN)
        return h


def keyed_uniform(key: int, *indices: np.ndarray) -> np.ndarray:
    """Uniform on (0, 1), one per broadcast element of ``indices`` (non-negative integer arrays)."""
    h = _hash(key, indices)
    return ((h >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53


def keyed_normal(key: int, *indices: np.ndarray) -> np.ndarray:
    """Standard normal, one per broadcast element of ``indices`` (Box-Muller on two keyed uniforms)."""
    shape = np.broadcast_shapes(*(np.shape(i) for i in indices))
    u1 = keyed_uniform(key, *indices, np.zeros(shape, dtype=np.int64))
    u2 = keyed_uniform(key, *indices, np.ones(shape, dtype=np.int64))
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)

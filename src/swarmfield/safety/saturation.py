"""Command saturation (Eq. 2.40).

If |u_i| exceeds the bound, the command is scaled to length u_max along its
own direction; the whole vector is scaled, not each component
(reading R4, docs/method.md).
"""

from __future__ import annotations

import numpy as np

__all__ = ["saturate_norm", "saturate_component", "direction"]


def saturate_norm(acceleration: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale each agent's acceleration to at most ``bound`` in norm.

    Parameters
    ----------
    acceleration : (B, N, 3) array, m/s^2
        Desired u_i/m_i.
    bound : (B, N) or broadcastable array, m/s^2
        u_max/m_i; ``inf`` for an unbounded agent.

    Returns
    -------
    saturated : (B, N, 3) array
        The applied acceleration.
    active : (B, N) bool array
        Where the bound was active (|u| > bound).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.sqrt(np.einsum("...k,...k->...", acceleration, acceleration))
    active = norm > bound
    # Where inactive the scale is exactly 1, so the command is untouched bitwise.
    scale = np.where(active, bound / np.where(active, norm, 1.0), 1.0)
    with np.errstate(invalid="ignore"):  # inf * (bound/inf = 0) is NaN here; replaced just below
        out = acceleration * scale[..., None]
    huge = active & np.isinf(norm)
    if huge.any():  # |u|^2 overflowed (|u| > ~1e154) or u is infinite: its direction, found without overflow
        out[huge] = direction(acceleration[huge]) * np.broadcast_to(bound, active.shape)[huge][:, None]
    return out, active


def direction(u: np.ndarray) -> np.ndarray:
    """Unit vectors along the rows of ``u`` (M, 3), for any magnitude, infinite included.

    The rows are scaled by their largest component before the norm, so nothing overflows; an
    infinite component counts as 1 and the finite ones beside it as 0 (the limit of u/|u|).
    A row of NaN stays NaN (it has no direction).
    """
    with np.errstate(invalid="ignore"):
        inf = np.isinf(u)
        u = np.where(inf.any(axis=-1, keepdims=True), np.where(inf, np.sign(u), 0.0), u)
        big = np.max(np.abs(u), axis=-1, keepdims=True)
        w = u / big
        return w / np.sqrt(np.einsum("...k,...k->...", w, w))[..., None]


def saturate_component(acceleration: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip each component to [-bound, bound] (the sentence after Eq. 2.39; not the thesis's Eq. 2.40).

    Kept as an option to measure what that reading changes; it also turns the
    command's direction. Same shapes and returns as :func:`saturate_norm`.
    """
    b = np.asarray(bound)[..., None]
    clipped = np.clip(acceleration, -b, b)
    return clipped, np.any(np.abs(acceleration) > b, axis=-1)

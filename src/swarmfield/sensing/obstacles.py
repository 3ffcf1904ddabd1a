"""Obstacle shapes: points, spheres and vertical cylinders (buildings).

``obstacles: [{position: [x, y, z]}, {position: [..], shape: sphere, radius: R},
{position: [..], shape: cylinder, radius: R, height: H}]``

A cylinder is vertical, its axis through ``position`` from z = position z
up by ``height`` (omitted: unbounded both ways). Every obstacle potential
and metric acts on the distance to the surface: each agent sees, for every
obstacle, its nearest surface point x_o(x) (for a point, the point), and the
laws use it as the thesis's obstacle point. For a convex obstacle the
gradient of the distance is (x - x_o)/|x - x_o|, so the thesis law's
derivation (Eqs. 2.43-2.46) carries over with x_o moving along the surface.
An agent inside a sphere or cylinder is at distance 0 in the metrics (a
violation of any clearance); the laws then see the unsigned distance to the
surface and are no guide out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObstacleGeometry", "SHAPES"]

SHAPES = {"point": 0, "sphere": 1, "cylinder": 2}


@dataclass(frozen=True)
class ObstacleGeometry:
    """M obstacles: ``centres`` (M, 3) m (a cylinder's base point), ``kind`` (M,) int8,
    ``radius`` (M,) m, ``bottom``/``top`` (M,) m, the cylinders' z range (+-inf: unbounded)."""

    centres: np.ndarray
    kind: np.ndarray
    radius: np.ndarray
    bottom: np.ndarray
    top: np.ndarray

    @classmethod
    def of(cls, obstacles) -> ObstacleGeometry:
        M = len(obstacles)
        centres = np.array([o.position for o in obstacles], dtype=np.float64).reshape(M, 3)
        kind = np.array([SHAPES[o.shape] for o in obstacles], dtype=np.int8)
        radius = np.array([o.radius or 0.0 for o in obstacles], dtype=np.float64)
        bottom = np.where(kind == 2, -np.inf, centres[:, 2]) if M else np.zeros(0)
        top = np.where(kind == 2, np.inf, centres[:, 2]) if M else np.zeros(0)
        for m, o in enumerate(obstacles):
            if o.shape == "cylinder" and o.height is not None:
                bottom[m], top[m] = o.position[2], o.position[2] + o.height
        return cls(centres, kind, radius, bottom, top)

    @property
    def points_only(self) -> bool:
        return not np.any(self.kind != 0)

    def surface_points(self, x: np.ndarray) -> np.ndarray:
        """Each agent's nearest surface point of every obstacle: (B, N, M, 3) from x (B, N, 3)."""
        c = self.centres[None, None]
        r = x[:, :, None, :] - c  # from the centre (base point)
        out = np.broadcast_to(c, r.shape).copy()
        sph = self.kind == 1
        if sph.any():
            d = np.sqrt(np.einsum("bnmk,bnmk->bnm", r[:, :, sph], r[:, :, sph]))
            unit = r[:, :, sph] / np.maximum(d, 1e-300)[..., None]
            unit = np.where((d > 0)[..., None], unit, np.array([1.0, 0.0, 0.0]))
            out[:, :, sph] = c[:, :, sph] + self.radius[sph][:, None] * unit
        cyl = self.kind == 2
        if cyl.any():
            rh = r[:, :, cyl, :2]
            dh = np.sqrt(np.einsum("bnmk,bnmk->bnm", rh, rh))
            unit = rh / np.maximum(dh, 1e-300)[..., None]
            unit = np.where((dh > 0)[..., None], unit, np.array([1.0, 0.0]))
            R = self.radius[cyl]
            z = x[:, :, None, 2]
            zc = np.clip(z, self.bottom[cyl], self.top[cyl])
            inside_h = dh <= R
            beyond_z = (z < self.bottom[cyl]) | (z > self.top[cyl])
            # outside radially: the side (z clipped); above or below and within R: the cap
            side = c[:, :, cyl, :2] + R[:, None] * unit
            cap = x[:, :, None, :2] + 0.0 * rh
            xy = np.where((inside_h & beyond_z)[..., None], cap, side)
            out[:, :, cyl, 0], out[:, :, cyl, 1], out[:, :, cyl, 2] = xy[..., 0], xy[..., 1], zc
        return out

    def distances(self, x: np.ndarray) -> np.ndarray:
        """Distance from each agent to each obstacle's surface (0 inside): (B, N, M) from (B, N, 3)."""
        s = x[:, :, None, :] - self.surface_points(x)
        d = np.sqrt(np.einsum("bnmk,bnmk->bnm", s, s))
        return np.where(self.inside(x), 0.0, d)

    def inside(self, x: np.ndarray) -> np.ndarray:
        """(B, N, M) bool: the agent is inside a sphere or cylinder."""
        r = x[:, :, None, :] - self.centres[None, None]
        out = np.zeros(r.shape[:3], dtype=bool)
        sph = self.kind == 1
        out[:, :, sph] = np.einsum("bnmk,bnmk->bnm", r[:, :, sph], r[:, :, sph]) < self.radius[sph] ** 2
        cyl = self.kind == 2
        rh = r[:, :, cyl, :2]
        z = x[:, :, None, 2]
        out[:, :, cyl] = (
            (np.einsum("bnmk,bnmk->bnm", rh, rh) < self.radius[cyl] ** 2) & (z > self.bottom[cyl]) & (z < self.top[cyl])
        )
        return out

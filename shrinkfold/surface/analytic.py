"""Analytic target surfaces for design scripts: a height field z(x, y) over a planar outline, or a
parametric map (u, v) -> (x, y, z). Both are triangulated at a stated spacing (mm).

Example (a spherical cap of radius 20 mm over a disk of radius 15 mm)::

    HeightField(lambda x, y: 20 - np.sqrt(400 - x**2 - y**2), outline=disk(15.0))
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import TriSurface

#: Default triangulation spacing (mm): fine against 10 mm patches, fast to flatten.
DEFAULT_SPACING_MM: Final = 0.8

HeightFunction = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
ParametricFunction = Callable[
    [NDArray[np.float64], NDArray[np.float64]],
    tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
]


def disk(radius_mm: float, center: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
    """A circle as a (n, 2) float64 counter-clockwise polygon (mm), n from a 0.2 mm chord."""
    n = max(24, math.ceil(2 * math.pi * radius_mm / 0.5))
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.c_[center[0] + radius_mm * np.cos(t), center[1] + radius_mm * np.sin(t)]
    return np.asarray(ring, dtype=np.float64)


def rectangle(width_mm: float, height_mm: float) -> NDArray[np.float64]:
    """A (4, 2) float64 rectangle centred on the origin (mm), counter-clockwise."""
    w, h = width_mm / 2, height_mm / 2
    return np.array([[-w, -h], [w, -h], [w, h], [-w, h]], dtype=np.float64)


def _resample_ring(ring: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points along the closed ring no farther apart than ``spacing`` (its corners kept)."""
    out = []
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing))
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _inside(points: NDArray[np.float64], ring: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(k,) even-odd point-in-polygon test of (k, 2) points against a (n, 2) ring."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = ring[:, 0][None, :], ring[:, 1][None, :]
    x1, y1 = np.roll(ring[:, 0], -1)[None, :], np.roll(ring[:, 1], -1)[None, :]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.asarray((crosses & (x < xi)).sum(axis=1) % 2 == 1)


def _distance_to_ring(
    points: NDArray[np.float64], ring: NDArray[np.float64]
) -> NDArray[np.float64]:
    a, b = ring, np.roll(ring, -1, axis=0)
    ab = b - a
    t = np.clip(
        ((points[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-30),
        0.0,
        1.0,
    )
    closest = a[None] + t[..., None] * ab[None]
    return np.asarray(np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1))


class AnalyticSurface:
    """Base of the analytic targets: anything with ``triangulate(source) -> TriSurface``."""

    def triangulate(self, source: str) -> TriSurface:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class HeightField(AnalyticSurface):
    """z = f(x, y) over a planar outline (mm).

    Attributes:
        z: vectorised f(x, y) for (k,) float64 arrays, returning (k,) mm.
        outline: (n, 2) float64 simple polygon in the xy-plane (mm).
        spacing_mm: target edge length of the triangulation.
    """

    z: HeightFunction
    outline: NDArray[np.float64]
    spacing_mm: float = DEFAULT_SPACING_MM

    def triangulate(self, source: str) -> TriSurface:
        """Delaunay triangulation of a hexagonal point set inside the outline plus its boundary."""
        from scipy.spatial import Delaunay

        ring = np.asarray(self.outline, dtype=np.float64)
        if ring.ndim != 2 or ring.shape[1] != 2 or len(ring) < 3:
            raise ShrinkfoldError(f"{source}: a height field's outline needs >= 3 [x, y] points")
        h = float(self.spacing_mm)
        boundary = _resample_ring(ring, h)
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        ys = np.arange(lo[1], hi[1] + h, h * math.sqrt(3) / 2)
        rows = []
        for i, y in enumerate(ys):
            xs = np.arange(lo[0] + (i % 2) * h / 2, hi[0] + h, h)
            rows.append(np.c_[xs, np.full(len(xs), y)])
        grid = np.concatenate(rows)
        keep = _inside(grid, ring)
        grid = grid[keep]
        grid = grid[_distance_to_ring(grid, ring) > 0.45 * h]
        pts = np.concatenate([boundary, grid])
        tri = Delaunay(pts).simplices.astype(np.int64)
        centroids = pts[tri].mean(axis=1)
        tri = tri[_inside(centroids, ring)]
        zs = np.asarray(self.z(pts[:, 0], pts[:, 1]), dtype=np.float64)
        if zs.shape != (len(pts),):
            raise ShrinkfoldError(f"{source}: the height function must return one z per (x, y)")
        return TriSurface(np.c_[pts, zs], tri, source)


@dataclass(frozen=True)
class ParametricSurface(AnalyticSurface):
    """(x, y, z) = f(u, v) over a rectangle of parameters, sampled on an n_u x n_v grid.

    Attributes:
        f: vectorised map of (k,) float64 u, v to three (k,) arrays x, y, z (mm).
        u_range, v_range: parameter intervals.
        n_u, n_v: samples per direction (>= 2).
    """

    f: ParametricFunction
    u_range: tuple[float, float]
    v_range: tuple[float, float]
    n_u: int = 41
    n_v: int = 41

    def triangulate(self, source: str) -> TriSurface:
        if self.n_u < 2 or self.n_v < 2:
            raise ShrinkfoldError(f"{source}: a parametric surface needs n_u, n_v >= 2")
        u = np.linspace(*self.u_range, self.n_u)
        v = np.linspace(*self.v_range, self.n_v)
        uu, vv = np.meshgrid(u, v, indexing="ij")
        x, y, z = self.f(uu.ravel(), vv.ravel())
        pts = np.c_[np.asarray(x), np.asarray(y), np.asarray(z)].astype(np.float64)
        idx = np.arange(self.n_u * self.n_v).reshape(self.n_u, self.n_v)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        faces = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]]).astype(np.int64)
        return TriSurface(pts, faces, source)

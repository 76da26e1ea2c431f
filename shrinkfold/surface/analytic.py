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

#: Most points an analytic target is sampled with: a 50 mm bowl at 0.08 mm spacing, far finer
#: than 10 mm patches need, and well inside memory for the triangulation and the mapper.
MAX_TARGET_POINTS: Final = 500_000

#: Point-polygon pairs the ring tests take at once (their temporaries stay near 100 MB).
_RING_BLOCK: Final = 2_000_000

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


def _in_blocks(
    test: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.generic]],
    points: NDArray[np.float64],
    ring: NDArray[np.float64],
) -> NDArray[np.generic]:
    """``test(points, ring)`` over blocks of points, so its (k, n) temporaries stay bounded."""
    step = max(1, _RING_BLOCK // max(1, len(ring)))
    if len(points) <= step:
        return test(points, ring)
    return np.concatenate([test(points[i : i + step], ring) for i in range(0, len(points), step)])


def _inside(points: NDArray[np.float64], ring: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(k,) even-odd point-in-polygon test of (k, 2) points against a (n, 2) ring."""
    return np.asarray(_in_blocks(_inside_block, points, ring), dtype=np.bool_)


def _inside_block(points: NDArray[np.float64], ring: NDArray[np.float64]) -> NDArray[np.bool_]:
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
    """(k,) distance (mm) of each of the (k, 2) points to the closed (n, 2) ring."""
    return np.asarray(_in_blocks(_ring_distance_block, points, ring), dtype=np.float64)


def _ring_distance_block(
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


def check_sample_count(source: str, count: float, what: str, finer: str) -> None:
    """Refuse a sampling of ``count`` points over :data:`MAX_TARGET_POINTS`, before it is made.

    ``what`` names the setting that asked for it, ``finer`` the advice (both are the message's)."""
    if count > MAX_TARGET_POINTS:
        raise ShrinkfoldError(
            f"{source}: {what} would sample the target with up to {count:,.0f} points "
            f"(at most {MAX_TARGET_POINTS:,}): {finer}"
        )


def sample_bound(ring: NDArray[np.float64], spacing: float) -> float:
    """At least as many points as a height field over ``ring`` (n, 2) mm samples at ``spacing``
    mm before it drops those outside: its hexagonal grid over the bounding box and the
    resampled ring."""
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    perimeter = float(np.linalg.norm(np.diff(ring, axis=0, append=ring[:1]), axis=1).sum())
    rows = (hi[1] - lo[1] + spacing) / (spacing * math.sqrt(3) / 2) + 1
    per_row = (hi[0] - lo[0] + 2 * spacing) / spacing + 1
    return float(rows * per_row + perimeter / spacing + len(ring))


def _coarsest(ring: NDArray[np.float64], spacing: float) -> float:
    """The finest spacing (mm, 2 significant digits) at which a height field over ``ring``
    stays within :data:`MAX_TARGET_POINTS`, from one at ``spacing`` that does not."""
    count = sample_bound(ring, spacing)
    needed = spacing * math.sqrt(count / MAX_TARGET_POINTS)  # the grid's 1 / spacing^2
    unit = 10.0 ** (math.floor(math.log10(needed)) - 1)
    candidate = math.ceil(needed / unit) * unit
    while sample_bound(ring, candidate) > MAX_TARGET_POINTS:  # the ring's 1 / spacing
        candidate += unit
    return float(f"{candidate:.3g}")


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
        if not np.all(np.isfinite(ring)):
            raise ShrinkfoldError(f"{source}: a height field's outline has a non-finite point")
        h = float(self.spacing_mm)
        if not (math.isfinite(h) and h > 0):
            raise ShrinkfoldError(f"{source}: a height field's spacing_mm is {h:g}, must be > 0")
        count = sample_bound(ring, h)
        check_sample_count(
            source,
            count,
            f"spacing_mm {h:g}",
            f"use spacing_mm {_coarsest(ring, h):g} or coarser",
        )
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
        # Qhull joins collinear boundary points into zero-area triangles, which share no edge
        # with the rest (a part in pieces); drop them and the points no triangle keeps
        corner = pts[tri]
        edge_a, edge_b = corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0]
        area = 0.5 * np.abs(edge_a[:, 0] * edge_b[:, 1] - edge_a[:, 1] * edge_b[:, 0])
        tri = tri[area > 1e-6 * h * h]
        used = np.unique(tri)
        renumber = np.full(len(pts), -1, dtype=np.int64)
        renumber[used] = np.arange(len(used))
        pts, tri = pts[used], renumber[tri]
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
        check_sample_count(
            source,
            float(self.n_u) * float(self.n_v),
            f"a parametric surface of {self.n_u} x {self.n_v} samples",
            "sample it more coarsely (a design's spacing_mm)",
        )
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

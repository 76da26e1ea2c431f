"""Distance between the predicted fold and the target (CONTRACT ``metrics.json``).

The fold's mid-surface is rigidly aligned to the target (best fit, no scaling: ICP on
point-to-surface closest points), then both surfaces are sampled area-uniformly (at least one
sample per 0.25 mm^2) and each sample's distance to the other surface is measured: ``max`` is the
larger one-sided maximum, ``mean`` and ``rms`` are pooled over both directions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.stage import align_rigid

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

SAMPLE_AREA_MM2 = 0.25


@dataclass(frozen=True)
class Distance:
    max_mm: float
    mean_mm: float
    rms_mm: float
    alignment_rms_mm: float
    aligned: Array  # (n, 3) the moving surface's vertices after alignment
    vertex_distance: Array  # (n,) distance of each aligned vertex to the target, mm


def sample_surface(V: Array, F: IntArray, rng: np.random.Generator) -> Array:
    """Area-uniform samples, at least one per 0.25 mm^2 (and at every vertex)."""
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    count = max(int(np.ceil(area.sum() / SAMPLE_AREA_MM2)), 1)
    which = rng.choice(len(F), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    a, b, c = 1 - s, s * (1 - r2), s * r2
    pts = a[:, None] * tri[which, 0] + b[:, None] * tri[which, 1] + c[:, None] * tri[which, 2]
    return np.concatenate([pts, V])


def closest_points(V: Array, F: IntArray, points: Array) -> tuple[Array, Array]:
    """(closest points (k, 3), distances (k,)) of ``points`` on the triangle mesh V, F (mm).

    libigl's AABB tree: on the gentle bowl (4.7k triangles, 20k points) 0.05 s against 2.0 s for
    trimesh's r-tree query, distances equal to 1e-8 mm (it was most of the inverse-design
    loop's time outside the solves)."""
    import igl

    squared, _, closest = igl.point_mesh_squared_distance(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(V, dtype=np.float64),
        np.ascontiguousarray(F, dtype=np.int64),
    )
    return np.asarray(closest, dtype=np.float64), np.sqrt(np.maximum(squared, 0.0))


def fold_distance(
    fold_V: Array, fold_F: IntArray, target_V: Array, target_F: IntArray, icp_iterations: int = 20
) -> Distance:
    """Align the fold to the target and measure the two-sided point-to-surface distances (mm)."""
    rng = np.random.default_rng(0)
    # start from the centroids (the fold is in the flat frame, the target in its own)
    moving = fold_V + (target_V.mean(axis=0) - fold_V.mean(axis=0))
    probe = moving[rng.choice(len(moving), size=min(len(moving), 4000), replace=False)]
    rms = np.inf
    for _ in range(icp_iterations):
        closest, dist = closest_points(target_V, target_F, probe)
        R, t = align_rigid(probe, closest)
        probe = probe @ R.T + t
        moving = moving @ R.T + t
        new_rms = float(np.sqrt(np.mean(dist**2)))
        if abs(rms - new_rms) < 1e-7:
            break
        rms = new_rms
    _, vertex_distance = closest_points(target_V, target_F, moving)
    max_mm, mean_mm, rms_mm = surface_distance(moving, fold_F, target_V, target_F, rng)
    return Distance(
        max_mm=max_mm,
        mean_mm=mean_mm,
        rms_mm=rms_mm,
        alignment_rms_mm=float(np.sqrt(np.mean(vertex_distance**2))),
        aligned=moving,
        vertex_distance=vertex_distance,
    )


def surface_distance(
    a_V: Array, a_F: IntArray, b_V: Array, b_F: IntArray, rng: np.random.Generator
) -> tuple[float, float, float]:
    """Two-sided point-to-surface distance of two meshes as they lie (no alignment), mm.

    Samples both surfaces area-uniformly (:func:`sample_surface`) and measures each sample's
    distance to the other surface. Returns ``(max, mean, rms)``: ``max`` the larger one-sided
    maximum, ``mean`` and ``rms`` pooled over the samples of both directions (CONTRACT).
    """
    a = sample_surface(a_V, a_F, rng)
    b = sample_surface(b_V, b_F, rng)
    _, d_ab = closest_points(b_V, b_F, a)
    _, d_ba = closest_points(a_V, a_F, b)
    pooled = np.concatenate([d_ab, d_ba])
    return (
        float(max(d_ab.max(), d_ba.max())),
        float(pooled.mean()),
        float(np.sqrt(np.mean(pooled**2))),
    )

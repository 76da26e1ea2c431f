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
#: Motions of the fold that the alignment's probes hold by less than this share of the best
#: held one are left out of :func:`realignment` (held). In the probes' own length, a cap's
#: slides are held at 0.005-0.008 of its tilt; a fold inside a larger paraboloid leaves one
#: at 6e-5, where the least squares gave 23 mm and 2.4 rad per unit.
REALIGNMENT_RCOND = 1e-3
#: How many of the moving surface's vertices the alignment fits (drawn once, seed 0).
ALIGNMENT_PROBES = 4000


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


def alignment_probes(n: int, rng: np.random.Generator) -> IntArray:
    """Indices of the moving vertices (of ``n``) that :func:`fold_distance` aligns by: its
    first draw from a generator of seed 0."""
    return np.asarray(rng.choice(n, size=min(n, ALIGNMENT_PROBES), replace=False), dtype=np.int64)


def fold_distance(
    fold_V: Array, fold_F: IntArray, target_V: Array, target_F: IntArray, icp_iterations: int = 20
) -> Distance:
    """Align the fold to the target and measure the two-sided point-to-surface distances (mm)."""
    rng = np.random.default_rng(0)
    # start from the centroids (the fold is in the flat frame, the target in its own)
    moving = fold_V + (target_V.mean(axis=0) - fold_V.mean(axis=0))
    probe = moving[alignment_probes(len(moving), rng)]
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


def _rigid_rows(arms: Array, directions: Array) -> Array:
    """(k, 6): how a small rotation w and translation t, (w, t), move k points of lever arm
    ``arms`` (k, 3, mm) along ``directions`` (k, 3, unit)."""
    return np.concatenate([np.cross(arms, directions), directions], axis=1)


def _closest_point_stiffness(V: Array, F: IntArray, points: Array) -> tuple[Array, Array]:
    """(closest points (k, 3), M (k, 3, 3)): M = I - dc/dp, the part of a small move of each
    point its closest point on the triangle mesh does not follow. On a face's inside the closest
    point slides with the move (M = n n^T), on an edge along the edge (I - e e^T), at a vertex
    not at all (I)."""
    import igl

    _, faces, closest = igl.point_mesh_squared_distance(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(V, dtype=np.float64),
        np.ascontiguousarray(F, dtype=np.int64),
    )
    closest = np.asarray(closest, dtype=np.float64)
    tri = V[F[np.asarray(faces, dtype=np.int64)]]  # (k, 3, 3)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    normal = np.cross(e1, e2)
    twice_area = np.linalg.norm(normal, axis=1)
    normal /= np.maximum(twice_area, 1e-300)[:, None]
    # barycentric coordinates of the closest point: (sub-triangle areas) / area
    corner = tri - closest[:, None, :]
    bary = (
        np.stack(
            [
                np.einsum(
                    "ki,ki->k", np.cross(corner[:, (i + 1) % 3], corner[:, (i + 2) % 3]), normal
                )
                for i in range(3)
            ],
            axis=1,
        )
        / np.maximum(twice_area, 1e-300)[:, None]
    )
    on = bary > 1e-7  # the corners whose weight is not 0
    eye = np.broadcast_to(np.eye(3), (len(points), 3, 3))
    M = np.einsum("ki,kj->kij", normal, normal)
    at_vertex = on.sum(axis=1) == 1
    M[at_vertex] = eye[at_vertex]
    # a triangle of no area is a segment (its longest edge): the closest point slides along it
    edges = tri[:, [1, 2, 0]] - tri  # (k, 3, 3)
    lengths = np.linalg.norm(edges, axis=2)
    flat = twice_area <= 1e-12 * np.maximum(lengths.max(axis=1), 1e-300) ** 2
    if flat.any():
        longest = lengths[flat].argmax(axis=1)
        start = tri[flat, longest]
        seg = edges[flat, longest]
        span = np.maximum(np.einsum("ki,ki->k", seg, seg), 1e-300)
        along = np.einsum("ki,ki->k", closest[flat] - start, seg) / span
        seg /= np.sqrt(span)[:, None]
        inner = (along > 1e-7) & (along < 1 - 1e-7)  # else at an end of it: held
        slide = eye[flat] - np.einsum("ki,kj->kij", seg, seg)
        M[flat] = np.where(inner[:, None, None], slide, eye[flat])
        on[flat] = False
    on_edge = np.flatnonzero(on.sum(axis=1) == 2)
    if len(on_edge):
        # the edge joins the two corners with weight; e its unit direction
        pair = np.argsort(~on[on_edge], axis=1, kind="stable")[:, :2]
        ends = tri[on_edge[:, None], pair]
        e = ends[:, 1] - ends[:, 0]
        e /= np.maximum(np.linalg.norm(e, axis=1), 1e-300)[:, None]
        M[on_edge] = eye[on_edge] - np.einsum("ki,kj->kij", e, e)
    return closest, M


def realignment(aligned: Array, dx: Array, target: tuple[Array, IntArray]) -> Array:
    """(6, P): the first-order change of the rigid motion (rotation vector w, rad; translation
    t, mm; about the centroid of ``aligned``) with which :func:`fold_distance` re-aligns the
    fold after its vertices (n, 3, aligned, mm) move by ``dx`` (P, n, 3) per parameter.

    The alignment is ICP: Kabsch fits of its probe vertices q_k onto their closest points c_k
    on the target until the fit no longer moves them. At that fixed point
    sum_k (c_k - q_k) = 0 and sum_k (q_k - qbar) x (c_k - cbar) = 0. Moving the probes by dq
    moves each c_k by (I - M_k) dq_k (:func:`_closest_point_stiffness`), so the fixed point
    moves with sum_k M_k dq_k = 0 and sum_k (q_k - qbar) x M_k dq_k + dq_k x r_k = 0,
    r_k = q_k - c_k, for dq_k = dx_k + w x (q_k - qbar) + t: a 6 x 6 system per parameter.
    A rigid dx is taken back exactly, but for a motion the probes hold by under
    REALIGNMENT_RCOND of the best held one, which is held instead. A sliding motion the
    target's faces leave free (a sphere's spin about its centre) is held by the probes whose
    closest points sit on its rim."""
    probes = alignment_probes(len(aligned), np.random.default_rng(0))
    q = aligned[probes]
    closest, M = _closest_point_stiffness(target[0], target[1], q)
    arms = q - aligned.mean(axis=0)
    r = q - closest

    def conditions(dq: Array) -> Array:
        """(6, P) the fixed point's two conditions, linear in dq (P, k, 3)."""
        Mdq = np.einsum("kij,pkj->pki", M, dq)
        spin = np.cross(arms[None], Mdq) + np.cross(dq, r[None])
        return np.concatenate([spin.sum(axis=1), Mdq.sum(axis=1)], axis=1).T

    basis = np.eye(6)
    rigid = np.stack(
        [np.cross(basis[i, :3], arms) + basis[i, 3:] for i in range(6)]
    )  # (6, k, 3): the six unit motions
    # in the probes' own length (rotations as the motion at the rms arm, the spin condition
    # over it), a motion the probes hold by under REALIGNMENT_RCOND of the best held one is one
    # the target leaves nearly free: ICP, stopped after a few iterations, has not found it
    # either, so it is held rather than guessed
    length = float(np.sqrt(np.mean(np.sum(arms**2, axis=1))))
    units = np.array([length] * 3 + [1.0] * 3)
    A = conditions(rigid) / units[:, None] / units[None, :]  # (6, 6), rows and columns in mm
    b = conditions(dx[:, probes]) / units[:, None]
    scaled = np.linalg.lstsq(A, -b, rcond=REALIGNMENT_RCOND)[0]
    return np.asarray(scaled / units[:, None], dtype=np.float64)

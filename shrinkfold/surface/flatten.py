"""Flattening: libigl LSCM as the start, ARAP to near-isometry, then a rigid best fit onto the
target's xy projection (CONTRACT frame rule), with the distortion that remains. For a clamped
dome the cut is made from :func:`flatten_within` instead (a similarity per triangle, its scale
within the clamps' reach), and the LSCM start's :func:`conformal_range` says what an exact fold
would need.

The film does not stretch in-plane except by its uniform shrink, so the flat layout must be an
isometry of the target up to that shrink. ARAP (as-rigid-as-possible) minimises the deviation of
every triangle's map from a rotation; what it cannot remove (a doubly curved target has no
isometric flattening) is reported per triangle as the singular values s1 >= s2 of the map
target -> flat and summarised as:

* ``stretch``: max(s1 - 1, 1 - s2), the largest relative length change in the triangle;
* ``area``: |s1 s2 - 1|, the relative area change;
* ``angle``: the largest change of one of the triangle's angles, degrees.

A flattening whose worst triangle stretches more than :data:`MAX_STRETCH` or whose area-weighted
mean stretch exceeds :data:`MAX_MEAN_STRETCH` is refused with the figure.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import TriSurface, face_areas, vertex_areas
from shrinkfold.surface.validate import boundary_loop

#: Largest length change of any triangle the flattening may keep (relative). The film's own
#: differential shrink between coated and bare regions (1 - R, about 3 %) is what makes a doubly
#: curved fold possible; beyond 3x that, the fold cannot follow the layout.
MAX_STRETCH: Final = 0.12
#: Largest area-weighted mean length change (relative).
MAX_MEAN_STRETCH: Final = 0.05
#: ARAP local/global iterations.
ARAP_ITERATIONS: Final = 60


@dataclass(frozen=True)
class Distortion:
    """Per-triangle distortion of the flattening and its summary (relative, degrees)."""

    stretch: NDArray[np.float64]
    area: NDArray[np.float64]
    angle_deg: NDArray[np.float64]
    weights: NDArray[np.float64]

    def summary(self) -> dict[str, float]:
        w = self.weights / self.weights.sum()
        return {
            "stretch_max": float(self.stretch.max()),
            "stretch_mean": float((self.stretch * w).sum()),
            "area_max": float(self.area.max()),
            "area_mean": float((self.area * w).sum()),
            "angle_max_deg": float(self.angle_deg.max()),
            "angle_mean_deg": float((self.angle_deg * w).sum()),
        }

    def describe(self) -> str:
        s = self.summary()
        return (
            f"stretch max {100 * s['stretch_max']:.2f} % mean {100 * s['stretch_mean']:.2f} %, "
            f"area max {100 * s['area_max']:.2f} % mean {100 * s['area_mean']:.2f} %, "
            f"angle max {s['angle_max_deg']:.2f} deg mean {s['angle_mean_deg']:.2f} deg"
        )


@dataclass(frozen=True)
class Flattening:
    """The flat image of a target, at the target's size (no shrink compensation yet).

    Attributes:
        uv: (n, 2) float64 mm, one point per target vertex, rigidly aligned to the target's xy
            projection (area-weighted least squares, rotation and translation only).
        distortion: what the flattening could not make isometric.
        rms_to_projection_mm: area-weighted RMS distance from ``uv`` to the xy projection.
    """

    uv: NDArray[np.float64]
    distortion: Distortion
    rms_to_projection_mm: float
    #: s_hi / s_lo of the conformal (LSCM) flattening's linear scale, area-weighted between the
    #: metric control's quantiles: the range of in-plane shrink a fold true to the target's
    #: lengths in every direction needs where the shrink may only vary equally in every
    #: direction, as a clamp's does (1 for a developable target; :func:`conformal_range`)
    conformal_range: float = 1.0
    #: the ratio within which each triangle's scale may vary (:func:`flatten_within`); 1: ARAP
    scale_band: float = 1.0


def _triangle_angles(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """(m, 3) angles (radians) of (m, 3, d) triangles."""
    out = np.empty(p.shape[:2])
    for k in range(3):
        a, b, c = p[:, k], p[:, (k + 1) % 3], p[:, (k + 2) % 3]
        u, v = b - a, c - a
        cos = (u * v).sum(-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
        out[:, k] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out


def local_edges(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """(m, 2, 2) mm: each triangle's edges v1 - v0 and v2 - v0 (the columns) in an orthonormal
    frame of its own plane (x along the first edge)."""
    tri = vertices[faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    x = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    y = np.cross(n, x)
    return np.stack(
        [np.c_[(e1 * x).sum(1), (e1 * y).sum(1)], np.c_[(e2 * x).sum(1), (e2 * y).sum(1)]], -1
    )


def distortion(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], uv: NDArray[np.float64]
) -> tuple[Distortion, NDArray[np.float64]]:
    """Per-triangle distortion of the map (n, 3) ``vertices`` -> (n, 2) ``uv`` and the (m,)
    Jacobian determinants (negative = a flipped triangle)."""
    tri = vertices[faces]
    t2 = uv[faces]
    P = np.stack([t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0]], -1)
    J = P @ np.linalg.inv(local_edges(vertices, faces))
    s = np.linalg.svd(J, compute_uv=False)
    det = np.linalg.det(J)
    stretch = np.maximum(s[:, 0] - 1.0, 1.0 - s[:, 1])
    area = np.abs(s[:, 0] * s[:, 1] - 1.0)
    angle = np.degrees(np.abs(_triangle_angles(tri) - _triangle_angles(t2)).max(axis=1))
    return Distortion(stretch, area, angle, face_areas(vertices, faces)), det


def rigid_fit(
    src: NDArray[np.float64], dst: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted least-squares rotation R (2, 2) and translation t (2,) with R src + t ~ dst.

    A proper rotation only (det R = +1): the flat film is never mirrored.
    """
    w = weights / weights.sum()
    cs, cd = (src * w[:, None]).sum(0), (dst * w[:, None]).sum(0)
    H = ((src - cs) * w[:, None]).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, d]) @ U.T
    return R, cd - R @ cs


def flatten(surface: TriSurface) -> Flattening:
    """Flatten a validated disk: LSCM, ARAP, rigid fit to the xy projection.

    Raises:
        ShrinkfoldError: the flattening flips triangles or distorts beyond the tolerance (with
            the figure and where).
    """
    import igl

    V, F = surface.vertices, surface.faces
    loop = boundary_loop(F)
    # LSCM pinned at the two boundary vertices farthest apart (their 3D distance kept).
    bpts = V[loop]
    i = int(np.argmax(np.linalg.norm(bpts - bpts[0], axis=1)))
    j = int(np.argmax(np.linalg.norm(bpts - bpts[i], axis=1)))
    b = np.array([loop[i], loop[j]], dtype=np.int64)
    d = float(np.linalg.norm(V[b[0]] - V[b[1]]))
    uv0, _ = igl.lscm(V, F, b, np.array([[0.0, 0.0], [d, 0.0]]))
    conformal = conformal_range(V, F, uv0)
    tri = uv0[F]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    if (
        float((e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()) < 0
    ):  # LSCM returned the mirror image: keep the surface's winding
        uv0 = uv0 * np.array([1.0, -1.0])
    data = igl.ARAPData()
    data.max_iter = ARAP_ITERATIONS
    pin = np.array([loop[0]], dtype=np.int32)
    igl.arap_precomputation(V, F, 2, pin, data)
    uv = igl.arap_solve(np.ascontiguousarray(uv0[pin]), data, np.ascontiguousarray(uv0))
    return _checked(surface, uv, conformal)


def _checked(
    surface: TriSurface, uv: NDArray[np.float64], conformal: float, scale_band: float = 1.0
) -> Flattening:
    """The flattening ``uv`` (n, 2) mm rigidly fitted to the xy projection, its distortion
    measured and held to the tolerance."""
    V, F = surface.vertices, surface.faces
    weights = vertex_areas(V, F)
    R, t = rigid_fit(uv, V[:, :2], weights)
    uv = uv @ R.T + t
    dist, det = distortion(V, F, uv)
    if (det <= 0).any():
        k = int(np.argmin(det))
        where = V[F[k]].mean(axis=0)
        raise ShrinkfoldError(
            f"{surface.source}: the flattening folds over itself ({int((det <= 0).sum())} "
            f"flipped triangles, the first near ({where[0]:.1f}, {where[1]:.1f}, {where[2]:.1f}) "
            f"mm): the surface is too curved to lay flat"
        )
    summary = dist.summary()
    if summary["stretch_max"] > MAX_STRETCH or summary["stretch_mean"] > MAX_MEAN_STRETCH:
        k = int(np.argmax(dist.stretch))
        where = V[F[k]].mean(axis=0)
        raise ShrinkfoldError(
            f"{surface.source}: cannot be flattened within tolerance: {dist.describe()} "
            f"(worst near ({where[0]:.1f}, {where[1]:.1f}, {where[2]:.1f}) mm; allowed: max "
            f"{100 * MAX_STRETCH:g} %, mean {100 * MAX_MEAN_STRETCH:g} %); split it into "
            f"smaller pieces or make it less doubly curved"
        )
    w = weights / weights.sum()
    rms = float(np.sqrt((w * ((uv - V[:, :2]) ** 2).sum(1)).sum()))
    return Flattening(
        uv=uv,
        distortion=dist,
        rms_to_projection_mm=rms,
        conformal_range=conformal,
        scale_band=scale_band,
    )


#: Local/global iterations of :func:`flatten_within` at most, and the largest vertex move
#: (relative to the target's extent) that ends them.
WITHIN_ITERATIONS: Final = 300
WITHIN_STEP_REL: Final = 1e-7


def flatten_within(surface: TriSurface, start: Flattening, band: float) -> Flattening:
    """The flattening closest to a similarity on every triangle whose scale is clipped to
    [1 / sqrt(band), sqrt(band)] (the local step's target; the global solve's scales may
    spread past it, the bowl's triangles to 8.3 % under a 3.7 % band): what a film whose shrink
    may vary by the ratio ``band``, equally in every direction (the clamps' reach,
    docs/patterns.md), can follow best.

    ``band`` 1 is ARAP (a rotation per triangle), an unbounded band a conformal map (LSCM).
    A dome's ARAP flattening keeps its area change small but spreads the rest into a stretch
    in one direction (the bowl's rim: its circumference 5.5 % long against its radius), which
    no clamp undoes; this one spends the band on the scale, so the clamps give the part of
    the dome's metric they can. Local/global iteration from ``start``'s map: the local step
    takes each triangle's nearest rotation and its mean singular value clipped to the band,
    the global step one sparse solve (factorised once) of the area-weighted least squares,
    one vertex held.

    Raises:
        ShrinkfoldError: as :func:`flatten`.
    """
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import factorized

    if not band >= 1.0:
        raise ValueError(f"flatten_within: band {band} is below 1")
    V, F = surface.vertices, surface.faces
    m = len(F)
    inverse = np.linalg.inv(local_edges(V, F))  # J = [uv1 - uv0, uv2 - uv0] @ inverse
    # G (2m, n): row 2t + b of G @ u is entry b of the Jacobian row of triangle t for one
    # coordinate u (n,) of the map: sum_k inverse[t, k, b] (u[F[t, k + 1]] - u[F[t, 0]])
    rows = np.broadcast_to(
        (2 * np.arange(m))[:, None, None] + np.arange(2)[None, :, None], (m, 2, 4)
    )
    cols = np.broadcast_to(
        np.stack([F[:, 1], F[:, 0], F[:, 2], F[:, 0]], axis=1)[:, None, :], (m, 2, 4)
    )
    vals = np.stack(
        [inverse[:, 0, :], -inverse[:, 0, :], inverse[:, 1, :], -inverse[:, 1, :]], axis=2
    )
    G = coo_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(2 * m, len(V))).tocsr()
    W = diags(np.repeat(face_areas(V, F), 2))
    normal = (G.T @ W @ G).tocsc()
    keep = np.arange(1, len(V))  # vertex 0 holds the translation
    solve = factorized(normal[keep][:, keep].tocsc())
    held = normal[keep][:, [0]].toarray().ravel()
    lo, hi = 1.0 / np.sqrt(band), np.sqrt(band)
    uv = start.uv.copy()
    tol = WITHIN_STEP_REL * float(np.ptp(V, axis=0).max())
    for _ in range(WITHIN_ITERATIONS):
        J = np.stack([(G @ uv[:, 0]).reshape(m, 2), (G @ uv[:, 1]).reshape(m, 2)], axis=1)
        U, S, Vt = np.linalg.svd(J)
        mirrored = np.linalg.det(U @ Vt) < 0
        U[mirrored, :, 1] *= -1  # the nearest proper rotation
        goal = (U @ Vt) * np.clip(S.mean(axis=1), lo, hi)[:, None, None]
        new = uv.copy()
        for a in range(2):
            rhs = G.T @ (W @ goal[:, a, :].ravel())
            new[keep, a] = solve(rhs[keep] - held * uv[0, a])
        step = float(np.abs(new - uv).max())
        uv = new
        if step < tol:
            break
    return _checked(surface, uv, start.conformal_range, band)


def conformal_range(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], uv: NDArray[np.float64]
) -> float:
    """s_hi / s_lo of a conformal flattening ``uv`` (n, 2) mm of ``vertices`` (n, 3) mm: the
    linear scale sqrt(flat / target area) per triangle, area-weighted quantiles as the metric
    control's (:data:`.metric.SCALE_QUANTILES`).

    A conformal map keeps angles, so the film can follow it by shrinking equally in every
    direction, by a ratio that varies over the cut as this scale does. ARAP instead spreads a
    dome's distortion into a stretch in one direction (the bowl's rim: its circumference 5.5 %
    long against its radius) that no clamp undoes. For a spherical cap of half-angle theta the
    range is about 1 / cos^2(theta / 2) (stereographic)."""
    from shrinkfold.surface.metric import scale_quantiles, triangle_scale

    lo, hi = scale_quantiles(*triangle_scale(vertices, faces, uv))
    return hi / lo

"""phi as a caliper reads it on the folded solid (CONTRACT): depth over chord.

The patch's folded vertices (film and resin, so the thickness is included) are projected on
three directions found from the folded mid-surface: the chord (perpendicular to the axis through
the patch centre for one-axis; each diagonal for dual-axis) and the normal of the chord plane.
width = extent along the chord (the caliper's jaws on the two edges), depth = extent along the
normal (the patch lying on a table, the jaw on its rim). Dual-axis: the mean of the two diagonals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.mesh import HexMesh

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CaliperReading:
    """phi = depth / width; mm."""

    phi: float
    depth_mm: float
    width_mm: float


def _unit(v: Array) -> Array:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _near_mean(
    rest: Array, positions: Array, candidates: NDArray[np.int64], point: Array, radius: float
) -> Array:
    """Mean folded position of the candidates lying within ``radius`` of ``point`` at rest.

    A disc, not the single nearest vertex, so grid ties cannot tilt the caliper's frame.
    """
    d = np.linalg.norm(rest[candidates, :2] - point[None, :], axis=1)
    near = candidates[d <= max(radius, float(d.min()) + 1e-9)]
    return np.asarray(positions[near].mean(axis=0), dtype=np.float64)


def patch_vertices(
    mesh: HexMesh, center: tuple[float, float], size: float, axis_deg: float = 0.0
) -> NDArray[np.int64]:
    """Vertices of the elements whose column centre lies in the coupon square laid on the
    patch: side ``size`` about ``center``, its sides along the axis and across it (the grid's
    square for axis 0), as a coupon of Table 2 is laid on a patch to read it (CONTRACT; the
    mapper reads the target the same way). At an oblique axis the grid's square would hold
    the corners the caliper's chord does not cross, and read a wider, shallower patch."""
    h = mesh.element_mm
    column_centres = np.asarray(mesh.origin)[None, :] + (mesh.column + 0.5) * h
    inside = in_coupon_square(column_centres, center, size, axis_deg)
    return np.unique(mesh.hexes[inside].reshape(-1))


def in_coupon_square(
    points: Array, center: tuple[float, float], size: float, axis_deg: float = 0.0
) -> NDArray[np.bool_]:
    """(k,) which in-plane ``points`` (k, 2) mm lie in the coupon square laid on a patch: side
    ``size`` about ``center``, its sides along the axis and across it."""
    a = math.radians(axis_deg)
    d = points - np.asarray(center, dtype=np.float64)[None, :]
    along = d[:, 0] * math.cos(a) + d[:, 1] * math.sin(a)
    across = -d[:, 0] * math.sin(a) + d[:, 1] * math.cos(a)
    return np.asarray((np.abs(along) < size / 2) & (np.abs(across) < size / 2))


def read_patch(
    mesh: HexMesh,
    positions: Array,
    center: tuple[float, float],
    size: float,
    axis_deg: float,
    dual: bool,
) -> CaliperReading:
    """Caliper reading of one patch of the folded mesh (positions (n, 3) mm)."""
    rest = mesh.vertices
    verts = patch_vertices(mesh, center, size, axis_deg)
    mid_z = mesh.film_thickness_mm / 2
    mid = verts[np.isclose(rest[verts, 2], mid_z, atol=1e-9)]
    if mid.size == 0:  # a single film layer: use the bottom face
        mid = verts[np.isclose(rest[verts, 2], 0.0, atol=1e-9)]
    if mid.size == 0:  # the outline keeps none of the coupon's square
        return CaliperReading(math.nan, math.nan, math.nan)
    c = np.asarray(center, dtype=np.float64)
    a = math.radians(axis_deg)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    half = size / 2 - mesh.element_mm
    pts = positions[verts]

    def point(offset: Array) -> Array:
        return _near_mean(rest, positions, mid, c + offset, 1.01 * mesh.element_mm)

    if not dual:
        chord = _unit(point(half * v) - point(-half * v))
        along = point(half * u) - point(-half * u)
        along = _unit(along - np.dot(along, chord) * chord)
        normal = _unit(np.cross(along, chord))
        width = float(np.ptp(pts @ chord))
        depth = float(np.ptp(pts @ normal))
        return CaliperReading(depth / width if width else math.nan, depth, width)
    d1 = point(half * (u + v)) - point(-half * (u + v))
    d2 = point(half * (u - v)) - point(-half * (u - v))
    normal = _unit(np.cross(d1, d2))
    widths = [float(np.ptp(pts @ _unit(d - np.dot(d, normal) * normal))) for d in (d1, d2)]
    width = float(np.mean(widths))
    depth = float(np.ptp(pts @ normal))
    return CaliperReading(depth / width if width else math.nan, depth, width)


#: The arc reading's stations lie this far inside the patch's edges across the axis (mm): a
#: coupon's free ends curl as no patch inside a part does.
ARC_INSET_MM = 1.0


def arc_phi(curvature: float, length_mm: float, thickness_mm: float) -> float:
    """The caliper phi (CONTRACT) of a circular arc of ``curvature`` (1/mm) and ``length_mm``
    through a shell of ``thickness_mm``: (sagitta + thickness) / chord."""
    if curvature < 1e-9:
        return thickness_mm / length_mm
    r = 1.0 / curvature
    half = min(length_mm / (2.0 * r), math.pi - 1e-9)
    return (r * (1.0 - math.cos(half)) + thickness_mm) / (2.0 * r * math.sin(half))


def read_arc(
    mesh: HexMesh,
    positions: Array,
    center: tuple[float, float],
    size: float,
    axis_deg: float,
    thickness_mm: float,
) -> float:
    """The phi of the arc a one-axis patch bends as a whole: its mean curvature across the
    axis (the mid-surface averaged along the axis into one curve; the turning of its tangent
    between two stations :data:`ARC_INSET_MM` inside the patch's edges, over its length between
    them) read as :func:`arc_phi` over the patch's folded length.

    The caliper's depth (:func:`read_patch`) reads a bend gathered under a short bar deeper
    than the same turning spread evenly, and a coupon's free ends curl as no patch inside a
    part does; this is the figure the mapper's phi (an arc of the target) compares with.
    """
    rest = mesh.vertices
    t = mesh.film_thickness_mm
    h = mesh.element_mm
    bottom = np.flatnonzero(np.isclose(rest[:, 2], 0.0, atol=1e-9))
    top = np.flatnonzero(np.isclose(rest[:, 2], t, atol=1e-9))
    keys_b = np.round(rest[bottom, :2] / (h / 4)).astype(np.int64)
    keys_t = np.round(rest[top, :2] / (h / 4)).astype(np.int64)
    order = np.lexsort(keys_t.T[::-1])
    sorted_t = keys_t[order]
    pos = np.searchsorted(
        sorted_t.view([("x", np.int64), ("y", np.int64)]).ravel(),
        np.ascontiguousarray(keys_b).view([("x", np.int64), ("y", np.int64)]).ravel(),
    )
    pos = np.minimum(pos, len(order) - 1)
    paired = np.all(sorted_t[pos] == keys_b, axis=1)
    lo, hi = bottom[paired], top[order[pos[paired]]]
    a = math.radians(axis_deg)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    d = rest[lo, :2] - np.asarray(center)
    along, across = d @ u, d @ v
    inside = (np.abs(along) < size / 2) & (np.abs(across) < size / 2)
    if inside.sum() < 4:  # the outline keeps (almost) none of the coupon's square
        return math.nan
    # the mid-surface averaged along the axis: one point per h-wide station across it
    b_in = across[inside]
    which = np.floor((b_in - b_in.min()) / h + 0.5).astype(np.int64)
    n_st = int(which.max()) + 1
    counts = np.bincount(which, minlength=n_st).astype(np.float64)
    if n_st < 5 or np.any(counts == 0):
        return math.nan
    mids = 0.5 * (positions[lo[inside]] + positions[hi[inside]])
    # each station's point at along = 0 of a straight-line fit along the axis: at an oblique
    # axis a station's vertices lie unevenly along it, and their plain mean zigzags
    a_in = along[inside]

    def sums(values: Array) -> Array:
        return np.asarray(np.bincount(which, weights=values, minlength=n_st), dtype=np.float64)

    s_a, s_aa = sums(a_in), sums(a_in * a_in)
    det = counts * s_aa - s_a * s_a
    safe = np.where(np.abs(det) > 1e-12, det, 1.0)
    curve = np.stack(
        [
            np.where(
                np.abs(det) > 1e-12,
                (s_aa * sums(mids[:, i]) - s_a * sums(a_in * mids[:, i])) / safe,
                sums(mids[:, i]) / counts,
            )
            for i in range(3)
        ],
        axis=1,
    )
    b = np.bincount(which, weights=b_in, minlength=n_st) / counts
    # a patch the outline clips is read over the part of it the film keeps (as the mapper read
    # its target there)
    lo_end, hi_end = max(-size / 2, float(b[0])), min(size / 2, float(b[-1]))
    clipped = lo_end > -size / 2 + h or hi_end < size / 2 - h
    extent = hi_end - lo_end if clipped else size
    k_lo = int(np.searchsorted(b, lo_end + ARC_INSET_MM))
    k_hi = int(np.searchsorted(b, hi_end - ARC_INSET_MM, side="right")) - 1
    k_lo, k_hi = max(k_lo, 1), min(k_hi, n_st - 2)
    if k_hi - k_lo < 2:
        return math.nan
    t1 = _unit(curve[k_lo + 1] - curve[k_lo - 1])
    t2 = _unit(curve[k_hi + 1] - curve[k_hi - 1])
    turning = math.acos(float(np.clip(t1 @ t2, -1.0, 1.0)))
    length = float(np.linalg.norm(np.diff(curve[k_lo : k_hi + 1], axis=0), axis=1).sum())
    # the folded length of the patch across: its rest extent at the stations' shrink
    total = length * extent / float(b[k_hi] - b[k_lo])
    return arc_phi(turning / length, total, thickness_mm)

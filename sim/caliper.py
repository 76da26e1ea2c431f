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


def patch_vertices(mesh: HexMesh, center: tuple[float, float], size: float) -> NDArray[np.int64]:
    """Vertices of the elements whose column centre lies in the patch square."""
    h = mesh.element_mm
    cx = mesh.origin[0] + (mesh.column[:, 0] + 0.5) * h
    cy = mesh.origin[1] + (mesh.column[:, 1] + 0.5) * h
    inside = (np.abs(cx - center[0]) < size / 2) & (np.abs(cy - center[1]) < size / 2)
    return np.unique(mesh.hexes[inside].reshape(-1))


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
    verts = patch_vertices(mesh, center, size)
    mid_z = mesh.film_thickness_mm / 2
    mid = verts[np.isclose(rest[verts, 2], mid_z, atol=1e-9)]
    if mid.size == 0:  # a single film layer: use the bottom face
        mid = verts[np.isclose(rest[verts, 2], 0.0, atol=1e-9)]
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

"""Validation of a target surface, with a reason: an open, connected, manifold, orientable surface
with one boundary loop (disk topology) is accepted, after small repairs.

Repairs (each recorded in :attr:`TriSurface.notes`): duplicate vertices are merged, degenerate
triangles (zero area or a repeated vertex) removed, unreferenced vertices dropped, inconsistent
winding made consistent, and the whole surface turned so that its faces wind counter-clockwise
seen from +z on the xy projection (the film's +z side is then the side the normals point to).
Everything else is refused with a one-line :class:`ShrinkfoldError` naming what and where.
"""

from __future__ import annotations

from collections import deque
from typing import Final

import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import MM_PER_UNIT, TriSurface, face_areas

#: A surface whose largest extent is below this (mm) is too small to be a film part: likely units.
MIN_EXTENT_MM: Final = 1.0
#: A surface whose largest extent is above this (mm) is far beyond any printer's field (the 4K
#: profile's is 192 mm): likely units, and mapping it would lay out millions of patches.
MAX_EXTENT_MM: Final = 2000.0
#: Vertices closer than this fraction of the largest extent are merged.
MERGE_REL_TOL: Final = 1e-7
#: Triangles with area below this fraction of (largest extent)^2 are degenerate.
DEGENERATE_REL_AREA: Final = 1e-12
#: The xy projection must keep at least this fraction of the surface's area (else it stands up).
MIN_PROJECTED_FRACTION: Final = 0.05


def _fmt(p: NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{c:.1f}" for c in p) + ")"


def _units_hint(extent: float, units: str) -> str:
    for name in ("mm", "m", "cm", "in"):
        if name == units:
            continue
        scaled = extent * MM_PER_UNIT[name] / MM_PER_UNIT[units]
        if 5.0 <= scaled <= MAX_EXTENT_MM:
            spelled = {"m": "metres", "mm": "millimetres", "cm": "centimetres"}.get(name, "inches")
            return f"is the file in {spelled}? pass --units {name}"
    return "is it in the right units? pass --units"


def _edges(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """(3m, 2) directed half-edges of (m, 3) faces, in face order (edge k of face f at 3f + k)."""
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def validate_surface(surface: TriSurface, units: str = "mm") -> TriSurface:
    """Check and repair ``surface`` (vertices already in mm).

    Args:
        surface: the loaded surface.
        units: the units the file was read in (only for the "is the file in metres?" hint).

    Returns:
        The repaired surface, oriented with its projected winding counter-clockwise from +z.

    Raises:
        ShrinkfoldError: empty, NaN, out-of-range faces, too small, non-manifold, several
            components, closed, holes or handles, non-orientable, standing on edge.
    """
    src = surface.source
    V = np.asarray(surface.vertices, dtype=np.float64)
    F = np.asarray(surface.faces, dtype=np.int64)
    notes = list(surface.notes)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise ShrinkfoldError(f"{src}: no vertices: an empty or truncated file")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ShrinkfoldError(f"{src}: no triangles: an empty or truncated file")
    bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
    if len(bad):
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise ShrinkfoldError(f"{src}: NaN or infinite coordinate in vertex {bad[0]}{more}")
    out_of_range = np.flatnonzero(((F < 0) | (len(V) <= F)).any(axis=1))
    if len(out_of_range):
        f = out_of_range[0]
        raise ShrinkfoldError(
            f"{src}: face {f} references vertex {int(F[f].max())}, but there are only "
            f"{len(V)} vertices"
        )
    used = np.unique(F)
    extent = float(np.ptp(V[used], axis=0).max())
    if extent < MIN_EXTENT_MM:
        raise ShrinkfoldError(
            f"{src}: largest extent {extent:.3g} mm: {_units_hint(extent, units)}"
        )
    if extent > MAX_EXTENT_MM:
        raise ShrinkfoldError(
            f"{src}: largest extent {extent:.0f} mm, over the {MAX_EXTENT_MM:g} mm a film part "
            f"can have: {_units_hint(extent, units)}"
        )

    # Merge duplicate vertices (STL and CAD tessellations repeat them per triangle).
    q = np.round((V - V.min(axis=0)) / (MERGE_REL_TOL * extent)).astype(np.int64)
    _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if len(first) < len(V):
        V, F = V[first], inverse[F]
    # Degenerate triangles.
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    tiny = face_areas(V, F) < DEGENERATE_REL_AREA * extent * extent
    degenerate = repeated | tiny
    if degenerate.all():
        raise ShrinkfoldError(f"{src}: all {len(F)} triangles are degenerate (zero area)")
    if degenerate.any():
        notes.append(f"removed {int(degenerate.sum())} degenerate triangles")
        F = F[~degenerate]
    # Duplicate faces (same vertex set) make every edge non-manifold; remove them, say so.
    _, keep = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    if len(keep) < len(F):
        notes.append(f"removed {len(F) - len(keep)} duplicate triangles")
        F = F[np.sort(keep)]
    used, F = np.unique(F, return_inverse=True)
    F = F.reshape(-1, 3).astype(np.int64)
    V = V[used]

    # Manifold edges: each undirected edge in at most two faces.
    half = _edges(F)
    und = np.sort(half, axis=1)
    uniq, inv, counts = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    nm = np.flatnonzero(counts > 2)
    if len(nm):
        where = V[uniq[nm[0]]].mean(axis=0)
        raise ShrinkfoldError(
            f"{src}: {len(nm)} non-manifold edge{'s' if len(nm) > 1 else ''} (shared by more "
            f"than two triangles) near {_fmt(where)} mm"
        )
    # Components over shared edges.
    n_faces = len(F)
    face_of_half = np.arange(3 * n_faces) // 3
    order = np.argsort(inv, kind="stable")
    inv_sorted = inv[order]
    pair_start = np.flatnonzero(np.r_[True, inv_sorted[1:] != inv_sorted[:-1]])
    adjacency: list[list[int]] = [[] for _ in range(n_faces)]
    partner = np.full(3 * n_faces, -1, dtype=np.int64)
    for s in pair_start:
        if s + 1 < len(order) and inv_sorted[s + 1] == inv_sorted[s]:
            a, b = order[s], order[s + 1]
            partner[a], partner[b] = b, a
            fa, fb = face_of_half[a], face_of_half[b]
            adjacency[fa].append(int(fb))
            adjacency[fb].append(int(fa))
    # Breadth-first: components and consistent winding at once.
    comp = np.full(n_faces, -1, dtype=np.int64)
    flip = np.zeros(n_faces, dtype=bool)
    n_comp = 0
    flipped_any = False
    for seed in range(n_faces):
        if comp[seed] >= 0:
            continue
        comp[seed] = n_comp
        queue = deque([seed])
        while queue:
            f = queue.popleft()
            for k in range(3):
                h = 3 * f + k
                g_half = partner[h]
                if g_half < 0:
                    continue
                g = int(face_of_half[g_half])
                # consistent neighbours traverse the shared edge in opposite directions
                same_dir = bool((half[h] == half[g_half]).all())
                need_flip = bool(same_dir) ^ bool(flip[f])
                if comp[g] < 0:
                    comp[g] = n_comp
                    flip[g] = need_flip
                    flipped_any |= need_flip
                    queue.append(g)
                elif flip[g] != need_flip:
                    where = V[half[h]].mean(axis=0)
                    raise ShrinkfoldError(
                        f"{src}: non-orientable surface (a Moebius band) near {_fmt(where)} mm"
                    )
        n_comp += 1
    if n_comp > 1:
        sizes = np.bincount(comp)
        raise ShrinkfoldError(
            f"{src}: {n_comp} components (triangle counts "
            f"{', '.join(str(s) for s in sorted(sizes, reverse=True)[:5])}"
            f"{', ...' if n_comp > 5 else ''}); a film part is one connected surface"
        )
    if flipped_any:
        notes.append(f"made the winding of {int(flip.sum())} triangles consistent")
        F[flip] = F[flip][:, ::-1]
        half = _edges(F)

    # Boundary: half-edges without partner; each boundary vertex on exactly one loop once.
    bmask = partner < 0
    if not bmask.any():
        raise ShrinkfoldError(
            f"{src}: closed surface: no boundary to flatten (give an open surface, e.g. cut "
            f"it or export one face)"
        )
    bhalf = half[bmask]
    starts, nexts = bhalf[:, 0], bhalf[:, 1]
    if len(np.unique(starts)) < len(starts):
        vals, cnt = np.unique(starts, return_counts=True)
        where = V[vals[cnt > 1][0]]
        raise ShrinkfoldError(
            f"{src}: non-manifold vertex (two sheets touching at a point) near {_fmt(where)} mm"
        )
    succ = dict(zip(starts.tolist(), nexts.tolist(), strict=True))
    seen: set[int] = set()
    loops = []
    for s in starts.tolist():
        if s in seen:
            continue
        loop = [s]
        seen.add(s)
        v = succ[s]
        while v != s:
            loop.append(v)
            seen.add(v)
            v = succ[v]
        loops.append(loop)
    if len(loops) > 1:
        loops.sort(key=len, reverse=True)
        where = V[loops[1]].mean(axis=0)
        raise ShrinkfoldError(
            f"{src}: {len(loops)} boundary loops: the surface has {len(loops) - 1} hole"
            f"{'s' if len(loops) > 2 else ''} (the first near {_fmt(where)} mm); shrinkfold "
            f"flattens disk-like surfaces with one boundary loop"
        )
    euler = len(V) - len(uniq) + len(F)
    if euler != 1:
        genus = (1 - euler) // 2
        raise ShrinkfoldError(
            f"{src}: the surface has {genus} handle{'s' if genus != 1 else ''} (Euler "
            f"characteristic {euler}, a disk has 1); cut it to a disk"
        )
    # Orientation: normals toward +z on the xy projection.
    tri = V[F]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    projected = 0.5 * float((e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())
    area = float(face_areas(V, F).sum())
    if abs(projected) < MIN_PROJECTED_FRACTION * area:
        raise ShrinkfoldError(
            f"{src}: the surface stands on edge: its xy projection covers "
            f"{abs(projected):.1f} of its {area:.1f} mm^2; lay it down so the film lies in the "
            f"xy-plane"
        )
    if projected < 0:
        F = F[:, ::-1].copy()
        notes.append("reversed the winding so the normals face +z")
    return TriSurface(V, np.ascontiguousarray(F, dtype=np.int64), src, tuple(notes))


def boundary_loop(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """The one boundary loop of a validated disk, (k,) int64 vertex indices in winding order."""
    half = _edges(faces)
    und = np.sort(half, axis=1)
    _, inv, counts = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    bhalf = half[counts[inv.ravel()] == 1]
    succ = dict(zip(bhalf[:, 0].tolist(), bhalf[:, 1].tolist(), strict=True))
    start = int(bhalf[0, 0])
    loop = [start]
    v = succ[start]
    while v != start:
        loop.append(v)
        v = succ[v]
    return np.asarray(loop, dtype=np.int64)

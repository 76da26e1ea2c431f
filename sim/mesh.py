"""The hexahedral mesh of a flat part, built from the 2D layout the CAD and the masks read.

Columns of square cells of edge ``h`` cover the film's bounding box; a column exists where its
centre lies on the film, and carries ``film_layers`` film hexes through the film thickness plus one
resin hex on each side whose resin polygon contains the column centre (CONTRACT benchmark rule: an
element counts as covered when its centre lies in a bar). Vertices are shared between neighbours.

Hex vertex order: the bottom face counter-clockwise (x0y0, x1y0, x1y1, x0y1) then the top face in
the same order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, Literal

import manifold3d as mf
import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import Layout, Polygon, cross_section, ring_area

FILM: Final = 0
RESIN_TOP: Final = 1
RESIN_BOTTOM: Final = 2

#: Offsets of the 8 hex corners in (i, j, k) cell units.
CORNERS: Final = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    dtype=np.int64,
)


@dataclass(frozen=True)
class HexMesh:
    """A hex mesh in the CONTRACT frame (mm).

    Attributes:
        vertices: (n, 3) float64 rest positions, mm.
        hexes: (m, 8) int64 vertex indices.
        kind: (m,) int8, FILM / RESIN_TOP / RESIN_BOTTOM.
        zeta: (m, 2) float64, the element's bottom and top height as a fraction of the film
            thickness (0 = film bottom, 1 = film top; resin elements lie outside [0, 1]).
        column: (m, 2) int64 cell indices (ix, iy) of the element's column.
        element_mm: cell edge h, mm.
        origin: (x0, y0) of cell (0, 0), mm.
        film_thickness_mm: t, mm.
        fill: (m,) float64, the share of each element's column its resin polygon covers (1 for
            film elements; 1 for every covered resin element under the ``centre`` rule).
    """

    vertices: NDArray[np.float64]
    hexes: NDArray[np.int64]
    kind: NDArray[np.int8]
    zeta: NDArray[np.float64]
    column: NDArray[np.int64]
    element_mm: float
    origin: tuple[float, float]
    film_thickness_mm: float
    fill: NDArray[np.float64] | None = None

    @property
    def fills(self) -> NDArray[np.float64]:
        """(m,) :attr:`fill`, ones when the mesh was built with the centre rule."""
        return self.fill if self.fill is not None else np.ones(self.n_elements)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.hexes.shape[0])

    def film_surface_vertices(self, top: bool) -> NDArray[np.int64]:
        """Indices of the vertices on the film's top (or bottom) face."""
        zt = self.film_thickness_mm
        z = self.vertices[:, 2]
        return np.flatnonzero(np.isclose(z, zt if top else 0.0, atol=1e-9))


def cells_inside(
    polygons: Sequence[Polygon], xs: NDArray[np.float64], ys: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Which points of the grid ``xs`` x ``ys`` lie inside the polygons (even-odd, holes work).

    Returns a (len(ys), len(xs)) bool array. Scanline: each edge toggles the parity of the
    points to the right of its crossing in every row it spans.
    """
    nx, ny = len(xs), len(ys)
    toggles = np.zeros((ny, nx + 1), dtype=np.int32)
    for poly in polygons:
        for ring in poly.rings():
            a, b = ring, np.roll(ring, -1, axis=0)
            for (x0, y0), (x1, y1) in zip(a, b, strict=True):
                if y0 == y1:
                    continue
                lo, hi = (y0, y1) if y0 < y1 else (y1, y0)
                rows = np.flatnonzero((ys >= lo) & (ys < hi))
                if rows.size == 0:
                    continue
                xc = x0 + (ys[rows] - y0) * (x1 - x0) / (y1 - y0)
                idx = np.searchsorted(xs, xc, side="right")
                np.add.at(toggles, (rows, idx), 1)
    return (np.cumsum(toggles[:, :nx], axis=1) % 2).astype(bool)


#: Face-connected groups of fewer cells than this are left out of the mesh (see below).
MIN_COMPONENT_CELLS: Final = 4


def _face_connected(film: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``film`` without the cells that hang on the rest by an edge or a corner only.

    Where a slanted outline is turned into cells, the staircase leaves cells that touch the
    body only diagonally: hexes sharing an edge form a hinge, so such a cell flaps freely and
    sets the fold's maximum distance to the target alone. Groups of fewer than
    :data:`MIN_COMPONENT_CELLS` face-connected cells are dropped.
    """
    from scipy import ndimage

    labels, count = ndimage.label(film)  # default structure: 4-connected (faces)
    if count == 0:
        return film
    sizes = np.bincount(labels.reshape(-1), minlength=count + 1)
    keep = sizes >= MIN_COMPONENT_CELLS
    keep[0] = False
    return np.asarray(keep[labels], dtype=bool)


def _cells_near(polygons: Sequence[Polygon], reach_mm: float, cell_mm: float) -> float:
    """An upper bound on the cells of edge ``cell_mm`` within ``reach_mm`` of ``polygons``: the
    area of each outer ring grown by the reach (A + P r + pi r^2, an upper bound for any simple
    ring), over the cell area. Holes are ignored (an upper bound still)."""
    total = 0.0
    for polygon in polygons:
        ring = polygon.outer
        perimeter = float(np.linalg.norm(np.diff(ring, axis=0, append=ring[:1]), axis=1).sum())
        area = abs(ring_area(ring))
        total += area + perimeter * reach_mm + math.pi * reach_mm**2
    return total / cell_mm**2


def estimate_size(layout: Layout, element_mm: float, film_layers: int) -> tuple[int, int]:
    """(vertices, elements) upper estimate before building, to refuse what cannot fit.

    From the areas and perimeters of the film and the resin, so a part's resin-free film and
    one-sided bars are not counted as resin on both sides (the box bound overcounted the
    benchmark film 1.7x): every column whose cell touches a polygon lies within h sqrt 2 of it.
    """
    h = element_mm
    x0, y0, x1, y1 = layout.bounds()
    box = math.ceil((x1 - x0) / h) * math.ceil((y1 - y0) / h)
    reach = h * math.sqrt(2.0)
    columns = min(box, math.ceil(_cells_near(layout.pieces, reach, h)))
    resin = 0
    for side in ("top", "bottom"):
        polygons = [p for r in layout.resin[side] for p in r.polygons]
        resin += min(columns, math.ceil(_cells_near(polygons, reach, h)))
    # vertex columns: the cell corners, within one more cell of the film
    corner_columns = min((box + 1) * 2, math.ceil(_cells_near(layout.pieces, 2 * reach, h)))
    return (corner_columns * (film_layers + 3), columns * film_layers + resin)


#: Sub-samples per cell edge for the ``area`` coverage rule.
COVERAGE_SAMPLES: Final = 4

Coverage = Literal["area", "centre", "exact"]
#: Shares under this are dropped by the ``exact`` rule (slivers of a cell a polygon grazes).
EXACT_SHARE_FLOOR: Final = 1e-6


def covered_share(
    polygons: Sequence[Polygon],
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    h: tuple[float, float],
    samples: int = COVERAGE_SAMPLES,
) -> NDArray[np.float64]:
    """(len(ys), len(xs)) share of each cell (centres xs, ys; edges h) inside the polygons,
    from ``samples``^2 sub-cell centres."""
    n = samples
    offsets = (np.arange(n) + 0.5) / n - 0.5
    fx = (xs[:, None] + offsets[None, :] * h[0]).reshape(-1)
    fy = (ys[:, None] + offsets[None, :] * h[1]).reshape(-1)
    fine = cells_inside(polygons, fx, fy).astype(np.float64)
    share: NDArray[np.float64] = fine.reshape(len(ys), n, len(xs), n).mean(axis=(1, 3))
    return share


def exact_share(
    polygons: Sequence[Polygon],
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    h: tuple[float, float],
) -> NDArray[np.float64]:
    """(len(ys), len(xs)) share of each cell (centres xs, ys; edges h, mm) inside the polygons,
    from the exact area of their intersection: continuous in the polygons' vertices, which a
    sampled share (:func:`covered_share`) is not (it moves only when an edge crosses a sample
    row), so finite differences of it are derivatives at any step."""
    share = np.zeros((len(ys), len(xs)))
    resin = cross_section(polygons)
    if resin.is_empty():
        return share
    cell = mf.CrossSection.square((h[0], h[1]), center=True)
    lo, hi = float(np.min(xs)), float(np.max(xs))  # the strip spans every cell, any order
    row = mf.CrossSection.square((hi - lo + h[0], h[1]), center=True)
    mid_x = (lo + hi) / 2
    for j, y in enumerate(ys):
        strip = resin ^ row.translate((mid_x, float(y)))  # one row first: cells see less
        if strip.is_empty():
            continue
        for i, x in enumerate(xs):
            share[j, i] = (strip ^ cell.translate((float(x), float(y)))).area()
    return share / (h[0] * h[1])


def build_mesh(
    layout: Layout, element_mm: float = 0.5, film_layers: int = 2, coverage: Coverage = "area"
) -> HexMesh:
    """Hex mesh of ``layout`` with cells of edge ``element_mm`` (mm).

    ``coverage``: ``area`` (default) gives a resin element to every column its resin touches,
    weighted by the covered share (:attr:`HexMesh.fill`), so the fold varies continuously with
    a feature's width and position; ``centre`` is CONTRACT's benchmark rule (an element is
    covered when its centre lies in a bar, fully); ``exact`` weights by the exact covered
    area (:func:`exact_share`), the model whose derivatives sim/sensitivity.py computes (the
    ``area`` rule's shares, 4 x 4 samples a cell, move in steps as an edge crosses a row).

    Raises:
        ShrinkfoldError: an element edge that cannot resolve the narrowest bar.
    """
    if not element_mm > 0:
        raise ShrinkfoldError(f"--element-mm {element_mm:g}: must be > 0")
    x0, y0, x1, y1 = layout.bounds()
    nx = max(1, round((x1 - x0) / element_mm))
    ny = max(1, round((y1 - y0) / element_mm))
    hx, hy = (x1 - x0) / nx, (y1 - y0) / ny
    xs = np.asarray(x0 + (np.arange(nx) + 0.5) * hx, dtype=np.float64)
    ys = np.asarray(y0 + (np.arange(ny) + 0.5) * hy, dtype=np.float64)
    film = _face_connected(cells_inside(layout.pieces, xs, ys))
    if not film.any():
        raise ShrinkfoldError(
            f"simulation: element edge {element_mm:g} mm is too coarse for the "
            f"{x1 - x0:.3g} x {y1 - y0:.3g} mm film: no element's centre lies on it "
            f"(use a finer --element-mm)"
        )
    share: dict[str, NDArray[np.float64]] = {}
    for side in ("top", "bottom"):
        polygons = [p for r in layout.resin[side] for p in r.polygons]
        if coverage == "exact":
            exact = exact_share(polygons, xs, ys, (hx, hy))
            share[side] = np.where(exact < EXACT_SHARE_FLOOR, 0.0, exact) * film
        elif coverage == "area":
            share[side] = covered_share(polygons, xs, ys, (hx, hy)) * film
        else:
            share[side] = (cells_inside(polygons, xs, ys) & film).astype(np.float64)
    covered = {side: share[side] > 0 for side in share}
    narrow = narrowest_feature(layout)
    if narrow is not None and element_mm > narrow[0] + 2e-3:
        width, side, patch = narrow
        raise ShrinkfoldError(
            f"simulation: element edge {element_mm:g} mm is larger than the {width:.3f} mm "
            f"{side} resin feature of patch ({patch[0]}, {patch[1]}); the largest edge that "
            f"resolves it is {math.floor(width * 1000) / 1000:g} mm (--element-mm)"
        )
    t = layout.thickness("film")
    r_top, r_bot = layout.thickness("top"), layout.thickness("bottom")
    # z levels: [-r_bot, 0, t/n, ..., t, t + r_top]; k index 0 is the bottom resin's base
    z_levels = np.concatenate([[-r_bot], np.linspace(0.0, t, film_layers + 1), [t + r_top]])
    iy, ix = np.nonzero(film)
    columns = np.stack([ix, iy], axis=1).astype(np.int64)
    elems: list[NDArray[np.int64]] = []
    kinds: list[NDArray[np.int8]] = []
    zetas: list[NDArray[np.float64]] = []
    cols: list[NDArray[np.int64]] = []
    fills: list[NDArray[np.float64]] = []

    def add(mask: NDArray[np.bool_], k: int, kind: int, weight: NDArray[np.float64]) -> None:
        c = columns[mask]
        if not len(c):
            return
        fills.append(weight[mask])
        ijk = np.concatenate([c, np.full((len(c), 1), k)], axis=1)
        elems.append(ijk[:, None, :] + CORNERS[None, :, :])
        kinds.append(np.full(len(c), kind, dtype=np.int8))
        zetas.append(np.tile([(z_levels[k] / t), (z_levels[k + 1] / t)], (len(c), 1)))
        cols.append(c)

    all_cols = np.ones(len(columns), dtype=bool)
    add(covered["bottom"][iy, ix], 0, RESIN_BOTTOM, share["bottom"][iy, ix])
    for layer in range(film_layers):
        add(all_cols, 1 + layer, FILM, np.ones(len(columns)))
    add(covered["top"][iy, ix], film_layers + 1, RESIN_TOP, share["top"][iy, ix])
    ijk_all = np.concatenate(elems)  # (m, 8, 3)
    key = (ijk_all[..., 0] * (ny + 1) + ijk_all[..., 1]) * len(z_levels) + ijk_all[..., 2]
    used, inverse = np.unique(key.reshape(-1), return_inverse=True)
    k_idx = used % len(z_levels)
    ij = used // len(z_levels)
    vx, vy = ij // (ny + 1), ij % (ny + 1)
    vertices = np.stack([x0 + vx * hx, y0 + vy * hy, z_levels[k_idx]], axis=1)
    return HexMesh(
        vertices=vertices.astype(np.float64),
        hexes=inverse.reshape(-1, 8).astype(np.int64),
        kind=np.concatenate(kinds),
        zeta=np.concatenate(zetas),
        column=np.concatenate(cols),
        element_mm=float(element_mm),
        origin=(x0, y0),
        film_thickness_mm=t,
        fill=np.concatenate(fills).astype(np.float64),
    )


def narrowest_feature(layout: Layout) -> tuple[float, str, tuple[int, int]] | None:
    """(width mm, side, patch) of the narrowest resin feature: twice its largest inscribed
    offset, found by bisection on inward offsets (1 um resolution). None without resin."""
    import manifold3d as mf

    best: tuple[float, str, tuple[int, int]] | None = None
    for side in ("top", "bottom"):
        for region in layout.resin[side]:
            for poly in region.polygons:
                cs = cross_section([poly])
                lo, hi = 0.0, float(min(poly.outer.max(axis=0) - poly.outer.min(axis=0))) / 2
                while hi - lo > 5e-4:
                    mid = (lo + hi) / 2
                    if cs.offset(-mid, mf.JoinType.Miter, 2.0).is_empty():
                        hi = mid
                    else:
                        lo = mid
                width = 2 * lo
                if best is None or width < best[0]:
                    best = (width, side, region.patch)
    return best

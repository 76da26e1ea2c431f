"""Sensitivities of the fold to each patch's pattern, through the prefactored solver.

At a converged fold x* the gradient G(x, w) = sum_e w_e S_e^T r_e vanishes, r_e = M x_e - T_e R_e^T
plus the area term's part (G is half of dE/dx; the rotations' and the area projections' own
derivatives drop out because each is optimal; the area weight is proportional to w_e). A pattern
parameter psi_p moves the weights w_e of the resin elements its patch covers (their covered share,
``HexMesh.fill``), so by the implicit function theorem

    dx*/dpsi_p = -H^-1 dG/dpsi_p,   dG/dpsi_p = sum_e (dw_e/dpsi_p) S_e^T r_e,

one solve with the projected Hessian per patch (:mod:`shrinkfold.sim.hessian`, factorised once
at x*), no extra fold. dw_e/dpsi_p is geometry only: the patch's pattern at psi_p + delta
against psi_p, re-sampled on the mesh's own cells. Elements the change would add (a bar widening
into a cell it did not touch) are not in the mesh and are missed: the derivative is one-sided at
cell boundaries, as a finite difference on the mesh would be too.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.mesh import (
    FILM,
    RESIN_BOTTOM,
    RESIN_TOP,
    HexMesh,
    covered_share,
)
from shrinkfold.sim.solver import ShapeMatchingSolver

from shrinkfold.codes import Codes, Patch
from shrinkfold.layout import Polygon, film_section, patch_clamp, patch_pattern, polygons_of

Array = NDArray[np.float64]
Key = tuple[int, int]

#: Step in the requested phi for the geometric derivative of the covered shares.
FILL_STEP: float = 0.003
#: The two resin sides, in the order the clamp's derivative lists their elements.
SIDES = ("bottom", "top")


def cell_edges(mesh: HexMesh) -> tuple[float, float]:
    """(hx, hy) of the mesh's cells, mm."""
    e = mesh.vertices[mesh.hexes[:, 6]] - mesh.vertices[mesh.hexes[:, 0]]
    return float(np.median(e[:, 0])), float(np.median(e[:, 1]))


def _signature(patch: Patch) -> tuple[object, ...]:
    """What must not change for a finite difference to be a derivative: the pattern family."""
    p = patch.pattern
    if p is None:
        return ()
    # the clamp's edge too: attach_clamps may move it between psi and psi + step
    return (p.kind, p.side, p.count, p.dashes is None, tuple(sorted(p.params)), p.clamp_mm)


def patch_shares(mesh: HexMesh, codes: Codes, key: Key) -> tuple[NDArray[np.int64], Array]:
    """(elements, share): the resin elements of patch ``key``'s side in its square and the
    share of each one's cell the patch's (clipped) pattern covers, its two-sided clamp
    included (on this side the mesh's fill is their union)."""
    patch = codes.patch(*key)
    if patch.pattern is None or patch.pattern.kind == "none":
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    return side_shares(mesh, codes, key, patch.pattern.side or "top")


def _side_resin(codes: Codes, key: Key, side: str) -> tuple[Polygon, ...]:
    """Patch ``key``'s resin on ``side``: its two-sided clamp, with its pattern where the
    pattern is on that side (clipped to the film)."""
    patch = codes.patch(*key)
    L = codes.patch_size_mm
    film = film_section(codes)
    resin = patch_clamp(patch, L, film)
    pattern = patch.pattern
    if pattern is not None and pattern.kind != "none" and pattern.side == side:
        resin = patch_pattern(patch, L, film) + resin
    return polygons_of(resin)


def side_shares(
    mesh: HexMesh, codes: Codes, key: Key, side: str
) -> tuple[NDArray[np.int64], Array]:
    """(elements, share): the resin elements on ``side`` (``"top"`` / ``"bottom"``) in patch
    ``key``'s square and the share of each one's cell its resin there covers: the two-sided
    clamp, with the pattern where the pattern is on that side (the mesh's own sampling)."""
    kind = RESIN_BOTTOM if side == "bottom" else RESIN_TOP
    hx, hy = cell_edges(mesh)
    x0, y0 = mesh.origin
    elements = np.flatnonzero((mesh.kind == kind) & _in_square(mesh, codes, key, mesh.column))
    if not len(elements):
        return elements, np.zeros(0)
    polygons = _side_resin(codes, key, side)
    cols = mesh.column[elements]
    ix = np.unique(cols[:, 0])
    iy = np.unique(cols[:, 1])
    xs = np.asarray(x0 + (ix + 0.5) * hx, dtype=np.float64)
    ys = np.asarray(y0 + (iy + 0.5) * hy, dtype=np.float64)
    grid = covered_share(polygons, xs, ys, (hx, hy))
    share = grid[np.searchsorted(iy, cols[:, 1]), np.searchsorted(ix, cols[:, 0])]
    return elements, np.asarray(share, dtype=np.float64)


def _weight_rate(
    weights: Array, fills: Array, elements: NDArray[np.int64], share_rate: Array
) -> Array:
    """dw/dp of ``elements`` from the rate of their covered share: w_e = volume x stiffness x
    fill, so dw/dp = w_e / fill_e x dshare/dp."""
    safe = np.where(fills[elements] > 0, fills[elements], 1.0)
    return np.asarray(weights[elements] / safe * share_rate)


def weight_derivatives(
    mesh: HexMesh,
    weights: Array,
    codes_at: Callable[[Array], Codes],
    psi: Array,
    keys: Sequence[Key],
) -> list[tuple[NDArray[np.int64], Array]]:
    """Per tunable patch: (elements, dw/dpsi) of the resin elements its pattern covers.

    Args:
        mesh: the folded part's mesh (its fills are the shares at ``psi``).
        weights: (m,) the model's weights (resin: volume x stiffness x fill).
        codes_at: psi -> the codes with each patch's pattern chosen for it.
        psi: (P,) the requested phi of every tunable patch.
        keys: the P patches.
    """
    base = codes_at(psi)
    fills = mesh.fills
    out = []
    for p, key in enumerate(keys):
        elements, share0 = patch_shares(mesh, base, key)
        derivative = np.zeros(len(elements))
        for step in (FILL_STEP, -FILL_STEP):  # forward, else backward: stay in the family
            moved = psi.copy()
            moved[p] += step
            codes = codes_at(moved)
            if _signature(codes.patch(*key)) != _signature(base.patch(*key)):
                continue
            _, share = patch_shares(mesh, codes, key)
            derivative = (share - share0) / step
            break
        out.append((elements, _weight_rate(weights, fills, elements, derivative)))
    return out


#: Share samples per cell edge for a clamp's derivative, and its step in rows of them (each
#: side of the square moves by that many rows). A sampled share changes only when a side
#: crosses a row: with the mesh's 4 samples a 0.1 mm step read 0 at 31 of 40 edges and 2.5x
#: the area's rate at the other 9. 32 samples and 4 rows: a side moves 0.0625 mm at 0.5 mm
#: cells (an edge step of 0.125 mm, which attach_clamps' 0.001 mm rounding keeps exact).
CLAMP_SAMPLES: int = 32
CLAMP_STEP_ROWS: int = 4


def _in_square(mesh: HexMesh, codes: Codes, key: Key, cols: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Which cell columns ``cols`` (c, 2) have their centres in patch ``key``'s square."""
    patch = codes.patch(*key)
    half = codes.patch_size_mm / 2
    hx, hy = cell_edges(mesh)
    x0, y0 = mesh.origin
    cx, cy = x0 + (cols[:, 0] + 0.5) * hx, y0 + (cols[:, 1] + 0.5) * hy
    return np.asarray(
        (np.abs(cx - patch.center_mm[0]) < half) & (np.abs(cy - patch.center_mm[1]) < half)
    )


def _square_columns(mesh: HexMesh, codes: Codes, key: Key) -> NDArray[np.int64]:
    """(c, 2) the film's cell columns (ix, iy) whose centres lie in patch ``key``'s square."""
    cols = np.unique(mesh.column[mesh.kind == FILM], axis=0)
    return np.asarray(cols[_in_square(mesh, codes, key, cols)], dtype=np.int64)


def _column_shares(
    mesh: HexMesh, codes: Codes, key: Key, side: str, cols: NDArray[np.int64]
) -> Array:
    """(c,) share of each cell column ``cols`` that patch ``key``'s resin on ``side`` covers
    (its clamp, with its pattern where the pattern is on that side), CLAMP_SAMPLES a side."""
    hx, hy = cell_edges(mesh)
    x0, y0 = mesh.origin
    ix, iy = np.unique(cols[:, 0]), np.unique(cols[:, 1])
    xs = np.asarray(x0 + (ix + 0.5) * hx, dtype=np.float64)
    ys = np.asarray(y0 + (iy + 0.5) * hy, dtype=np.float64)
    grid = covered_share(_side_resin(codes, key, side), xs, ys, (hx, hy), CLAMP_SAMPLES)
    return np.asarray(grid[np.searchsorted(iy, cols[:, 1]), np.searchsorted(ix, cols[:, 0])])


def clamp_weight_derivatives(
    mesh: HexMesh,
    weights: Array,
    codes_at: Callable[[Array], Codes],
    edges: Array,
    keys: Sequence[Key],
) -> list[tuple[NDArray[np.int64], Array]]:
    """Per clamped patch: (elements, dw/dedge) of the resin elements of both sides in its
    square, per mm of its two-sided clamp's edge.

    The rate of each cell's covered share is the central difference over a step that moves each
    side of the square by CLAMP_STEP_ROWS rows of CLAMP_SAMPLES share samples (one-sided where
    the other way changes the pattern or loses the clamp; zero where neither way moves the
    clamp), over every cell of the square: a cell the resin barely touches has no resin
    element (the mesh's fills take COVERAGE_SAMPLES), and its rate goes to the nearest cell
    that has one, so the covered area's rate is kept whatever the edge's phase to the cells.

    Args:
        mesh: the folded part's mesh (its fills are the shares at ``edges``).
        weights: (m,) the model's weights.
        codes_at: edges -> the codes with each clamp fitted to its requested edge
            (:func:`~shrinkfold.layout.attach_clamps` may move it; the step is the edge it
            really moved by).
        edges: (Q,) requested clamp edges, mm.
        keys: the Q patches.
    """
    from scipy.spatial import cKDTree

    base = codes_at(edges)
    fills = mesh.fills
    step = 2 * CLAMP_STEP_ROWS * min(cell_edges(mesh)) / CLAMP_SAMPLES
    out = []
    for q, key in enumerate(keys):
        before = base.patch(*key).pattern
        cols = _square_columns(mesh, base, key)
        moves: list[tuple[float, Codes]] = []
        for sign in (1.0, -1.0):
            moved = edges.copy()
            moved[q] += sign * step
            codes = codes_at(moved)
            after = codes.patch(*key).pattern
            if before is None or after is None or before.kind != after.kind:
                continue
            if not before.clamp_mm or not after.clamp_mm:
                continue
            if abs(after.clamp_mm - before.clamp_mm) > 1e-9:
                moves.append((after.clamp_mm - before.clamp_mm, codes))
        if len(moves) == 1:  # one-sided: the base is the other point
            moves.append((0.0, base))
        all_elements: list[NDArray[np.int64]] = []
        all_rates: list[Array] = []
        for side in SIDES:
            elements, _ = side_shares(mesh, base, key, side)
            if not len(elements):
                continue
            rate = np.zeros(len(elements))
            if len(moves) == 2 and len(cols):
                (a, codes_a), (b, codes_b) = moves
                cell_rate = (
                    _column_shares(mesh, codes_a, key, side, cols)
                    - _column_shares(mesh, codes_b, key, side, cols)
                ) / (a - b)
                live = np.flatnonzero(cell_rate)
                # each cell's rate to the resin element of its column, or the nearest one's
                _, nearest = cKDTree(mesh.column[elements]).query(cols[live])
                np.add.at(rate, nearest, cell_rate[live])
            all_elements.append(elements)
            all_rates.append(rate)
        elements = np.concatenate(all_elements) if all_elements else np.zeros(0, np.int64)
        rate = np.concatenate(all_rates) if all_rates else np.zeros(0)
        out.append((elements, _weight_rate(weights, fills, elements, rate)))
    return out


def fold_sensitivities(
    solver: ShapeMatchingSolver,
    positions: Array,
    dweights: Sequence[tuple[NDArray[np.int64], Array]],
) -> Array:
    """(P, n, 3) dx*/dp of every vertex for each parameter p whose weight derivatives are in
    ``dweights`` (mm per unit of p: per unit phi, per mm of a clamp's edge), at the converged
    ``positions``.

    The exact Hessian (the projected one changes compressed resin elements enough to make the
    derivatives several times off); where the fold is not a stable minimum it is indefinite,
    and the projected one stands in."""
    from sksparse.cholmod import CholmodNotPositiveDefiniteError

    try:
        inverse = solver.hessian_inverse(positions, project=False)
    except CholmodNotPositiveDefiniteError:
        inverse = solver.hessian_inverse(positions)
    residual = solver.residual_corners(positions)  # (m, 8, 3)
    out = np.zeros((len(dweights), *positions.shape))
    for p, (elements, dw) in enumerate(dweights):
        if not len(elements) or not np.any(dw):
            continue
        dG = solver.scatter_corners(residual[elements] * dw[:, None, None], elements)
        out[p] = -inverse(dG)
    return out

"""Sensitivities of the fold to each patch's pattern, through the prefactored solver.

At a converged fold x* the gradient G(x, w) = sum_e w_e S_e^T r_e vanishes, r_e = M x_e - T_e R_e^T
plus the area term's part (G is half of dE/dx; the rotations' and the area projections' own
derivatives drop out because each is optimal; the area weight is proportional to w_e). A pattern
parameter psi_p moves the weights w_e of the resin elements its patch covers (their covered share,
``HexMesh.fill``), so by the implicit function theorem

    dx*/dpsi_p = -H^-1 dG/dpsi_p,   dG/dpsi_p = sum_e (dw_e/dpsi_p) S_e^T r_e,

one solve with the exact Hessian per patch (:mod:`shrinkfold.sim.hessian`, factorised once at
x*; the projected one where the exact one is indefinite), no extra fold. dw_e/dpsi_p is
geometry only: the central difference of each cell's exact covered area between the patch's
pattern at psi_p + delta and psi_p - delta. The mesh's
fills are sampled (so the model itself moves in small stairs); the derivative follows the area
they sample. A cell the change would add (a bar widening into a cell it did not touch) has no
resin element, and its rate goes to the nearest one that exists.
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
    exact_share,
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


def _side_elements(mesh: HexMesh, codes: Codes, key: Key, side: str) -> NDArray[np.int64]:
    """The resin elements on ``side`` (``"top"`` / ``"bottom"``) in patch ``key``'s square."""
    kind = RESIN_BOTTOM if side == "bottom" else RESIN_TOP
    return np.flatnonzero((mesh.kind == kind) & _in_square(mesh, codes, key, mesh.column))


def _cell_shares(
    mesh: HexMesh,
    polygons: Sequence[Polygon],
    cols: NDArray[np.int64],
    share: Callable[..., Array] = covered_share,
) -> Array:
    """(c,) share of each cell column ``cols`` (c, 2) the polygons cover, by ``share`` on the
    grid of the columns' rows and columns (the mesh's sampling by default, or exact_share)."""
    hx, hy = cell_edges(mesh)
    x0, y0 = mesh.origin
    ix, iy = np.unique(cols[:, 0]), np.unique(cols[:, 1])
    xs = np.asarray(x0 + (ix + 0.5) * hx, dtype=np.float64)
    ys = np.asarray(y0 + (iy + 0.5) * hy, dtype=np.float64)
    grid = share(polygons, xs, ys, (hx, hy))
    return np.asarray(grid[np.searchsorted(iy, cols[:, 1]), np.searchsorted(ix, cols[:, 0])])


def side_shares(
    mesh: HexMesh, codes: Codes, key: Key, side: str
) -> tuple[NDArray[np.int64], Array]:
    """(elements, share): the resin elements on ``side`` (``"top"`` / ``"bottom"``) in patch
    ``key``'s square and the share of each one's cell its resin there covers: the two-sided
    clamp, with the pattern where the pattern is on that side (the mesh's own sampling)."""
    elements = _side_elements(mesh, codes, key, side)
    if not len(elements):
        return elements, np.zeros(0)
    return elements, _cell_shares(mesh, _side_resin(codes, key, side), mesh.column[elements])


def _weight_rate(
    weights: Array, fills: Array, elements: NDArray[np.int64], share_rate: Array
) -> Array:
    """dw/dp of ``elements`` from the rate of their covered share: w_e = volume x stiffness x
    fill, so dw/dp = w_e / fill_e x dshare/dp."""
    safe = np.where(fills[elements] > 0, fills[elements], 1.0)
    return np.asarray(weights[elements] / safe * share_rate)


def _square_columns(mesh: HexMesh, codes: Codes, key: Key) -> NDArray[np.int64]:
    """(c, 2) the film's cell columns (ix, iy) whose centres lie in patch ``key``'s square."""
    cols = np.unique(mesh.column[mesh.kind == FILM], axis=0)
    return np.asarray(cols[_in_square(mesh, codes, key, cols)], dtype=np.int64)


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


#: A parameter's value and the codes the patch's pattern has there.
Point = tuple[float, Codes]


def _side_weight_rates(
    mesh: HexMesh,
    weights: Array,
    base: Codes,
    key: Key,
    sides: Sequence[str],
    points: Sequence[Point],
) -> tuple[NDArray[np.int64], Array]:
    """(elements, dw/dp): the resin elements of ``sides`` in patch ``key``'s square at the
    ``base`` codes and the rate of their weights between the two ``points`` (none: zero).

    Each cell's rate is the difference of its exact covered share (:func:`exact_share`) over
    every cell of the square, not the mesh's sampled fills: a sampled share moves only when an
    edge crosses a sample row, so its difference reads 0 at most steps and several times the
    area's rate at the others. A cell the change touches without a resin element (the mesh
    takes COVERAGE_SAMPLES, and a barely touched cell has none) gives its rate to the nearest
    resin element of the side, so the covered area's rate is kept."""
    from scipy.spatial import cKDTree

    cols = _square_columns(mesh, base, key)
    all_elements: list[NDArray[np.int64]] = []
    all_rates: list[Array] = []
    for side in sides:
        elements = _side_elements(mesh, base, key, side)
        if not len(elements):
            continue
        rate = np.zeros(len(elements))
        if len(points) == 2 and len(cols):
            (a, codes_a), (b, codes_b) = points
            cell_rate = (
                _cell_shares(mesh, _side_resin(codes_a, key, side), cols, exact_share)
                - _cell_shares(mesh, _side_resin(codes_b, key, side), cols, exact_share)
            ) / (a - b)
            live = np.flatnonzero(np.abs(cell_rate) > 1e-12)
            _, nearest = cKDTree(mesh.column[elements]).query(cols[live])
            np.add.at(rate, nearest, cell_rate[live])
        all_elements.append(elements)
        all_rates.append(rate)
    if not all_elements:
        return np.zeros(0, np.int64), np.zeros(0)
    elements = np.concatenate(all_elements)
    return elements, _weight_rate(weights, mesh.fills, elements, np.concatenate(all_rates))


def _difference_points(base: Point, moves: Sequence[Point]) -> list[Point]:
    """The two points of a finite difference: the central one when both moves stay valid, the
    one-sided one against the base when one does, none when neither does."""
    if len(moves) == 2 and abs(moves[0][0] - moves[1][0]) > 1e-12:
        return list(moves)
    if len(moves) == 2:  # both ways moved the same (a clamp at a bound): one side
        moves = moves[:1]
    if len(moves) == 1:
        return [moves[0], base]
    return []


def weight_derivatives(
    mesh: HexMesh,
    weights: Array,
    codes_at: Callable[[Array], Codes],
    psi: Array,
    keys: Sequence[Key],
    only: Sequence[int] | NDArray[np.int64] | None = None,
) -> list[tuple[NDArray[np.int64], Array]]:
    """Per tunable patch: (elements, dw/dpsi) of the resin elements on its pattern's side in its
    square, per unit of requested phi: the central difference over FILL_STEP (one-sided where
    the other way changes the pattern's family). Patches not in ``only`` (indices into
    ``keys``; default all) get no elements.

    Args:
        mesh: the folded part's mesh (its fills are the shares at ``psi``).
        weights: (m,) the model's weights (resin: volume x stiffness x fill).
        codes_at: psi -> the codes with each patch's pattern chosen for it.
        psi: (P,) the requested phi of every tunable patch.
        keys: the P patches.
    """
    base = codes_at(psi)
    wanted = set(range(len(keys)) if only is None else (int(i) for i in only))
    out = []
    for p, key in enumerate(keys):
        pattern = base.patch(*key).pattern
        if p not in wanted or pattern is None or pattern.kind == "none":
            out.append((np.zeros(0, np.int64), np.zeros(0)))
            continue
        moves: list[Point] = []
        for step in (FILL_STEP, -FILL_STEP):
            moved = psi.copy()
            moved[p] += step
            codes = codes_at(moved)
            if _signature(codes.patch(*key)) == _signature(base.patch(*key)):
                moves.append((step, codes))
        points = _difference_points((0.0, base), moves)
        out.append(_side_weight_rates(mesh, weights, base, key, [pattern.side or "top"], points))
    return out


#: Step of a clamp's edge for its derivative, mm (attach_clamps rounds edges to 0.001 mm).
CLAMP_STEP_MM: float = 0.05


def clamp_weight_derivatives(
    mesh: HexMesh,
    weights: Array,
    codes_at: Callable[[Array], Codes],
    edges: Array,
    keys: Sequence[Key],
) -> list[tuple[NDArray[np.int64], Array]]:
    """Per clamped patch: (elements, dw/dedge) of the resin elements of both sides in its
    square, per mm of its two-sided clamp's edge: the central difference over CLAMP_STEP_MM
    (one-sided where the other way changes the pattern or loses the clamp; zero where neither
    way moves the clamp), the step being the edge the clamp really moved by.

    Args:
        mesh: the folded part's mesh (its fills are the shares at ``edges``).
        weights: (m,) the model's weights.
        codes_at: edges -> the codes with each clamp fitted to its requested edge
            (:func:`~shrinkfold.layout.attach_clamps` may move it).
        edges: (Q,) requested clamp edges, mm.
        keys: the Q patches.
    """
    base = codes_at(edges)
    out = []
    for q, key in enumerate(keys):
        before = base.patch(*key).pattern
        moves: list[Point] = []
        for sign in (1.0, -1.0):
            moved = edges.copy()
            moved[q] += sign * CLAMP_STEP_MM
            codes = codes_at(moved)
            after = codes.patch(*key).pattern
            if before is None or after is None or before.kind != after.kind:
                continue
            if not before.clamp_mm or not after.clamp_mm:
                continue
            if abs(after.clamp_mm - before.clamp_mm) > 1e-9:
                moves.append((after.clamp_mm - before.clamp_mm, codes))
        points = _difference_points((0.0, base), moves)
        out.append(_side_weight_rates(mesh, weights, base, key, SIDES, points))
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

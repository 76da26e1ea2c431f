"""A two-level Newton-type preconditioner: the projected Hessian on a coarse space, diag L below.

Why: L-BFGS with H0 = L^-1 needs ~1000 steps on a film (L freezes the rotations, so it is far
stiffer than E in bending), and the full projected Hessian (:mod:`shrinkfold.sim.hessian`) cuts
that fivefold but its 3n x 3n factor costs more than the steps it saves beyond ~40k elements.
Bending is smooth, so it lives on a coarse space; what is left is local, and diag(L)^-1 handles
it as well as L^-1 did (the benchmark film: 181 / 657 / 989 steps at 20 / 50 / 100 mm against
177 / 645 / 1035, with no factor of L).

Coarse space: a grid of nodes every ``ratio`` element columns; each node carries a small rigid
motion (translation t and rotation w, 6 dofs) of the film around it, blended by the nodes'
bilinear hat functions phi_c of the rest (x, y):

    dx_v = sum_c phi_c(v) (t_c + w_c x (x_v - xbar_c)),   xbar_c = the hat-weighted centre.

A rotation per node (rather than three translations per node and vertex layer) carries the
through-thickness shear of a bent film, so the coarse space does not lock in bending.
H_c = P^T H P is assembled element by element (P_e^T H_e P_e, H_e = w (M (x) I_3 - B B^T) with
B the projected twist factors and M the warp-weighted centring of sim/solver.py, whose b b^T
part joins B), summed per coarse cell, and factorised (6 dofs per node: 16k
dofs for a 100 mm film at 2 mm, against 360k for the full Hessian). The preconditioner is the
additive two-level one, H0^-1 = D^-1 + P H_c^-1 P^T, D = diag L: symmetric positive definite,
a scaling plus two sparse products with the hats and a small coarse solve per step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from shrinkfold.sim import kernels
from shrinkfold.sim.area import area_normal_factors
from shrinkfold.sim.hessian import twist_factors_numpy
from shrinkfold.sim.model import AreaTerm

Array = NDArray[np.float64]

#: Elements per block of the coarse assembly (three (block, 24, 24) float64 arrays: 110 MB).
COARSE_BLOCK = 8192
#: Corner offsets (di, dj) of a cell's four nodes, in the order of the element blocks' k.
NODE_OFFSETS = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.int64)
#: Element corners' in-plane offsets in cell units (the hex vertex order of the mesh).
CORNER_OFFSETS = np.array(
    [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.int64
)


def _cross(a: Array, b: Array) -> Array:
    """Row-wise a x b for (k, 3) arrays (np.cross is several times slower on short rows)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class CoarseSpace:
    """The hats, the per-element blocks and the fixed pattern of H_c.

    Args:
        hexes: (m, 8) vertex indices.
        columns: (m, 2) the elements' cell indices (ix, iy).
        n_vertices: n.
        ratio: element columns per coarse cell (>= 1).
    """

    def __init__(
        self, hexes: NDArray[np.int64], columns: NDArray[np.int64], n_vertices: int, ratio: int
    ) -> None:
        if ratio < 1:
            raise ValueError(f"coarse ratio {ratio}: must be >= 1")
        self.hexes = hexes
        m = len(hexes)
        cell = columns // ratio  # (m, 2)
        # the hats at an element's corners depend only on its column within its cell (ratio^2
        # cases): a table of them and each element's row in it, not (m, 8, 4) hats (24 MB at
        # 100 mm)
        offset = columns - ratio * cell  # (m, 2) the element's column within its cell
        #: (ratio^2, 8, 4) the hats of a cell's nodes at the corners of its elements
        self.hat_table = _hat_table(ratio).reshape(ratio * ratio, 8, 4)
        #: (m,) each element's row of :attr:`hat_table`
        self.hat_row = (offset[:, 0] * ratio + offset[:, 1]).astype(np.int64)
        width = int(cell[:, 0].max()) + 2
        node_key = (cell[:, None, 1] + NODE_OFFSETS[None, :, 1]) * width + (
            cell[:, None, 0] + NODE_OFFSETS[None, :, 0]
        )
        used, node = np.unique(node_key.reshape(-1), return_inverse=True)
        self.element_nodes = node.reshape(m, 4)
        self.n_nodes = len(used)
        self.phi = _vertex_hats(
            hexes, self.element_nodes, self.hat_table, self.hat_row, n_vertices, self.n_nodes
        )
        self.phi_t = self.phi.T.tocsr()
        self.mass = np.asarray(self.phi.sum(axis=0)).ravel()
        # the elements of each cell, padded to the fullest cell (pads index element m, weight
        # 0): a cell's sum over its elements is then one matrix product with a long inner axis
        cell_key = cell[:, 1] * width + cell[:, 0]
        self.order = np.argsort(cell_key, kind="stable")
        cells, self.cell_of, count = np.unique(
            cell_key[self.order], return_inverse=True, return_counts=True
        )
        self.n_cells = len(cells)
        starts = np.concatenate([[0], np.cumsum(count)[:-1]])
        self.cell_elements = np.full((self.n_cells, int(count.max())), m, dtype=np.int64)
        rank = np.arange(m) - starts[self.cell_of]
        self.cell_elements[self.cell_of, rank] = self.order
        first_element = np.searchsorted(self.cell_of, np.arange(self.n_cells))
        cell_nodes = self.element_nodes[self.order[first_element]]  # (cells, 4)
        self._indices, self._indptr, self._slot = _node_block_pattern(cell_nodes, self.n_nodes)
        size = 6 * self.n_nodes
        self.size = size

    def corner_weights(self, elements: slice | NDArray[np.int64] = slice(None)) -> Array:
        """(k, 8, 4) the hats of the cell's four nodes at the eight corners of ``elements``."""
        return np.asarray(self.hat_table[self.hat_row[elements]])

    # -- the prolongation P (3n x 6 nc), matrix-free -------------------------------------------

    def centres(self, positions: Array) -> Array:
        """(nc, 3) the hat-weighted centre of each node's film, mm."""
        return np.asarray(np.asarray(self.phi_t @ positions) / self.mass[:, None])

    def restrict(self, q: Array, positions: Array, centres: Array) -> Array:
        """P^T q: (n, 3) vertex vectors to (nc, 6) node forces and torques (the compiled
        kernel where numba is there: at 100 mm 1.5 against 5.5 ms)."""
        if kernels.AVAILABLE:
            return kernels.restrict(self.phi_t, q, positions, centres)
        return self.restrict_numpy(q, positions, centres)

    def restrict_numpy(self, q: Array, positions: Array, centres: Array) -> Array:
        """:meth:`restrict` by sparse products: the reference of the compiled kernel."""
        t = np.asarray(self.phi_t @ q)
        w = np.asarray(self.phi_t @ _cross(positions, q)) - _cross(centres, t)
        return np.concatenate([t, w], axis=1)

    def prolong(self, y: Array, positions: Array, centres: Array) -> Array:
        """P y: (nc, 6) node motions to (n, 3) vertex displacements (compiled where numba is
        there: at 100 mm 2.1 against 5.1 ms)."""
        if kernels.AVAILABLE:
            return kernels.prolong(self.phi, y, positions, centres)
        return self.prolong_numpy(y, positions, centres)

    def prolong_numpy(self, y: Array, positions: Array, centres: Array) -> Array:
        """:meth:`prolong` by sparse products: the reference of the compiled kernel."""
        t, w = y[:, :3], y[:, 3:]
        return np.asarray(
            self.phi @ (t - _cross(w, centres)) + _cross(np.asarray(self.phi @ w), positions)
        )

    # -- H_c = P^T H P ------------------------------------------------------------------------

    def _rotation_columns(
        self, elements: NDArray[np.int64], corners: Array, centres: Array
    ) -> Array:
        """(k, 8, 3, 4, 3) the rotation columns of P_e: S[a, i, k, j] = phi_ak (-[r_ak]x)_ij,
        r_ak = corner a's position (``corners`` (k, 8, 3), mm) - node k's centre."""
        phi = self.corner_weights(elements)  # (k, 8, 4)
        r = corners[:, :, None, :] - centres[self.element_nodes[elements]][:, None, :, :]
        S = np.zeros((len(elements), 8, 3, 4, 3))
        # w x r = -[r]x w: row i, column j
        for i, j, axis, sign in ((0, 1, 2, 1), (0, 2, 1, -1), (1, 0, 2, -1), (1, 2, 0, 1),
                                 (2, 0, 1, 1), (2, 1, 0, -1)):  # fmt: skip
            S[:, :, i, :, j] = sign * phi * r[..., axis]
        return S

    def _cell_blocks(
        self, padded: NDArray[np.int64], positions: Array, centres: Array, weights: Array,
        targets: Array, area: AreaTerm | None = None, warp_relief: float = 0.0,
    ) -> Array:  # fmt: skip
        """(b, 24, 24) sum over each cell's elements of P_e^T H_e P_e, for the cells' padded
        element lists ``padded`` (b, per_cell). P_e's translation columns are phi (x) I_3, so
        the product is formed by blocks (tt, tr, rr) rather than from a (24, 24) P_e.

        With the area term, H_e's area part on the constraint set is the rank-one w_a g g^T
        (:func:`shrinkfold.sim.area.area_normal_factors`): the same as L's block w_a Q Q^T
        (x) I_3 less its five tangent directions, which the full Hessian subtracts, at a
        fraction of the cost."""
        m = len(self.hexes)
        b, per_cell = padded.shape
        real = padded < m
        elements = np.where(real, padded, 0).reshape(-1)
        k = len(elements)
        corners = positions[self.hexes[elements]]  # (k, 8, 3)
        live = real.reshape(-1)
        root_w = np.sqrt(np.where(live, weights[elements], 0.0))
        phi = self.corner_weights(elements)
        S = self._rotation_columns(elements, corners, centres)
        centred = corners - corners.mean(axis=1, keepdims=True)
        B = twist_factors_numpy(centred, targets[elements]) * root_w[:, None, None]  # (k, 24, 3)
        if warp_relief:  # M = N - relief b b^T: the warp mode's columns b (x) e_d, subtracted
            warp = _warp_columns()
            B = np.concatenate([B, warp[None] * (np.sqrt(warp_relief) * root_w)[:, None, None]], 2)
        if area is not None:  # the normal goes in as a fourth column, added, not subtracted
            g = area_normal_factors(
                centred, area.inplane[elements], area.weights[elements], area.targets[elements]
            )
            B = np.concatenate([B, g * live[:, None, None]], axis=2)
        # C = P_e^T B (B is centred over the corners, so phi needs no centring here)
        r_b = B.shape[2]
        Ct = np.matmul(phi.transpose(0, 2, 1), B.reshape(k, 8, 3 * r_b)).reshape(k, 4, 3, r_b)
        Cr = np.matmul(S.reshape(k, 24, 12).transpose(0, 2, 1), B).reshape(k, 4, 3, r_b)
        C4 = np.concatenate([Ct, Cr], axis=2).reshape(b, per_cell, 24, r_b)
        C = C4.transpose(0, 2, 1, 3)  # (b, 24, per_cell, r_b)
        # the constant part (w N) (x) I_3: the centred, weighted columns, stacked per cell
        phi_c = (phi - phi.mean(axis=1, keepdims=True)) * root_w[:, None, None]
        S_c = (S - S.mean(axis=1, keepdims=True)) * root_w[:, None, None, None, None]
        phi_cell = phi_c.reshape(b, per_cell * 8, 4)
        tt = np.matmul(phi_cell.transpose(0, 2, 1), phi_cell)  # (b, k, l)
        tr = np.matmul(phi_cell.transpose(0, 2, 1), S_c.reshape(b, per_cell * 8, 36))
        tr = tr.reshape(b, 4, 3, 4, 3)  # (k, d, l, j)
        rows = S_c.reshape(b, per_cell * 24, 12)
        rr = np.matmul(rows.transpose(0, 2, 1), rows).reshape(b, 4, 3, 4, 3)
        blocks = np.zeros((b, 4, 6, 4, 6))
        for d in range(3):
            blocks[:, :, d, :, d] = tt
        blocks[:, :, :3, :, 3:] = tr
        blocks[:, :, 3:, :, :3] = tr.transpose(0, 3, 4, 1, 2)
        blocks[:, :, 3:, :, 3:] = rr
        A = blocks.reshape(b, 24, 24)
        r_t = 6 if warp_relief else 3
        twists = np.ascontiguousarray(C[..., :r_t]).reshape(b, 24, r_t * per_cell)
        A -= np.matmul(twists, twists.transpose(0, 2, 1))
        if r_b > r_t:
            normals = np.ascontiguousarray(C[..., r_t]).reshape(b, 24, per_cell)
            A += np.matmul(normals, normals.transpose(0, 2, 1))
        return A

    def _cell_blocks_numpy(
        self, positions: Array, centres: Array, weights: Array, targets: Array,
        area: AreaTerm | None, warp_relief: float,
    ) -> Array:  # fmt: skip
        """(cells, 24, 24) :meth:`_cell_blocks` over every cell, in blocks of COARSE_BLOCK."""
        sums = np.empty((self.n_cells, 24, 24))
        step = max(1, COARSE_BLOCK // self.cell_elements.shape[1])
        for lo in range(0, self.n_cells, step):
            sums[lo : lo + step] = self._cell_blocks(
                self.cell_elements[lo : lo + step],
                positions,
                centres,
                weights,
                targets,
                area,
                warp_relief,
            )
        return sums

    def _cell_blocks_compiled(
        self, positions: Array, centres: Array, weights: Array, targets: Array,
        area: AreaTerm | None, warp_relief: float,
    ) -> Array:  # fmt: skip
        """(cells, 24, 24) the same sums by the compiled kernel (sim/kernels.py), in one pass."""
        warp = _warp_columns()
        return kernels.cell_blocks(
            self.cell_elements, self.hexes, positions, centres, self.element_nodes,
            self.hat_table, self.hat_row, targets, np.sqrt(weights), warp,
            float(np.sqrt(warp_relief)), area,
        )  # fmt: skip

    def assemble(
        self,
        positions: Array,
        weights: Array,
        targets: Array,
        pins: NDArray[np.int64],
        pin_weight: float,
        area: AreaTerm | None = None,
        warp_relief: float = 0.0,
    ) -> sp.csc_matrix:
        """H_c (6 nc, 6 nc): P^T (half the projected Hessian, pins included) P at ``positions``.

        Args:
            positions: (n, 3) mm. weights: (m,). targets: (m, 8, 3) centred target shapes, mm.
            pins: pinned vertices; pin_weight: their spring (on the translations, as in L).
            area: the model's area term, whose quadratic part (as in L) is included.
            warp_relief: 1 - the warp mode's weight in E (as in L; sim/solver.py).
        """
        centres = self.centres(positions)
        cell_sums = self._cell_blocks_compiled if kernels.AVAILABLE else self._cell_blocks_numpy
        sums = cell_sums(positions, centres, weights, targets, area, warp_relief)
        data = np.bincount(self._slot, weights=sums.reshape(-1), minlength=len(self._indices))
        H = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.size, self.size))
        # the pins' springs act on the translations of their vertices
        rows = np.zeros((len(pins), 3, self.size))
        pin_pos = positions[pins]
        for p, v in enumerate(pins):
            lo_, hi_ = self.phi.indptr[v], self.phi.indptr[v + 1]
            for c, f in zip(self.phi.indices[lo_:hi_], self.phi.data[lo_:hi_], strict=True):
                r = pin_pos[p] - centres[c]
                rows[p, :, 6 * c : 6 * c + 3] = f * np.eye(3)
                rows[p, :, 6 * c + 3 : 6 * c + 6] = -f * _skew(r)
        Pp = sp.csr_matrix(rows.reshape(-1, self.size))
        H = H + pin_weight * (Pp.T @ Pp)
        return sp.csc_matrix(H)


def _vertex_hats(
    hexes: NDArray[np.int64], element_nodes: NDArray[np.int64], hat_table: Array,
    hat_row: NDArray[np.int64], n_vertices: int, n_nodes: int,
) -> sp.csr_matrix:  # fmt: skip
    """(n, nodes) every vertex's hats, from the first element corner that holds it (all agree;
    a vertex no hex holds, none in build_mesh, gets none)."""
    vertex, first = np.unique(hexes.reshape(-1), return_index=True)
    e, a = np.divmod(first, 8)
    vals = hat_table[hat_row[e], a].reshape(-1)
    keep = vals > 0.0
    rows = np.repeat(vertex, 4)[keep]
    cols = element_nodes[e].reshape(-1)[keep]
    return sp.csr_matrix((vals[keep], (rows, cols)), shape=(n_vertices, n_nodes))


def _hat_table(ratio: int) -> Array:
    """(ratio, ratio, 8, 4) the bilinear hats of a cell's four nodes (NODE_OFFSETS order) at the
    eight corners of the element in column (i, j) of the cell."""
    i = np.arange(ratio)[:, None, None]
    j = np.arange(ratio)[None, :, None]
    fx = (i + CORNER_OFFSETS[None, None, :, 0]) / ratio  # (ratio, 1, 8)
    fy = (j + CORNER_OFFSETS[None, None, :, 1]) / ratio  # (1, ratio, 8)
    fx, fy = np.broadcast_arrays(fx, fy)
    return np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), fx * fy, (1 - fx) * fy], axis=-1)


def _node_block_pattern(
    cell_nodes: NDArray[np.int64], n_nodes: int
) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.int32]]:
    """The CSC pattern of H_c (6 dofs per node) and where each cell's (24, 24) block goes.

    Made from the node pairs that share a cell (16 per cell) rather than from the blocks'
    24^2 entries per cell: at 100 mm the COO of those entries and its conversion peaked at
    ~90 MB of transient arrays, all kept by the heap.

    Args:
        cell_nodes: (cells, 4) each cell's nodes.
        n_nodes: number of nodes.

    Returns:
        (indices, indptr) of the CSC pattern (rows sorted in every column) and the slot of
        every cell block entry (cells * 24 * 24,), row-major in (24, 24), row 6 k + d and
        column 6 l + e for the cell's nodes k, l and dofs d, e.
    """
    cells = len(cell_nodes)
    if 36 * 16 * cells >= 2**31:  # int32 indices and slots (never near: 6M coarse nodes)
        raise ValueError(f"coarse space: {cells} cells overflow its int32 pattern")
    # block (k, l) of a cell is the node pair (column node l, row node k)
    keys = cell_nodes[:, None, :] * n_nodes + cell_nodes[:, :, None]  # (cells, k, l)
    pairs, pair_of = np.unique(keys.reshape(-1), return_inverse=True)
    col_node, row_node = np.divmod(pairs, n_nodes)
    degree = np.bincount(col_node, minlength=n_nodes)  # row nodes per column node
    first = np.concatenate([[0], np.cumsum(degree)[:-1]])  # the column node's first pair
    rank = np.arange(len(pairs)) - first[col_node]
    # column 6 J + e holds the rows 6 I + d of node J's pairs (I, J), in their sorted order
    col_start = 36 * first[:, None] + 6 * degree[:, None] * np.arange(6)[None, :]  # (nodes, 6)
    indptr = np.append(col_start.reshape(-1), 36 * len(pairs)).astype(np.int32)
    dof = np.arange(6)
    # entry (pair, e, d): column 6 J + e, row 6 I + d
    pair_entry = col_start[col_node][:, :, None] + (6 * rank)[:, None, None] + dof[None, None, :]
    indices = np.empty(36 * len(pairs), dtype=np.int32)
    indices[pair_entry.reshape(-1)] = np.broadcast_to(
        (6 * row_node)[:, None, None] + dof[None, None, :], pair_entry.shape
    ).reshape(-1)
    # slot of (cell, k, d, l, e) = col_start[node l, e] + 6 rank(pair(k, l)) + d, summed in
    # place: one (cells, 24, 24) index array
    slot = np.empty((cells, 4, 6, 4, 6), dtype=np.int32)
    np.add(
        col_start[cell_nodes][:, None, None, :, :],
        (6 * rank[pair_of.reshape(cells, 4, 4)])[:, :, None, :, None],
        out=slot,
    )
    slot += dof[None, None, :, None, None]
    return indices, indptr, slot.reshape(-1)


def _warp_columns() -> Array:
    """(24, 3) the hex warp mode's columns b (x) e_d in corner space (sim/solver.py WARP_MODE)."""
    from shrinkfold.sim.solver import WARP_MODE  # the solver imports this module

    return np.asarray(np.einsum("a,de->ade", WARP_MODE, np.eye(3)).reshape(24, 3))


def _skew(r: Array) -> Array:
    """[r]x, the 3 x 3 matrix of r x ."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def two_level_inverse(
    space: CoarseSpace,
    coarse_solve: Callable[[Array], Array],
    fine_solve: Callable[[Array], Array],
    positions: Array,
) -> Callable[[Array], Array]:
    """H0^-1 q = F q + P H_c^-1 P^T q for (n, 3) arrays q, with P taken at ``positions`` and
    F = ``fine_solve`` (the solver's diag(L)^-1; L^-1 works as well, at a factor's cost)."""
    x = positions.copy()
    centres = space.centres(x)

    def apply(q: Array) -> Array:
        z = np.asarray(fine_solve(q))
        y = coarse_solve(space.restrict(q, x, centres).reshape(-1)).reshape(-1, 6)
        return z + space.prolong(y, x, centres)

    return apply

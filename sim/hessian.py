"""The projected Hessian of the shape-matching energy: a Newton-type preconditioner.

Per element E_i(X) = w |N X - T R^T|^2 (Eq. 1; with the warp weight of sim/solver.py the first
term is X^T M X, M = N - (1 - weight) b b^T, which L carries: T has no part along b, so nothing
below changes) with R the rotation of M = (N X)^T T's polar decomposition, so
E_i = w (|N X|^2 + |T|^2 - 2 ||M||_*) (T is centred). The nuclear norm's
Hessian is zero except on the three twist directions Q_ij = (u_i v_j^T - u_j v_i^T) / sqrt 2 of
M = U S V^T, where it is 2 / (s_i + s_j). Through dM = dX^T T a twist is the displacement
g_ij = T Q_ij^T (8 x 3), so

    H_i / 2 = w (N (x) I_3 - sum_ij c_ij g_ij g_ij^T),  c_ij = 2 / (s_i + s_j)

(N (x) I_3 is taken from L, so it is the warp-weighted metric).

The second term is what a local/global step lacks: it cancels most of L's stiffness in the
bending modes, which is why a thin film folds so slowly under L^-1 alone. It can make H_i
indefinite (a compressed element buckles), so it is projected per element onto the positive
semidefinite cone: with G = [g_ij] (24 x 3), Gram = G^T G and K = Gram^1/2 C Gram^1/2, the
twist part becomes G^ W min(Lambda, 1) W^T G^T, G^ = G Gram^-1/2, K = W Lambda W^T (a 3 x 3
eigenproblem per element, batched). The assembled 3n x 3n matrix (vertex-major: dof 3 v + i)
is factorised once and applied as L-BFGS's initial inverse Hessian.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from shrinkfold.sim import kernels
from shrinkfold.sim.area import area_exact_factors, area_tangent_factors
from shrinkfold.sim.model import AreaTerm

Array = NDArray[np.float64]

TWIST_PAIRS = ((0, 1), (0, 2), (1, 2))


def twist_factors(x: Array, targets: Array, project: bool = True) -> Array:
    """(m, 24, 3) B with B B^T the projected twist part of every element's Hessian / 2 / w:
    the compiled kernel (sim/kernels.py) where numba is there, else :func:`twist_factors_numpy`.

    Args:
        x: (m, 8, 3) centred corner positions, mm.
        targets: (m, 8, 3) centred target shapes, mm.
        project: clamp to the positive semidefinite cone (False: the exact Hessian, which
            may be indefinite; for tests).
    """
    if kernels.AVAILABLE:
        return kernels.twist_factors(x, targets, project)
    return twist_factors_numpy(x, targets, project)


def twist_factors_numpy(x: Array, targets: Array, project: bool = True) -> Array:
    """The numpy reference of :func:`twist_factors` (batched SVD and 3 x 3 eigenproblems)."""
    M = np.matmul(x.transpose(0, 2, 1), targets)
    U, s, Vt = np.linalg.svd(M)
    flip = np.linalg.det(U) * np.linalg.det(Vt) < 0  # the rotation, not a reflection
    U[flip, :, 2] *= -1.0
    s[flip, 2] *= -1.0
    m = len(x)
    twists = np.empty((m, 8, 3, 3))
    c = np.empty((m, 3))
    for k, (i, j) in enumerate(TWIST_PAIRS):
        Q = (U[:, :, i, None] * Vt[:, j, None, :] - U[:, :, j, None] * Vt[:, i, None, :]) / np.sqrt(
            2.0
        )
        twists[..., k] = np.matmul(targets, Q.transpose(0, 2, 1))
        c[:, k] = 2.0 / np.maximum(s[:, i] + s[:, j], 1e-12)
    G = twists.reshape(m, 24, 3)
    gram = np.matmul(G.transpose(0, 2, 1), G)
    e, V = np.linalg.eigh(gram)
    e = np.maximum(e, 1e-300)
    root = np.matmul(V * np.sqrt(e)[:, None, :], V.transpose(0, 2, 1))
    inv_root = np.matmul(V / np.sqrt(e)[:, None, :], V.transpose(0, 2, 1))
    K = np.matmul(root * c[:, None, :], root)
    lam, W = np.linalg.eigh(K)
    scale = np.sqrt(np.clip(lam, 0.0, 1.0 if project else None))
    return np.asarray(np.matmul(np.matmul(G, inv_root), W * scale[:, None, :]))


def softened_factors(
    x: Array,
    targets: Array,
    weights: Array,
    project: bool = True,
    area: AreaTerm | None = None,
) -> Array:
    """(m, 24, r) B with B B^T what the Newton-type Hessian / 2 takes off L's blocks: the
    weighted twists of every element (r = 3), and with an area term its five tangent directions
    (r = 8; ``project=False``: the exact curvature of its projection, r = 9)."""
    B = twist_factors(x, targets, project) * np.sqrt(weights)[:, None, None]
    if area is None:
        return B
    # the preconditioner's PSD normal-only Hessian, or the exact one for sensitivities
    factors = area_tangent_factors if project else area_exact_factors
    return np.concatenate([B, factors(x, area.inplane, area.weights, area.targets)], axis=2)


def _block_rows(
    rows: NDArray[np.int64], start: NDArray[np.int64], count: NDArray[np.int64]
) -> NDArray[np.int32]:
    """Row indices of H in CSC order: column c's expanded rows (3 count_c of them, from
    ``rows``) repeated for each of its three columns 3 c + j."""
    n = len(start)
    # for every data slot: its L column c, its repeat j, its offset within the expanded rows
    per_col = 9 * count
    col = np.repeat(np.arange(n), per_col)
    offset = np.arange(per_col.sum()) - np.repeat(9 * start, per_col)
    within = offset % (3 * count[col])
    return np.asarray(rows[3 * start[col] + within], dtype=np.int32)


class HessianAssembler:
    """Assembles :func:`twist_factors` into half the projected Hessian, (3n, 3n), dof 3 v + i.

    The sparsity pattern is fixed by the mesh, so it is found once (one sort of the m x 576
    element entries) and every later assembly is one weighted bincount into it; the
    factorisation's symbolic analysis (fill-reducing ordering) is likewise kept.

    Args:
        L: (n, n) the local/global matrix sum_i w_i S_i^T N S_i (pins included).
        hexes: (m, 8) vertex indices.
    """

    def __init__(self, L: sp.spmatrix, hexes: NDArray[np.int64]) -> None:
        # H's pattern is L's with every entry a 3 x 3 block: column 3 c + j holds rows
        # 3 r + i for L's rows r of column c (sorted), i = 0..2
        Lc = sp.csc_matrix(L)
        Lc.sort_indices()
        n = Lc.shape[0]
        start, count = Lc.indptr[:-1], np.diff(Lc.indptr)
        col_of = np.repeat(np.arange(n), count)
        # slot of the vertex pair (r, c) in L: a sorted key lookup
        keys = col_of.astype(np.int64) * n + Lc.indices
        m = len(hexes)
        r_v = np.repeat(hexes, 8, axis=1).reshape(m, 8, 8)  # row vertex of corner pair (a, b)
        c_v = np.tile(hexes, (1, 8)).reshape(m, 8, 8)
        pos = np.searchsorted(keys, c_v.astype(np.int64) * n + r_v) - start[c_v]
        # data index of (row 3 r + i, col 3 c + j): 9 start_c + 3 count_c j + 3 pos + i
        i = np.arange(3)[None, None, :, None, None]
        j = np.arange(3)[None, None, None, None, :]
        base = (9 * start[c_v] + 3 * pos)[:, :, None, :, None]
        slot = base + 3 * count[c_v][:, :, None, :, None] * j + i  # (m, a, i, b, j)
        self._twist_slot = slot.reshape(-1)
        nnz = 9 * Lc.nnz
        # L (x) I_3: L's value at the i == j entries of each block
        block = 9 * start[col_of] + 3 * (np.arange(Lc.nnz) - start[col_of])
        self._kron_data = np.zeros(nnz)
        for k in range(3):
            self._kron_data[block + 3 * count[col_of] * k + k] = Lc.data
        col_ptr = np.empty(3 * n + 1, dtype=np.int64)
        col_ptr[:-1] = (9 * start[:, None] + 3 * count[:, None] * np.arange(3)[None, :]).reshape(-1)
        col_ptr[-1] = nnz
        rows = (3 * Lc.indices[:, None] + np.arange(3)[None, :]).reshape(-1)  # per L entry
        # every column 3 c + j repeats column c's expanded rows
        self._indices = _block_rows(rows, start, count)
        self._indptr = col_ptr
        self.shape = (3 * n, 3 * n)

    def assemble(
        self,
        weights: Array,
        x: Array,
        targets: Array,
        project: bool = True,
        area: AreaTerm | None = None,
    ) -> sp.csc_matrix:
        """Half the projected Hessian at the centred corners ``x`` (m, 8, 3) mm, given the
        elements' ``weights`` (m,) and centred ``targets`` (m, 8, 3) mm; with the model's
        ``area`` term (whose L block the assembler's L holds) its tangent directions are taken
        out (:func:`shrinkfold.sim.area.area_tangent_factors`)."""
        B = softened_factors(x, targets, weights, project, area)
        twist = np.matmul(B, B.transpose(0, 2, 1)).reshape(-1)
        data = self._kron_data - np.bincount(
            self._twist_slot, weights=twist, minlength=len(self._kron_data)
        )
        return sp.csc_matrix((data, self._indices, self._indptr), shape=self.shape)

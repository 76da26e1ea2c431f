"""Compiled (numba) kernels of the solver: the local step, the scatter, the twist factors and
the coarse Hessian's cell sums, each one pass over the elements, and L's product.

Why: the numpy local step (:meth:`ShapeMatchingSolver._evaluate_numpy`) makes some thirty
passes over (block, 9)-sized temporaries per evaluation; at 100 mm (92k elements) that is
120 ms, the largest share of a step. Fused per element, in parallel over the machine's cores,
the same arithmetic (the same scaled Newton polar iteration, the same area projection) runs in a
fraction of that. The numpy implementations stay the reference: the solver falls back to them
where numba is missing (``SHRINKFOLD_NUMBA=0`` forces it), and the tests compare the two.

Elements whose polar iteration does not converge or whose M is inverted are flagged; the caller
redoes them with the SVD (rare: buckled or inverted elements).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from shrinkfold.sim.model import AreaTerm

Array = NDArray[np.float64]
#: one local step's results: rotations (m, 3, 3), energies (m,), weighted projections
#: (m, 8, 3) and the flags (m,) of the elements to redo
Evaluation = tuple[Array, Array, Array, NDArray[np.bool_]]


def _threadsafe_layer() -> str | None:
    """The thread-safe numba layer to ask for: OpenMP where it loads, else tbb, else None
    (asking for one that does not load makes every parallel kernel raise).

    OpenMP first: with Debian's libtbb 2021, numba's tbb pool can spin forever in
    tbb::finalize when the interpreter exits. Seen on `calibrate --synthesize`, after its work
    was written (gdb: unload_tbb -> tbb::finalize -> sched_yield at 100 % CPU); numba's
    "threadsafe" choice takes tbb before OpenMP, so the layer is named."""
    import importlib

    for layer in ("omp", "tbb"):
        try:
            importlib.import_module(f"numba.np.ufunc.{layer}pool")
        except (ImportError, OSError):
            continue
        return layer
    return None


try:  # numba is a pinned dependency; its absence (or SHRINKFOLD_NUMBA=0) selects numpy
    if os.environ.get("SHRINKFOLD_NUMBA", "1") == "0":
        raise ImportError("SHRINKFOLD_NUMBA=0")
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ and (_layer := _threadsafe_layer()):
        # never the workqueue layer, which aborts when two threads launch kernels at once (a
        # build may run in a thread); where neither loads, numba's default stays
        numba.config.THREADING_LAYER = _layer  # type: ignore[attr-defined]
    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised with SHRINKFOLD_NUMBA=0
    AVAILABLE = False

#: the same limits as the numpy reference (sim/solver.py, sim/area.py)
POLAR_ITERATIONS = 12
POLAR_STEP_TOL = 1e-9
AREA_ITERATIONS = 20
AREA_STEP_TOL = 1e-13
#: elements per block of the compiled loops: each block allocates its scratch once (heap
#: allocations inside the element loop cost more than the arithmetic)
KERNEL_BLOCK = 256


def _area_project(F: Array, target: float, P: Array) -> None:
    """The nearest 3 x 2 matrix P of area ratio ``target`` to F (3, 2), written into P: the
    Newton iteration on the Lagrange multiplier of sim/area.py ``area_projection``."""
    c00 = F[0, 0] * F[0, 0] + F[1, 0] * F[1, 0] + F[2, 0] * F[2, 0]
    c01 = F[0, 0] * F[0, 1] + F[1, 0] * F[1, 1] + F[2, 0] * F[2, 1]
    c11 = F[0, 1] * F[0, 1] + F[1, 1] * F[1, 1] + F[2, 1] * F[2, 1]
    qq = c00 + c11
    p = np.sqrt(max(c00 * c11 - c01 * c01, 0.0))
    p = max(p, 1e-12 * qq + 1e-300)
    lam = 0.0
    for _ in range(AREA_ITERATIONS):
        one = 1.0 - lam * lam
        f = p * (1.0 + lam * lam) + lam * qq - target * one * one
        df = 2.0 * p * lam + qq + 4.0 * target * lam * one
        new = min(max(lam - f / df, 0.5 * (lam - 1.0)), 0.5 * (lam + 1.0))
        moved = abs(new - lam)
        lam = new
        if moved < AREA_STEP_TOL:
            break
    one = 1.0 - lam * lam
    ca = (1.0 + lam * qq / p) / one
    cb = -lam / (p * one)
    for i in range(3):
        P[i, 0] = F[i, 0] * (ca + cb * c00) + F[i, 1] * (cb * c01)
        P[i, 1] = F[i, 0] * (cb * c01) + F[i, 1] * (ca + cb * c11)


def _local_elements(
    positions: Array,
    hexes: NDArray[np.int64],
    targets: Array,
    weights: Array,
    warp_mode: Array,
    warp_relief: float,
    has_area: bool,
    inplane: Array,
    area_weights: Array,
    area_targets: Array,
    R: Array,
    weighted: Array,
    energy: Array,
    bad: NDArray[np.bool_],
) -> None:
    """Per element e (written into the output arrays, shapes as in ``evaluate``): the polar
    rotation R[e] of M = X^T T, the energy energy[e] and the weighted projections
    weighted[e] = w T R^T (+ the area term's w_a Q P^T)."""
    m = hexes.shape[0]
    for block in numba.prange((m + KERNEL_BLOCK - 1) // KERNEL_BLOCK):
        x = np.empty((8, 3))
        A = np.empty(9)
        C = np.empty(9)
        warp = np.empty(3)
        F = np.empty((3, 2))
        P = np.empty((3, 2))
        for e in range(block * KERNEL_BLOCK, min(m, (block + 1) * KERNEL_BLOCK)):
            for i in range(3):
                s = 0.0
                for a in range(8):
                    v = positions[hexes[e, a], i]
                    x[a, i] = v
                    s += v
                s /= 8.0
                for a in range(8):
                    x[a, i] -= s
            t = targets[e]
            for i in range(3):
                for j in range(3):
                    s = 0.0
                    for a in range(8):
                        s += x[a, i] * t[a, j]
                    A[3 * i + j] = s
            # scaled Newton polar iteration X <- (X / g' + g' X^-T / det) / 2, g' = |det|^1/3
            step = np.inf
            for _ in range(POLAR_ITERATIONS):
                a0, a1, a2, a3, a4, a5, a6, a7, a8 = (
                    A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
                )  # fmt: skip
                C[0] = a4 * a8 - a5 * a7
                C[1] = a5 * a6 - a3 * a8
                C[2] = a3 * a7 - a4 * a6
                C[3] = a2 * a7 - a1 * a8
                C[4] = a0 * a8 - a2 * a6
                C[5] = a1 * a6 - a0 * a7
                C[6] = a1 * a5 - a2 * a4
                C[7] = a2 * a3 - a0 * a5
                C[8] = a0 * a4 - a1 * a3
                det = a0 * C[0] + a1 * C[1] + a2 * C[2]
                if abs(det) <= 1e-300:
                    det = 1e-300
                root = np.cbrt(abs(det))
                f_a = 0.5 / root
                f_c = 0.5 * root / det
                step = 0.0
                for k in range(9):
                    new = A[k] * f_a + C[k] * f_c
                    d = abs(new - A[k])
                    # NaN counts as not converged, as numpy's max does, and stays so
                    if step == step and not d <= step:
                        step = d
                    A[k] = new
                if step < POLAR_STEP_TOL:
                    break
            det_r = (
                A[0] * (A[4] * A[8] - A[5] * A[7])
                - A[1] * (A[3] * A[8] - A[5] * A[6])
                + A[2] * (A[3] * A[7] - A[4] * A[6])
            )
            bad[e] = not (step < POLAR_STEP_TOL) or det_r < 0.5
            for k in range(9):
                R[e, k // 3, k % 3] = A[k]
            w = weights[e]
            out = weighted[e]
            total = 0.0
            warp[:] = 0.0
            for a in range(8):
                for i in range(3):
                    rot = t[a, 0] * A[3 * i] + t[a, 1] * A[3 * i + 1] + t[a, 2] * A[3 * i + 2]
                    out[a, i] = w * rot
                    r = x[a, i] - rot
                    total += r * r
                    warp[i] += warp_mode[a] * r
            total -= warp_relief * (warp[0] * warp[0] + warp[1] * warp[1] + warp[2] * warp[2])
            total *= w
            if has_area:
                q = inplane[e]
                for i in range(3):
                    for k in range(2):
                        s = 0.0
                        for a in range(8):
                            s += x[a, i] * q[a, k]
                        F[i, k] = s
                _area_project(F, area_targets[e], P)
                w_a = area_weights[e]
                dist = 0.0
                for i in range(3):
                    d0 = F[i, 0] - P[i, 0]
                    d1 = F[i, 1] - P[i, 1]
                    dist += d0 * d0 + d1 * d1
                total += w_a * dist
                for a in range(8):
                    for i in range(3):
                        out[a, i] += w_a * (q[a, 0] * P[i, 0] + q[a, 1] * P[i, 1])
            energy[e] = total


def _scatter(vectors: Array, hexes: NDArray[np.int64], out: Array) -> None:
    """out[v] += the corner vectors (m, 8, 3) of every corner at vertex v (out zeroed first).
    Serial: a parallel sum would race on shared vertices, and this is a small part of a step."""
    out[:] = 0.0
    m = hexes.shape[0]
    for e in range(m):
        for a in range(8):
            v = hexes[e, a]
            for i in range(3):
                out[v, i] += vectors[e, a, i]


def _csr_rows(
    indptr: NDArray[np.int32], indices: NDArray[np.int32], data: Array, x: Array, out: Array
) -> None:
    """out[r] = sum over row r's entries p of data[p] x[indices[p]] (x, out (n, 3))."""
    for row in numba.prange(len(indptr) - 1):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for p in range(indptr[row], indptr[row + 1]):
            j = indices[p]
            v = data[p]
            s0 += v * x[j, 0]
            s1 += v * x[j, 1]
            s2 += v * x[j, 2]
        out[row, 0] = s0
        out[row, 1] = s1
        out[row, 2] = s2


def _restrict_rows(
    indptr: NDArray[np.int32], indices: NDArray[np.int32], data: Array, q: Array,
    positions: Array, centres: Array, out: Array,
) -> None:  # fmt: skip
    """The coarse space's P^T q (sim/coarse.py ``CoarseSpace.restrict``), a node per row of
    phi^T (CSR: indptr, indices, data): out[c] (6,) = (sum phi q_v, sum phi x_v x q_v - c x t),
    q, positions (n, 3), centres (nc, 3). One pass instead of two sparse products and the
    two cross products' temporaries."""
    for c in numba.prange(len(indptr) - 1):
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        w0 = 0.0
        w1 = 0.0
        w2 = 0.0
        for p in range(indptr[c], indptr[c + 1]):
            v = indices[p]
            f = data[p]
            q0, q1, q2 = f * q[v, 0], f * q[v, 1], f * q[v, 2]
            x0, x1, x2 = positions[v, 0], positions[v, 1], positions[v, 2]
            t0 += q0
            t1 += q1
            t2 += q2
            w0 += x1 * q2 - x2 * q1
            w1 += x2 * q0 - x0 * q2
            w2 += x0 * q1 - x1 * q0
        c0, c1, c2 = centres[c, 0], centres[c, 1], centres[c, 2]
        out[c, 0] = t0
        out[c, 1] = t1
        out[c, 2] = t2
        out[c, 3] = w0 - (c1 * t2 - c2 * t1)
        out[c, 4] = w1 - (c2 * t0 - c0 * t2)
        out[c, 5] = w2 - (c0 * t1 - c1 * t0)


def _prolong_rows(
    indptr: NDArray[np.int32], indices: NDArray[np.int32], data: Array, y: Array,
    positions: Array, centres: Array, out: Array,
) -> None:  # fmt: skip
    """The coarse space's P y (sim/coarse.py ``CoarseSpace.prolong``), a vertex per row of phi
    (CSR): out[v] (3,) = sum_c phi_vc (t_c + w_c x (x_v - c_c)), y (nc, 6) = (t, w)."""
    for v in numba.prange(len(indptr) - 1):
        x0, x1, x2 = positions[v, 0], positions[v, 1], positions[v, 2]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for p in range(indptr[v], indptr[v + 1]):
            c = indices[p]
            f = data[p]
            r0 = x0 - centres[c, 0]
            r1 = x1 - centres[c, 1]
            r2 = x2 - centres[c, 2]
            w0, w1, w2 = y[c, 3], y[c, 4], y[c, 5]
            s0 += f * (y[c, 0] + w1 * r2 - w2 * r1)
            s1 += f * (y[c, 1] + w2 * r0 - w0 * r2)
            s2 += f * (y[c, 2] + w0 * r1 - w1 * r0)
        out[v, 0] = s0
        out[v, 1] = s1
        out[v, 2] = s2


def _sym_eig3(A: Array, w: Array, V: Array) -> None:
    """Eigenvalues w (3,) and eigenvectors V (3, 3, columns) of the symmetric 3 x 3 A by
    cyclic Jacobi rotations (A is overwritten), in no particular order."""
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(50):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        scale = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2] + 2.0 * off
        if off <= 1e-30 * scale or off == 0.0:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # A <- J^T A J, J the rotation in the (p, q) plane
                akp, akq = A[k, p], A[k, q]
                A[k, p] = c * akp - s * akq
                A[k, q] = s * akp + c * akq
            for k in range(3):
                apk, aqk = A[p, k], A[q, k]
                A[p, k] = c * apk - s * aqk
                A[q, k] = s * apk + c * aqk
            for k in range(3):
                vkp, vkq = V[k, p], V[k, q]
                V[k, p] = c * vkp - s * vkq
                V[k, q] = s * vkp + c * vkq
    for i in range(3):
        w[i] = A[i, i]


#: 3 x 3 scratch matrices _twist_one needs (one buffer per thread's block, not per element:
#: heap allocations inside the element loop cost more than the arithmetic)
TWIST_WORK = 14


def _twist_one(x: Array, t: Array, project: bool, out: Array, work: Array) -> None:
    """The projected twist factors B (24, 3) of one element (corners x (8, 3) centred, target
    t (8, 3)), written into ``out``: the signed SVD of M = X^T T from the eigenvectors of M^T M
    (V proper, u3 = u1 x u2, s3 signed), the twists g_ij = T Q_ij^T, then the PSD projection
    through two 3 x 3 eigenproblems (sim/hessian.py ``twist_factors_numpy`` is the reference).
    ``work``: (TWIST_WORK + 8, 3, 3) scratch."""
    inv_sqrt2 = 1.0 / np.sqrt(2.0)
    M, MtM, Vr, V, U, Q, gram = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    gv, root, inv_root, K, kw, Wt = work[7], work[8], work[9], work[10], work[11], work[12]
    vals = work[13]
    G = work[TWIST_WORK:]  # (8, 3, 3): corner, coordinate, twist
    ev, sv, c = vals[0], vals[1], vals[2]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for a in range(8):
                s += x[a, i] * t[a, j]
            M[i, j] = s
    for i in range(3):
        for j in range(3):
            MtM[i, j] = M[0, i] * M[0, j] + M[1, i] * M[1, j] + M[2, i] * M[2, j]
    _sym_eig3(MtM, ev, Vr)
    # columns in descending eigenvalue order
    hi = 0
    lo = 0
    for k in range(1, 3):
        if ev[k] > ev[hi]:
            hi = k
        if ev[k] <= ev[lo]:
            lo = k
    if hi == lo:
        lo = 2 if hi != 2 else 1
    mid = 3 - hi - lo
    for i in range(3):
        V[i, 0] = Vr[i, hi]
        V[i, 1] = Vr[i, mid]
        V[i, 2] = Vr[i, lo]
    det_v = (
        V[0, 0] * (V[1, 1] * V[2, 2] - V[1, 2] * V[2, 1])
        - V[0, 1] * (V[1, 0] * V[2, 2] - V[1, 2] * V[2, 0])
        + V[0, 2] * (V[1, 0] * V[2, 1] - V[1, 1] * V[2, 0])
    )
    if det_v < 0.0:
        for i in range(3):
            V[i, 2] = -V[i, 2]
    for k in range(2):
        norm = 0.0
        for i in range(3):
            u = M[i, 0] * V[0, k] + M[i, 1] * V[1, k] + M[i, 2] * V[2, k]
            U[i, k] = u
            norm += u * u
        norm = np.sqrt(norm)
        sv[k] = norm
        for i in range(3):
            U[i, k] /= max(norm, 1e-300)
    U[0, 2] = U[1, 0] * U[2, 1] - U[2, 0] * U[1, 1]
    U[1, 2] = U[2, 0] * U[0, 1] - U[0, 0] * U[2, 1]
    U[2, 2] = U[0, 0] * U[1, 1] - U[1, 0] * U[0, 1]
    s3 = 0.0
    for i in range(3):
        s3 += U[i, 2] * (M[i, 0] * V[0, 2] + M[i, 1] * V[1, 2] + M[i, 2] * V[2, 2])
    sv[2] = s3
    for k in range(3):
        i = 0 if k < 2 else 1
        j = 1 if k == 0 else 2
        for r in range(3):
            for q in range(3):
                Q[r, q] = (U[r, i] * V[q, j] - U[r, j] * V[q, i]) * inv_sqrt2
        for a in range(8):
            for r in range(3):  # (T Q^T)[a, r] = sum_q T[a, q] Q[r, q]
                G[a, r, k] = t[a, 0] * Q[r, 0] + t[a, 1] * Q[r, 1] + t[a, 2] * Q[r, 2]
        c[k] = 2.0 / max(sv[i] + sv[j], 1e-12)
    for k in range(3):
        for q in range(3):
            s = 0.0
            for a in range(8):
                for r in range(3):
                    s += G[a, r, k] * G[a, r, q]
            gram[k, q] = s
    ge = vals[0]  # ev is no longer needed
    _sym_eig3(gram, ge, gv)
    for i in range(3):
        for j in range(3):
            root[i, j] = 0.0
            inv_root[i, j] = 0.0
    for k in range(3):
        sq = np.sqrt(max(ge[k], 1e-300))
        for i in range(3):
            for j in range(3):
                root[i, j] += gv[i, k] * sq * gv[j, k]
                inv_root[i, j] += gv[i, k] / sq * gv[j, k]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += root[i, k] * c[k] * root[k, j]
            K[i, j] = s
    ke = vals[1]  # sv is no longer needed
    _sym_eig3(K, ke, kw)
    for i in range(3):  # inv_root W sqrt(clip(lam))
        for k in range(3):
            s = 0.0
            for j in range(3):
                s += inv_root[i, j] * kw[j, k]
            lam = max(ke[k], 0.0)
            if project:
                lam = min(lam, 1.0)
            Wt[i, k] = s * np.sqrt(lam)
    for a in range(8):
        for r in range(3):
            for k in range(3):
                out[3 * a + r, k] = (
                    G[a, r, 0] * Wt[0, k] + G[a, r, 1] * Wt[1, k] + G[a, r, 2] * Wt[2, k]
                )


def _twist_elements(x: Array, targets: Array, project: bool, out: Array) -> None:
    """:func:`_twist_one` of every element: x, targets (m, 8, 3), out (m, 24, 3)."""
    m = x.shape[0]
    for block in numba.prange((m + KERNEL_BLOCK - 1) // KERNEL_BLOCK):
        work = np.empty((TWIST_WORK + 8, 3, 3))
        for e in range(block * KERNEL_BLOCK, min(m, (block + 1) * KERNEL_BLOCK)):
            _twist_one(x[e], targets[e], project, out[e], work)


def _area_normal(
    xc: Array, q: Array, target: float, w_a: float, out: Array, F: Array, P: Array, n: Array
) -> None:
    """The area term's sqrt(w_a) g (24,) of one element (corners xc (8, 3) centred, in-plane
    frame q (8, 2)): g = Q n^T, n the constraint set's unit normal at F's projection P
    (sim/area.py ``area_normal_factors`` is the reference). F, P (3, 2), n (6,): scratch."""
    for i in range(3):
        for k in range(2):
            s = 0.0
            for a in range(8):
                s += xc[a, i] * q[a, k]
            F[i, k] = s
    _area_project(F, target, P)
    p00, p01, p02 = P[0, 0], P[1, 0], P[2, 0]
    p10, p11, p12 = P[0, 1], P[1, 1], P[2, 1]
    m0 = p01 * p12 - p02 * p11
    m1 = p02 * p10 - p00 * p12
    m2 = p00 * p11 - p01 * p10
    mn = max(np.sqrt(m0 * m0 + m1 * m1 + m2 * m2), 1e-300)
    m0, m1, m2 = m0 / mn, m1 / mn, m2 / mn
    # [p1 x m, m x p0], F's entries column by column
    n[0] = p11 * m2 - p12 * m1
    n[1] = p12 * m0 - p10 * m2
    n[2] = p10 * m1 - p11 * m0
    n[3] = m1 * p02 - m2 * p01
    n[4] = m2 * p00 - m0 * p02
    n[5] = m0 * p01 - m1 * p00
    norm = 0.0
    for k in range(6):
        norm += n[k] * n[k]
    scale = np.sqrt(w_a) / max(np.sqrt(norm), 1e-300)
    for a in range(8):
        for i in range(3):
            out[3 * a + i] = (q[a, 0] * n[i] + q[a, 1] * n[3 + i]) * scale


def _cell_elements(
    cell_elements: NDArray[np.int64],
    hexes: NDArray[np.int64],
    positions: Array,
    centres: Array,
    element_nodes: NDArray[np.int64],
    hat_table: Array,
    hat_row: NDArray[np.int64],
    targets: Array,
    root_w: Array,
    warp: Array,
    warp_scale: float,
    has_area: bool,
    inplane: Array,
    area_weights: Array,
    area_targets: Array,
    out: Array,
) -> None:
    """out[c] (24, 24) = sum over cell c's elements of P_e^T H_e P_e, H_e = w (N (x) I_3) -
    the projected twists - the relieved warp mode + the area normal (sim/coarse.py
    ``_cell_blocks`` is the numpy reference; rows and columns 6 k + d, node k, dof d: the
    translation, then the rotation). Pads (index m) are skipped.

    P_e's rotation column block of corner a and node k is -[v]x with v = phi_ak (x_a - c_k), so
    the products are taken on the vectors v: ([a]x^T [b]x = (a . b) I - b a^T, (-[v]x)^T c = v x c)
    rather than on 3 x 3 blocks."""
    m = hexes.shape[0]
    n_cells, per_cell = cell_elements.shape
    for cell in numba.prange(n_cells):
        A = np.zeros((24, 24))
        x = np.empty((8, 3))
        xc = np.empty((8, 3))
        v = np.empty((8, 4, 3))
        rho = np.empty((8, 4, 3))
        pc = np.empty((8, 4))
        B = np.empty((24, 3))
        C = np.empty((24, 7))
        Pc = np.empty((24, 7))
        work = np.empty((TWIST_WORK + 8, 3, 3))
        Z = np.empty((3, 3))
        mean_v = np.empty(3)
        F = np.empty((3, 2))
        P = np.empty((3, 2))
        n6 = np.empty(6)
        for slot in range(per_cell):
            e = cell_elements[cell, slot]
            if e >= m:
                continue
            rw = root_w[e]
            for a in range(8):
                for i in range(3):
                    x[a, i] = positions[hexes[e, a], i]
            for i in range(3):
                mean = 0.0
                for a in range(8):
                    mean += x[a, i]
                mean /= 8.0
                for a in range(8):
                    xc[a, i] = x[a, i] - mean
            phi = hat_table[hat_row[e]]
            for k in range(4):
                node = element_nodes[e, k]
                mean_p = 0.0
                mean_v[:] = 0.0
                for a in range(8):
                    f = phi[a, k]
                    mean_p += f
                    for i in range(3):
                        v[a, k, i] = f * (x[a, i] - centres[node, i])
                        mean_v[i] += v[a, k, i]
                for a in range(8):
                    pc[a, k] = (phi[a, k] - mean_p / 8.0) * rw
                    for i in range(3):
                        rho[a, k, i] = (v[a, k, i] - mean_v[i] / 8.0) * rw
            # the constant part w N (x) I_3, from the centred, weighted columns
            for k in range(4):
                for n in range(k, 4):
                    s = 0.0
                    for a in range(8):
                        s += pc[a, k] * pc[a, n]
                    for d in range(3):
                        A[6 * k + d, 6 * n + d] += s
                        if n != k:
                            A[6 * n + d, 6 * k + d] += s
            for k in range(4):
                for n in range(4):
                    t0 = 0.0
                    t1 = 0.0
                    t2 = 0.0
                    for a in range(8):
                        t0 += pc[a, k] * rho[a, n, 0]
                        t1 += pc[a, k] * rho[a, n, 1]
                        t2 += pc[a, k] * rho[a, n, 2]
                    # translation (k, d) x rotation (n, j): -[tau]x[d, j]
                    r0 = 6 * k
                    c0 = 6 * n + 3
                    A[r0 + 0, c0 + 1] += t2
                    A[r0 + 0, c0 + 2] -= t1
                    A[r0 + 1, c0 + 0] -= t2
                    A[r0 + 1, c0 + 2] += t0
                    A[r0 + 2, c0 + 0] += t1
                    A[r0 + 2, c0 + 1] -= t0
                    A[c0 + 1, r0 + 0] += t2
                    A[c0 + 2, r0 + 0] -= t1
                    A[c0 + 0, r0 + 1] -= t2
                    A[c0 + 2, r0 + 1] += t0
                    A[c0 + 0, r0 + 2] += t1
                    A[c0 + 1, r0 + 2] -= t0
            for k in range(4):
                for n in range(k, 4):
                    Z[:] = 0.0  # sum_a rho_an rho_ak^T
                    for a in range(8):
                        for i in range(3):
                            for j in range(3):
                                Z[i, j] += rho[a, n, i] * rho[a, k, j]
                    trace = Z[0, 0] + Z[1, 1] + Z[2, 2]
                    for i in range(3):
                        for j in range(3):
                            val = -Z[i, j]
                            if i == j:
                                val += trace
                            A[6 * k + 3 + i, 6 * n + 3 + j] += val
                            if n != k:
                                A[6 * n + 3 + j, 6 * k + 3 + i] += val
            # the softened directions: the twists (and the relieved warp mode) off, the normal on
            _twist_one(xc, targets[e], True, B, work)
            for col in range(3):
                for q in range(24):
                    C[q, col] = B[q, col] * rw
            n_cols = 3
            if warp_scale != 0.0:
                for col in range(3):
                    for q in range(24):
                        C[q, 3 + col] = warp[q, col] * (warp_scale * rw)
                n_cols = 6
            n_all = n_cols
            if has_area:
                _area_normal(
                    xc, inplane[e], area_targets[e], area_weights[e], C[:, n_cols], F, P, n6
                )
                n_all = n_cols + 1
            for col in range(n_all):  # P_e^T C: phi^T c (translations), sum_a v_ak x c_a
                for k in range(4):
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    w0 = 0.0
                    w1 = 0.0
                    w2 = 0.0
                    for a in range(8):
                        f = phi[a, k]
                        c_0 = C[3 * a, col]
                        c_1 = C[3 * a + 1, col]
                        c_2 = C[3 * a + 2, col]
                        s0 += f * c_0
                        s1 += f * c_1
                        s2 += f * c_2
                        w0 += v[a, k, 1] * c_2 - v[a, k, 2] * c_1
                        w1 += v[a, k, 2] * c_0 - v[a, k, 0] * c_2
                        w2 += v[a, k, 0] * c_1 - v[a, k, 1] * c_0
                    Pc[6 * k, col] = s0
                    Pc[6 * k + 1, col] = s1
                    Pc[6 * k + 2, col] = s2
                    Pc[6 * k + 3, col] = w0
                    Pc[6 * k + 4, col] = w1
                    Pc[6 * k + 5, col] = w2
            for p in range(24):
                for q in range(p, 24):
                    s = 0.0
                    for col in range(n_cols):
                        s -= Pc[p, col] * Pc[q, col]
                    if has_area:
                        s += Pc[p, n_cols] * Pc[q, n_cols]
                    A[p, q] += s
                    if q != p:
                        A[q, p] += s
        out[cell] = A


def _cache_writable() -> bool:
    """Whether numba can cache here: next to this file, or in numba's user cache. Where
    neither is writable it refuses ``cache=True`` at decoration (RuntimeError "no locator
    available"); the kernels are then compiled in every process instead."""
    try:
        numba.njit(cache=True)(_scatter)
    except RuntimeError:
        return False
    return True


if AVAILABLE:
    # error_model="numpy": a division by zero gives inf/nan as the numpy reference does
    _CACHE = _cache_writable()
    _serial = numba.njit(cache=_CACHE, error_model="numpy")
    _parallel = numba.njit(parallel=True, cache=_CACHE, error_model="numpy")
    _sym_eig3 = numba.njit(cache=_CACHE, inline="always", error_model="numpy")(_sym_eig3)
    _area_project = _serial(_area_project)
    _area_normal = _serial(_area_normal)
    _twist_one = _serial(_twist_one)
    _local_kernel: Any = _parallel(_local_elements)
    _scatter_kernel: Any = _serial(_scatter)
    _twist_kernel: Any = _parallel(_twist_elements)
    _cell_kernel: Any = _parallel(_cell_elements)
    _csr_kernel: Any = _parallel(_csr_rows)
    _restrict_kernel: Any = _parallel(_restrict_rows)
    _prolong_kernel: Any = _parallel(_prolong_rows)


def _area_arrays(area: AreaTerm | None) -> tuple[Array, Array, Array]:
    """The area term's (inplane, weights, targets), or one-element stand-ins without it (the
    kernels take arrays either way; ``has_area`` tells them not to read these)."""
    if area is None:
        return np.zeros((1, 8, 2)), np.zeros(1), np.zeros(1)
    return area.inplane, area.weights, area.targets


def evaluate(
    positions: Array,
    hexes: NDArray[np.int64],
    targets: Array,
    weights: Array,
    warp_mode: Array,
    warp_relief: float,
    area: AreaTerm | None,
    out: Evaluation | None = None,
) -> Evaluation:
    """The local step of every element at once.

    Args:
        positions: (n, 3) mm. hexes: (m, 8). targets: (m, 8, 3) centred targets, mm.
        weights: (m,). warp_mode: (8,) the hex's warp mode b. warp_relief: 1 - its weight.
        area: the model's AreaTerm (inplane (m, 8, 2), weights (m,), targets (m,)) or None.
        out: arrays to write the results into (every entry is written), shaped as returned.

    Returns:
        R (m, 3, 3), per-element energy (m,) (pins not included), weighted (m, 8, 3) and the
        (m,) flags of the elements the caller must redo with the SVD.
    """
    R, energy, weighted, bad = evaluation_arrays(len(hexes)) if out is None else out
    inplane, area_w, area_t = _area_arrays(area)
    _local_kernel(
        np.ascontiguousarray(positions), hexes, targets, weights, warp_mode, float(warp_relief),
        area is not None, inplane, area_w, area_t, R, weighted, energy, bad,
    )  # fmt: skip
    return R, energy, weighted, bad


def evaluation_arrays(m: int) -> Evaluation:
    """Room for one :func:`evaluate` of m elements."""
    return np.empty((m, 3, 3)), np.empty(m), np.empty((m, 8, 3)), np.empty(m, dtype=np.bool_)


def scatter(
    vectors: Array, hexes: NDArray[np.int64], n_vertices: int, out: Array | None = None
) -> Array:
    """(n, 3): the corner vectors (m, 8, 3) summed into their vertices (into ``out``)."""
    out = np.empty((n_vertices, 3)) if out is None else out
    _scatter_kernel(np.ascontiguousarray(vectors), hexes, out)
    return out


def csr_product(matrix: sp.csr_matrix, x: Array, out: Array) -> Array:
    """``matrix @ x`` for (n, 3) x, into ``out`` (n, 3): rows in parallel, each summed in the
    order of its entries (as scipy's product sums them; bit for bit where neither fuses a
    multiply and an add, as on x86-64)."""
    rows, cols = matrix.shape
    if matrix.format != "csr" or x.shape != (cols, 3) or out.shape != (rows, 3):
        # the kernel does not check its bounds
        raise ValueError(
            f"csr_product: a CSR matrix, x ({cols}, 3) and out ({rows}, 3), got "
            f"{matrix.format} {matrix.shape}, x {x.shape}, out {out.shape}"
        )
    _csr_kernel(matrix.indptr, matrix.indices, matrix.data, np.ascontiguousarray(x), out)
    return out


def _transfer(
    kernel: Any, hats: sp.csr_matrix, vectors: Array, positions: Array, centres: Array,
    shapes: tuple[tuple[int, int], ...], out_shape: tuple[int, int],
) -> Array:  # fmt: skip
    """Run a coarse transfer kernel after checking the bounds it does not check: ``hats`` CSR
    and (vectors, positions, centres) shaped as ``shapes``."""
    got = (vectors.shape, positions.shape, centres.shape)
    if hats.format != "csr" or got != shapes:
        raise ValueError(
            f"coarse transfer: CSR hats {hats.shape} need (vectors, positions, centres) "
            f"{shapes}, got {hats.format} hats and {got}"
        )
    out = np.empty(out_shape)
    kernel(
        hats.indptr, hats.indices, hats.data, np.ascontiguousarray(vectors),
        np.ascontiguousarray(positions), np.ascontiguousarray(centres), out,
    )  # fmt: skip
    return out


def restrict(phi_t: sp.csr_matrix, q: Array, positions: Array, centres: Array) -> Array:
    """(nc, 6) the compiled ``CoarseSpace.restrict``: phi_t (nc, n) the hats' transpose (CSR),
    q and positions (n, 3), centres (nc, 3) mm."""
    nc, n = phi_t.shape
    return _transfer(
        _restrict_kernel, phi_t, q, positions, centres, ((n, 3),) * 2 + ((nc, 3),), (nc, 6)
    )


def prolong(phi: sp.csr_matrix, y: Array, positions: Array, centres: Array) -> Array:
    """(n, 3) the compiled ``CoarseSpace.prolong``: phi (n, nc) the hats (CSR), y (nc, 6) node
    motions (translation, rotation), positions (n, 3), centres (nc, 3) mm."""
    n, nc = phi.shape
    return _transfer(
        _prolong_kernel, phi, y, positions, centres, ((nc, 6), (n, 3), (nc, 3)), (n, 3)
    )


def twist_factors(x: Array, targets: Array, project: bool = True) -> Array:
    """(m, 24, 3) the compiled ``sim.hessian.twist_factors`` (same arguments, same B B^T;
    B's columns may differ by signs and a rotation within equal eigenvalues)."""
    out = np.empty((len(x), 24, 3))
    _twist_kernel(np.ascontiguousarray(x), np.ascontiguousarray(targets), bool(project), out)
    return out


def cell_blocks(
    cell_elements: NDArray[np.int64],
    hexes: NDArray[np.int64],
    positions: Array,
    centres: Array,
    element_nodes: NDArray[np.int64],
    hat_table: Array,
    hat_row: NDArray[np.int64],
    targets: Array,
    root_w: Array,
    warp: Array,
    warp_scale: float,
    area: AreaTerm | None,
) -> Array:
    """(cells, 24, 24) the compiled ``CoarseSpace._cell_blocks`` over every cell at once.

    Args:
        cell_elements: (cells, per_cell) each cell's elements, padded with m.
        hexes: (m, 8). positions: (n, 3) mm. centres: (nc, 3) mm. element_nodes: (m, 4).
        hat_table: (r, 8, 4) the hats; hat_row: (m,) each element's row of it.
        targets: (m, 8, 3) mm. root_w: (m,) sqrt(w).
        warp: (24, 3) the warp mode's columns b (x) e_d. warp_scale: sqrt(warp relief).
        area: the model's AreaTerm or None.
    """
    out = np.empty((len(cell_elements), 24, 24))
    inplane, area_w, area_t = _area_arrays(area)
    _cell_kernel(
        np.ascontiguousarray(cell_elements), hexes, np.ascontiguousarray(positions), centres,
        element_nodes,
        hat_table, hat_row, targets, root_w, np.ascontiguousarray(warp), float(warp_scale),
        area is not None, inplane, area_w, area_t, out,
    )  # fmt: skip
    return out


def warm() -> float:
    """Compile every kernel into numba's cache (next to this file) on a one-element input,
    so the first build does not pay for it; returns the seconds it took (0 without numba)."""
    if not AVAILABLE:
        return 0.0
    import time

    t0 = time.perf_counter()
    corners = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        dtype=np.float64,
    )
    hexes = np.arange(8, dtype=np.int64)[None]
    centred = (corners - corners.mean(axis=0))[None]
    ones = np.ones(1)
    inplane = centred[:, :, :2] / 4.0

    for area in (None, AreaTerm(inplane, ones, ones)):
        evaluate(corners, hexes, centred, ones, np.ones(8) / 8, 0.5, area)
        cell_blocks(
            np.zeros((1, 1), dtype=np.int64), hexes, corners, np.zeros((4, 3)),
            np.arange(4, dtype=np.int64)[None], np.full((1, 8, 4), 0.25),
            np.zeros(1, dtype=np.int64), centred, ones,
            np.zeros((24, 3)), 0.5, area,
        )  # fmt: skip
    scatter(centred, hexes, 8)
    csr_product(sp.identity(8, format="csr"), corners, np.empty((8, 3)))
    twist_factors(centred, centred)
    hats = sp.csr_matrix(np.full((8, 4), 0.25))
    restrict(hats.T.tocsr(), corners, corners, np.zeros((4, 3)))
    prolong(hats, np.zeros((4, 6)), corners, np.zeros((4, 3)))
    return time.perf_counter() - t0


def main() -> None:
    """scripts/install.sh: compile the kernels once and say how long it took."""
    print(f"numba kernels compiled in {warm():.1f} s" if AVAILABLE else "numba is not installed")


if __name__ == "__main__":
    main()

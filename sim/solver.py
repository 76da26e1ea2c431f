"""Shape-matching solver (paper Eq. 1-2): L-BFGS (default) or Anderson acceleration.

E(V) = sum_i w_i || M^1/2 (V_i - V'_i) ||^2, M = N - (1 - WARP_WEIGHT) b b^T with N = I_8 - 1/8
(Eq. 1's centring) and b the hex's warp mode (see WARP_WEIGHT; WARP_WEIGHT = 1 is Eq. 1), where
V'_i is element i's target shape rotated onto it (the projection), plus the in-plane area term
of :mod:`shrinkfold.sim.area` when the model has a Poisson's ratio (a projection too, so
everything below holds for it). Local step: the best-fit rotation of every element at once
(batched polar iteration). Global step: one sparse SPD solve with the matrix
L = sum_i w_i S_i^T M S_i (+ the area term's w_a Q Q^T), factorised once where a method needs
it (CHOLMOD with a fill-reducing ordering, scipy's SuperLU as the fallback).

Plain local/global iteration barely folds a thin film (bending is the softest mode), so Anderson
acceleration of the fixed-point map x -> global(local(x)) was the core; a step is accepted only if
it lowers the energy, else the plain step (which never raises it) is taken and the history reset.
Convergence: the gradient norm ||L x - b(R(x))|| below ``tol`` times its initial value.

``method="lbfgs"`` (the default) instead minimises E(x) = min_R E(x, R) by L-BFGS with the
prefactored L as the initial inverse-Hessian approximation (Liu, Bouaziz and Kavan 2017,
"Quasi-Newton methods for real-time simulation of hyperelastic materials"): the two-loop recursion
applies L^-1 with one CHOLMOD solve, and an Armijo backtracking line search on E (one local step
per trial) keeps the energy monotone. On connected 25-50 mm parts, where Anderson plateaus near
1e-4 of the initial gradient (soft bending modes), it converges in a fraction of the iterations.
With an empty history the direction is exactly the local/global step, which never raises E, so
it is also the fallback when a quasi-Newton direction fails.

``hessian_every`` replaces L^-1 as H0 by a Newton-type inverse that knows the rotations: the
two-level one of :mod:`shrinkfold.sim.coarse` (the projected Hessian on a 2 mm coarse space plus
diag(L)^-1; the default of the builds) or the full projected Hessian of
:mod:`shrinkfold.sim.hessian`. L is then factorised only if a step falls back to the
local/global direction.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from shrinkfold.sim import kernels
from shrinkfold.sim.area import area_projection
from shrinkfold.sim.coarse import CoarseSpace, two_level_inverse
from shrinkfold.sim.hessian import HessianAssembler
from shrinkfold.sim.model import AreaTerm, Model

Array = NDArray[np.float64]

Method = Literal["anderson", "lbfgs"]
#: L-BFGS's Newton-type H0: the projected Hessian on a coarse space plus diag(L)^-1
#: (two-level), or the full projected Hessian.
Newton = Literal["two-level", "full"]

#: Armijo sufficient-decrease constant and the most halvings of the step per iteration.
ARMIJO_C = 1e-4
MAX_BACKTRACKS = 12

#: ``hessian_every`` value that balances factorisation and iteration time (see solve).
HESSIAN_AUTO = -1
#: Fewest accepted steps between two factorisations of the projected Hessian under AUTO.
HESSIAN_MIN_STEPS = 5
#: AUTO refreshes once the steps since the last refresh cost this many times as much as it.
HESSIAN_BALANCE = 2.0
#: A refresh's cost in energy evaluations (local steps), the unit AUTO counts in so that a
#: solve does not depend on the machine's speed or load. Two-level: a tuned figure rather
#: than the measured one (a refresh costs about 22-25 evaluations at 50 mm, the area term
#: included), because the fresher coarse Hessian saves steps: 7 / 14 / 24 / 40 took
#: 279 / 295 / 337 / 385 steps and 31.8 / 31.2 / 34.2 / 39.2 s on the 50 mm benchmark film.
#: Full: its factor grows faster than n, about one evaluation per 700 elements (measured
#: 23 s against 0.17 s per step at 92k elements).
TWO_LEVEL_REFRESH_EVALUATIONS = 7.0
#: The same, measured (a two-level refresh costs about 20 energy evaluations on the gentle bowl,
#: 10k elements, as at 50 mm): for a solve warm-started near its fold, where a fresher coarse
#: Hessian saves few steps. A warm trial of the gentle bowl's loop: 6.1 s against 8.7 s at 7,
#: 68 steps against 65.
WARM_REFRESH_EVALUATIONS = 20.0
FULL_REFRESH_ELEMENTS_PER_EVALUATION = 700.0
#: AUTO uses the projected Hessian up to this many elements. Its 3n x 3n factor grows faster
#: than the steps it saves: on the benchmark film it is 1.3x faster at 50 mm (23k elements,
#: 43 s against 55 s) and 2.4x slower at 100 mm (92k elements, 470 s against 195 s, 3.4 GB).
HESSIAN_MAX_ELEMENTS = 40_000
#: Coarse-cell edge of the two-level H0, mm (4 element columns at 0.5 mm). On the 50 mm
#: benchmark film: 1 mm cells take the same 215 steps in 1.3x the time, 4 mm cells 241 steps
#: in 1.1x the time.
COARSE_CELL_MM = 2.0

#: The 8x8 centring matrix N of Eq. 1.
N8 = np.eye(8) - np.full((8, 8), 1.0 / 8.0)
#: The hex's warp mode: the corners' signs of x y in the rest frame (vertex order of
#: sim/mesh.py), unit length. No rest or target shape has a part along it (they are boxes).
WARP_MODE = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0]) / np.sqrt(8.0)
#: The weight of the warp mode in E (1 = the paper's |N X - T R^T|^2). One rotation per hex
#: cannot follow a twist of the film: the hex warps (its corners' normal offsets go as x y),
#: and the paper's E charges that warp ~(h / t)^2 times what the twist costs, so a fold across
#: the grid's diagonal is up to 3.8x stiffer than one along it at 0.5 mm elements (sim/
#: docs/simulation.md, "Grid anisotropy"). The twist's strain is carried by the other modes:
#: at weight 0 a hex's energy no longer depends on the fold's direction, but the mode would
#: be free (hourglass); 0.05 keeps it stiff enough and the anisotropy under 1.14x. M acts on
#: the corner index, so the in-plane x y modes (a hex's own in-plane bend, its keystone) are
#: relieved alike: weighting the normal component alone would make M depend on the rotation.
WARP_WEIGHT = 0.05


def weighted_centring(warp_weight: float) -> Array:
    """The 8x8 metric M = N - (1 - warp_weight) b b^T of the element energy
    |M^1/2 (X - T R^T)|^2 (b = :data:`WARP_MODE`; M = N for weight 1)."""
    return np.asarray(N8 - (1.0 - warp_weight) * np.outer(WARP_MODE, WARP_MODE))


#: Elements per block of the local step: a block's temporaries (about 30 arrays of 9 x block
#: float64) stay in the CPU cache; over all 90k elements of a 100 mm film at once they do not,
#: and every numpy pass then runs at memory speed (measured 2x slower per element).
LOCAL_BLOCK = 8192

#: Elements per chunk of L's assembly (:func:`assemble_vertex_matrix`): 64 entries each.
ASSEMBLY_CHUNK = 16384

#: Newton iterations of the polar decomposition at most, cold and warm-started.
POLAR_ITERATIONS = 12
#: Stop when no entry of the iterate moved more than this (quadratic convergence: the
#: orthogonality error is then about its square).
POLAR_STEP_TOL = 1e-9


def polar_rotations(M: Array) -> Array:
    """Rotation factors of the polar decompositions of M (m, 3, 3), vectorised.

    Scaled Newton iteration X <- (g X + X^-T / g) / 2, g = |det X|^(-1/3), on the nine entries
    as separate arrays (numpy's batched SVD costs about 4 us per 3x3 here, this well under 1 us),
    until the iterate stops moving: five or six iterations for a film's elements. (Starting from
    the last solve's rotations saves two of them but costs as much in the two extra products.)
    Elements that have not converged, or whose M is inverted or singular, fall back to the SVD.
    """
    a = M.reshape(-1, 9).T.copy()
    c = np.empty_like(a)
    step = np.full(a.shape[1], np.inf)
    for _ in range(POLAR_ITERATIONS):
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
        c[0] = a4 * a8 - a5 * a7
        c[1] = a5 * a6 - a3 * a8
        c[2] = a3 * a7 - a4 * a6
        c[3] = a2 * a7 - a1 * a8
        c[4] = a0 * a8 - a2 * a6
        c[5] = a1 * a6 - a0 * a7
        c[6] = a1 * a5 - a2 * a4
        c[7] = a2 * a3 - a0 * a5
        c[8] = a0 * a4 - a1 * a3
        det = a0 * c[0] + a1 * c[1] + a2 * c[2]
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        cube_root = np.cbrt(np.abs(det))  # 1 / g
        new = a * (0.5 / cube_root) + c * (0.5 * cube_root / det)
        step = np.abs(new - a).max(axis=0)
        a = new
        if step.max() < POLAR_STEP_TOL:
            break
    R = np.ascontiguousarray(a.T).reshape(-1, 3, 3)
    det_r = (
        a[0] * (a[4] * a[8] - a[5] * a[7])
        - a[1] * (a[3] * a[8] - a[5] * a[6])
        + a[2] * (a[3] * a[7] - a[4] * a[6])
    )
    bad = ~(step < POLAR_STEP_TOL) | (det_r < 0.5)
    if bad.any():
        U, _, Vt = np.linalg.svd(M[bad])
        d = np.linalg.det(U @ Vt)
        U[:, :, 2] *= d[:, None]
        R[bad] = U @ Vt
    return R


def _area_part(area: AreaTerm, block: slice | NDArray[np.int64], x: Array) -> tuple[Array, Array]:
    """The area term of the elements ``block`` at their centred corners ``x`` (k, 8, 3): its
    energies (k,) and its share w_a Q P^T (k, 8, 3) of the right-hand side's corner vectors."""
    Q = area.inplane[block]
    P, distance = area_projection(np.matmul(x.transpose(0, 2, 1), Q), area.targets[block])
    w_a = area.weights[block]
    P *= w_a[:, None, None]
    return w_a * distance, np.matmul(Q, P.transpose(0, 2, 1))


@dataclass
class State:
    """What changes during a solve: vertex positions (n, 3) mm and element rotations (m, 3, 3)."""

    positions: Array
    rotations: Array | None = None


@dataclass
class SolveResult:
    """Outcome of :meth:`ShapeMatchingSolver.solve`."""

    state: State
    iterations: int
    converged: bool
    energy: list[float]
    grad_norm: list[float]
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    stalled: bool = False


def assemble_vertex_matrix(
    hexes: NDArray[np.int64],
    element_blocks: Callable[[slice], Array],
    n_vertices: int,
    chunk: int = ASSEMBLY_CHUNK,
) -> sp.csc_matrix:
    """The (n, n) sum of the elements' (8, 8) blocks on their corners, in chunks of ``chunk``
    elements: one COO of all the blocks at once (three 64 m arrays and scipy's conversion)
    peaked at 330 MB on the 100 mm benchmark film, over twice the matrix it makes.

    Args:
        hexes: (m, 8) vertex indices. element_blocks: the (k, 8, 8) blocks of a slice of
            the elements. n_vertices: n.
    """
    m = len(hexes)
    index = np.int32 if n_vertices < 2**31 else np.int64
    parts: list[sp.csc_matrix] = []
    for lo in range(0, max(m, 1), chunk):
        block = slice(lo, min(m, lo + chunk))
        h = hexes[block].astype(index)
        rows = np.repeat(h, 8, axis=1).reshape(-1)
        cols = np.tile(h, (1, 8)).reshape(-1)
        vals = element_blocks(block).reshape(-1)
        parts.append(sp.csc_matrix((vals, (rows, cols)), shape=(n_vertices, n_vertices)))
    while len(parts) > 1:  # summed pairwise: each entry is copied log2(chunks) times, not chunks
        pairs = [a + b for a, b in zip(parts[0::2], parts[1::2], strict=False)]
        parts = pairs + ([parts[-1]] if len(parts) % 2 else [])
    return parts[0]


def piece_pins(L: sp.spmatrix, rest: Array) -> NDArray[np.int64]:
    """One vertex per connected component of L's graph: nearest its bottom-face centre."""
    from scipy.sparse.csgraph import connected_components

    count, labels = connected_components(L, directed=False)
    pins = []
    for c in range(count):
        members = np.flatnonzero(labels == c)
        low = members[rest[members, 2] <= rest[members, 2].min() + 1e-9]
        centre = rest[members, :2].mean(axis=0)
        pins.append(int(low[np.argmin(np.linalg.norm(rest[low, :2] - centre, axis=1))]))
    return np.asarray(pins, dtype=np.int64)


def _dot(a: Array, b: Array) -> float:
    """Euclidean inner product of two same-shape arrays. einsum, not BLAS: OpenBLAS's threaded
    level-1 kernels (and np.vdot on CHOLMOD's Fortran-ordered output) cost milliseconds on a
    loaded machine, einsum microseconds."""
    return float(np.einsum("ij,ij->", a, b))


def _is_stalled(energies: list[float], window: int) -> bool:
    """The energy fell by less than 1e-9 of itself over the last ``window`` iterations."""
    if not window or len(energies) <= window:
        return False
    return energies[-window - 1] - energies[-1] <= 1e-9 * max(energies[-1], 1e-300)


#: CHOLMOD's mode for L where it is factorised (H0 = L^-1, Anderson, the local/global
#: fallback), solved once or twice per step for hundreds of steps per factorisation: its
#: simplicial solves are faster than the supernodal ones on a film's pattern (100 mm
#: benchmark: 53 against 60 ms per solve, the whole solve 198 against 219 s), for a
#: slower factorisation (5.4 against 2.8 s). The Hessians, refactorised often, keep CHOLMOD's
#: own choice ("auto").
FINE_FACTOR_MODE = "simplicial"


class _Factor:
    """A prefactorised SPD matrix: CHOLMOD (``mode``: "auto", CHOLMOD's own choice, or
    "supernodal" or "simplicial") if scikit-sparse is installed, else SuperLU."""

    def __init__(self, matrix: sp.csc_matrix, mode: str = "auto") -> None:
        self.backend: str
        try:
            from sksparse.cholmod import cholesky

            try:  # nested dissection: 30 % less fill than AMD on a film, 25 % faster solves
                self._solve: Callable[[Array], Array] = cholesky(
                    matrix, ordering_method="metis", mode=mode
                )
                self.backend = "cholmod-metis"
            except Exception:  # a CHOLMOD built without METIS
                self._solve = cholesky(matrix, ordering_method="amd", mode=mode)
                self.backend = "cholmod-amd"
        except ImportError:  # pragma: no cover - the pinned install has scikit-sparse
            from scipy.sparse.linalg import splu

            lu = splu(matrix, permc_spec="COLAMD")
            self._solve = lu.solve
            self.backend = "superlu"

    def __call__(self, rhs: Array) -> Array:
        return np.asarray(self._solve(rhs))

    def refactor(self, matrix: sp.csc_matrix) -> None:
        """Factorise a matrix of the same pattern, reusing CHOLMOD's symbolic analysis."""
        if self.backend.startswith("cholmod"):
            self._solve.cholesky_inplace(matrix)  # type: ignore[attr-defined]
        else:  # pragma: no cover - the pinned install has scikit-sparse
            from scipy.sparse.linalg import splu

            self._solve = splu(matrix, permc_spec="COLAMD").solve


class ShapeMatchingSolver:
    """Validates and assembles L once (``__init__``; its factor is made on first use, see
    :attr:`factor`); :meth:`solve` runs from any state.

    Args:
        model: targets and weights.
        pin_weight: stiffness of the pins relative to the mean diagonal of L.

    One vertex per connected piece of film is held where it is (the translation null space of
    each piece): the one nearest the centre of the piece's bottom face.
    """

    def __init__(
        self, model: Model, pin_weight: float = 1.0, warp_weight: float = WARP_WEIGHT
    ) -> None:
        t0 = time.perf_counter()
        mesh = model.mesh
        hexes = mesh.hexes
        n = mesh.n_vertices
        self.model = model
        self.hexes = hexes
        self.weights = model.weights
        w = model.weights
        if not 0.0 < warp_weight <= 1.0:
            raise ValueError(f"warp_weight must be in (0, 1], got {warp_weight:g}")
        #: 1 - the warp mode's weight: what the energy takes off |N X - T R^T|^2 along b
        self.warp_relief = 1.0 - float(warp_weight)
        metric = weighted_centring(warp_weight)
        area = model.area

        def element_blocks(block: slice) -> Array:
            """(k, 8, 8) the elements' blocks of L: w M (+ the area term's w_a Q Q^T)."""
            blocks = w[block, None, None] * metric[None, :, :]
            if area is not None:
                Q = area.inplane[block]
                blocks += area.weights[block, None, None] * np.einsum("mak,mbk->mab", Q, Q)
            return blocks

        L = assemble_vertex_matrix(hexes, element_blocks, n)
        self.pins = piece_pins(L, mesh.vertices)
        self.pin_weight = float(pin_weight * L.diagonal().mean())
        k = len(self.pins)
        L = L + sp.coo_matrix((np.full(k, self.pin_weight), (self.pins, self.pins)), shape=(n, n))
        # symmetric to the last bit (the duplicates' sums may round differently at (i, j) and
        # (j, i)): the products below read L's CSC arrays as CSR
        self.L = ((L + L.T) * 0.5).tocsc()
        # row-major products (L @ x twice as fast as from CSC): L is symmetric, so its CSC
        # arrays are its CSR arrays, and the transpose shares them (no second copy of L)
        self._L_products = self.L.T
        self.pin_position = mesh.vertices[self.pins].copy()
        #: (n,) 1 / diag L: the fine level of the two-level H0 (:meth:`two_level_inverse`)
        diagonal = np.asarray(self.L.diagonal())
        bad = np.flatnonzero(~(diagonal > 0.0))  # what L's factorisation here used to catch
        if bad.size:
            raise ValueError(
                f"L is not positive definite: diagonal entry {bad[0]} is {diagonal[bad[0]]:g}"
            )
        self.diagonal_inverse: Array = 1.0 / diagonal
        self._factor: _Factor | None = None
        self._hessian: HessianAssembler | None = None
        self._hessian_factor: _Factor | None = None
        self._coarse: CoarseSpace | None = None
        self.timings: dict[str, float] = {"factor": time.perf_counter() - t0}

    @property
    def factor(self) -> _Factor:
        """L's Cholesky factor, made on first use: the local/global step, H0 = L^-1 and
        Anderson need it; the two-level H0 of the builds does not (its fine level is diag L),
        and a solve that never falls back to the local/global step never pays for it (100 mm
        benchmark film: 5 s and 190 MB)."""
        if self._factor is None:
            t0 = time.perf_counter()
            self._factor = _Factor(self.L, mode=FINE_FACTOR_MODE)
            self.timings["factor"] += time.perf_counter() - t0
        return self._factor

    @property
    def factor_backend(self) -> str:
        """The backend of L's factor, or ``"none"`` while no step has needed it."""
        return self._factor.backend if self._factor is not None else "none"

    def retarget(self, model: Model) -> None:
        """Swap in a model with new targets (same mesh and weights): the factor is reused."""
        if model.mesh is not self.model.mesh or not np.array_equal(model.weights, self.weights):
            raise ValueError("retarget needs the same mesh and weights")
        self.model = model

    # -- the two steps ---------------------------------------------------------------------

    def _evaluate(
        self, positions: Array, out: kernels.Evaluation | None = None
    ) -> tuple[Array, float, Array]:
        """Rotations (m, 3, 3), energy (without the pins) and the weighted rotated targets
        w T R^T (+ the area term's share) (m, 8, 3) whose scatter is the global step's
        right-hand side: the compiled kernel (sim/kernels.py) where numba is there, with the
        elements it flags redone by the numpy reference and its SVD fallback. ``out``
        (:func:`kernels.evaluation_arrays`): where the rotations and projections go."""
        if not kernels.AVAILABLE:
            return self._evaluate_numpy(positions, out)
        R, energies, weighted, bad = kernels.evaluate(
            positions, self.hexes, self.model.targets, self.weights, WARP_MODE,
            self.warp_relief, self.model.area, out,
        )  # fmt: skip
        if bad.any():
            redo = np.flatnonzero(bad)
            R[redo], energies[redo], weighted[redo] = self._evaluate_block(positions, redo)
        return R, float(energies.sum()), weighted

    def _evaluate_numpy(
        self, positions: Array, out: kernels.Evaluation | None = None
    ) -> tuple[Array, float, Array]:
        """The numpy reference of :meth:`_evaluate`, in blocks of LOCAL_BLOCK elements."""
        m = len(self.hexes)
        R = np.empty((m, 3, 3)) if out is None else out[0]
        weighted = np.empty((m, 8, 3)) if out is None else out[2]
        energy = 0.0
        for lo in range(0, m, LOCAL_BLOCK):
            block = slice(lo, min(m, lo + LOCAL_BLOCK))
            R[block], energies, weighted[block] = self._evaluate_block(positions, block)
            energy += float(energies.sum())
        return R, energy, weighted

    def _evaluate_block(
        self, positions: Array, block: slice | NDArray[np.int64]
    ) -> tuple[Array, Array, Array]:
        """The local step of the elements ``block`` in numpy (np.take and einsum: 7x and 6x
        faster here than fancy indexing and mean over the corner axis): rotations (k, 3, 3),
        energies (k,) and weighted projections (k, 8, 3)."""
        targets, area = self.model.targets, self.model.area
        x = self.centred_corners(positions, block)
        T = targets[block]
        R_b = polar_rotations(np.matmul(x.transpose(0, 2, 1), T))
        rotated = np.matmul(T, R_b.transpose(0, 2, 1))
        if area is not None:  # before x is overwritten by its residual
            area_energies, area_weighted = _area_part(area, block, x)
        x -= rotated
        w = self.weights[block]
        energies = w * np.einsum("mai,mai->m", x, x)
        if self.warp_relief:  # the targets have no warp: b^T x is the corners' own
            warp = np.einsum("a,mai->mi", WARP_MODE, x)
            energies -= self.warp_relief * w * np.einsum("mi,mi->m", warp, warp)
        weighted = rotated * w[:, None, None]
        if area is not None:
            energies += area_energies
            weighted += area_weighted
        return R_b, energies, weighted

    def residual_corners(self, positions: Array) -> Array:
        """(m, 8, 3) half of each element's energy gradient per unit of its weight w (the area
        weight is proportional to w): the corners minus their projection."""
        _, _, weighted = self._evaluate(positions)
        x = self.centred_corners(positions, slice(None))
        w = np.where(self.weights > 0, self.weights, 1.0)
        grad = x
        if self.warp_relief:  # M x: the warp mode's part relieved
            warp = np.einsum("a,mai->mi", WARP_MODE, x)
            grad = x - self.warp_relief * WARP_MODE[None, :, None] * warp[:, None, :]
        area = self.model.area
        if area is not None:
            Q = area.inplane
            grad = grad + np.einsum("mak,mbk,mbi->mai", Q, Q, x) * (area.weights / w)[:, None, None]
        return np.asarray(grad - weighted / w[:, None, None])

    def centred_corners(self, positions: Array, elements: slice | NDArray[np.int64]) -> Array:
        """(k, 8, 3) corner positions of ``elements`` about each element's centre, mm."""
        x = np.take(positions, self.hexes[elements], axis=0)
        x -= np.einsum("mai->mi", x)[:, None, :] / 8.0
        return x

    def scatter_corners(
        self,
        vectors: Array,
        elements: slice | NDArray[np.int64] = slice(None),
        out: Array | None = None,
    ) -> Array:
        """(n, 3): per-corner vectors (k, 8, 3) of ``elements`` summed into their vertices
        (into ``out``)."""
        n = self.L.shape[0]
        if kernels.AVAILABLE and isinstance(elements, slice) and elements == slice(None):
            return kernels.scatter(vectors, self.hexes, n, out)
        corners = self.hexes[elements].reshape(-1)
        out = np.empty((n, 3)) if out is None else out
        for i in range(3):
            out[:, i] = np.bincount(corners, weights=vectors[:, :, i].reshape(-1), minlength=n)
        return out

    def _scatter(self, weighted: Array, out: Array | None = None) -> Array:
        """The right-hand side (n, 3): the corners' w T R^T summed into vertices, plus pins."""
        b = self.scatter_corners(weighted, out=out)
        b[self.pins] += self.pin_weight * self.pin_position
        return b

    def _gradient(self, positions: Array, weighted: Array, out: Array, work: Array) -> Array:
        """G = L x - b (n, 3) into ``out`` for the projections ``weighted`` made at
        ``positions`` (``work``: (n, 3) room for b)."""
        if kernels.AVAILABLE:
            kernels.csr_product(self._L_products, positions, out)
        else:
            out[:] = self._L_products @ positions
        return np.subtract(out, self._scatter(weighted, work), out=out)

    def local(self, positions: Array) -> tuple[Array, float]:
        """Best-fit rotations (m, 3, 3) of every target onto its element, and the energy."""
        R, energy, _ = self._evaluate(positions)
        return R, energy

    def rhs(self, positions: Array) -> Array:
        """The right-hand side b (n, 3) for the projections (rotations, areas) at
        ``positions``: the gradient of E is 2 (L x - b)."""
        return self._scatter(self._evaluate(positions)[2])

    def global_step(self, positions: Array) -> Array:
        """Positions (n, 3) minimising E for the projections fixed at ``positions``."""
        return self.factor(self.rhs(positions))

    def gradient_norm(self, positions: Array) -> float:
        """|L x - b(x)|, half the gradient's norm."""
        return float(np.linalg.norm(self._L_products @ positions - self.rhs(positions)))

    def energy(self, positions: Array) -> tuple[Array, float]:
        """:meth:`local` plus the pins' term: the E whose gradient is 2 (L x - b(R(x)))."""
        R, E, _ = self._energy(positions)
        return R, E

    def _energy(
        self, positions: Array, out: kernels.Evaluation | None = None
    ) -> tuple[Array, float, Array]:
        """:meth:`_evaluate` with the pins' term added to the energy."""
        R, E, weighted = self._evaluate(positions, out)
        d = positions[self.pins] - self.pin_position
        return R, E + self.pin_weight * float(np.einsum("ki,ki->", d, d)), weighted

    def hessian_inverse(self, positions: Array, project: bool = True) -> Callable[[Array], Array]:
        """Apply the inverse of the projected Hessian at ``positions`` to (n, 3) arrays.

        The pattern and the symbolic factorisation are made on the first call and reused (a
        later call refactorises the same factor: use one inverse at a time). ``project=False``:
        the exact Hessian, for sensitivities at a stable fold (where it is positive definite
        but for the rigid rotations about the pins, which a 1e-9 relative shift removes).
        """
        x = self.centred_corners(positions, slice(None))
        if self._hessian is None:
            self._hessian = HessianAssembler(self.L, self.hexes)
        H = self._hessian.assemble(self.weights, x, self.model.targets, project, self.model.area)
        if not project:
            H = (H + 1e-9 * float(H.diagonal().mean()) * sp.identity(H.shape[0])).tocsc()
        try:
            if self._hessian_factor is None:
                self._hessian_factor = _Factor(H)
            else:
                self._hessian_factor.refactor(H)
        except Exception:  # e.g. an indefinite exact Hessian: the factor is not reusable
            self._hessian_factor = None
            raise
        factor = self._hessian_factor

        def apply(q: Array) -> Array:
            return factor(q.reshape(-1)).reshape(-1, 3)

        return apply

    def two_level_inverse(self, positions: Array) -> Callable[[Array], Array]:
        """Apply the two-level H0^-1 = D^-1 + P H_c^-1 P^T at ``positions`` to (n, 3) arrays,
        D = diag L (:mod:`shrinkfold.sim.coarse`; the coarse space is made once per solver).

        The coarse level does the work: with L^-1 as the fine level (one CHOLMOD solve per
        step) the benchmark film took 177 / 645 / 1035 steps at 20 / 50 / 100 mm, with D^-1
        181 / 657 / 989, at 25 against 52 ms per step at 50 mm and no factor of L."""
        mesh = self.model.mesh
        if self._coarse is None:
            ratio = max(1, round(COARSE_CELL_MM / mesh.element_mm))
            self._coarse = CoarseSpace(self.hexes, mesh.column, mesh.n_vertices, ratio)
        Hc = self._coarse.assemble(
            positions,
            self.weights,
            self.model.targets,
            self.pins,
            self.pin_weight,
            self.model.area,
            self.warp_relief,
        )
        # the rigid rotations about the pins are (nearly) free: a 1e-9 relative shift. A fresh
        # factor each time: it is small, and CHOLMOD's in-place refactorisation of this
        # pattern reported a positive definite H_c as indefinite.
        Hc = (Hc + 1e-9 * float(Hc.diagonal().mean()) * sp.identity(Hc.shape[0])).tocsc()
        dinv = self.diagonal_inverse[:, None]

        def fine(q: Array) -> Array:
            return q * dinv

        return two_level_inverse(self._coarse, _Factor(Hc), fine, positions)

    # -- iteration -------------------------------------------------------------------------

    def solve(
        self,
        state: State,
        max_iterations: int = 2000,
        tol: float = 1e-6,
        anderson: int = 6,
        grad_reference: float | None = None,
        callback: Callable[[int, float, float], None] | None = None,
        stall_window: int = 200,
        method: Method = "lbfgs",
        history: int = 8,
        hessian_every: int = 0,
        newton: Newton = "two-level",
        refresh_evaluations: float | None = None,
    ) -> SolveResult:
        """Minimise E from ``state``.

        Args:
            state: start (its positions are not modified).
            max_iterations: accepted steps at most.
            tol: converged when the gradient norm is below ``tol`` x its initial value (or
                ``grad_reference``).
            anderson: history length of Anderson acceleration (0 = plain local/global).
            callback: called as (iteration, energy, gradient norm).
            stall_window: stop (not converged, ``stalled``) when the energy fell by less than
                1e-9 of itself over this many iterations: a stall is never reported as
                convergence.
            method: ``"lbfgs"`` (L-BFGS with H0 = L^-1 and an Armijo line search) or
                ``"anderson"`` (Anderson-accelerated local/global iteration).
            history: L-BFGS history length (correction pairs kept; 0 = plain local/global).
            hessian_every: L-BFGS only. 0: H0 = L^-1. k > 0: H0 = a Newton-type inverse
                (``newton``), factorised at the start and again after every k accepted steps.
                -1 (``HESSIAN_AUTO``): again as soon as the steps since the last factorisation
                cost HESSIAN_BALANCE times as much as the refresh (at least HESSIAN_MIN_STEPS;
                costs counted in energy evaluations, so the result does not depend on the
                machine's speed), so about a third of the time goes to refreshing.
            newton: ``"two-level"`` (:mod:`shrinkfold.sim.coarse`, any size) or ``"full"``
                (the projected Hessian of :mod:`shrinkfold.sim.hessian`; under AUTO only up to
                HESSIAN_MAX_ELEMENTS elements, larger meshes keep L^-1).
            refresh_evaluations: what AUTO rates a two-level refresh at, in energy
                evaluations (None: TWO_LEVEL_REFRESH_EVALUATIONS, tuned on cold starts;
                WARM_REFRESH_EVALUATIONS suits a start near its fold).
        """
        if method == "lbfgs":
            return self._solve_lbfgs(
                state,
                max_iterations,
                tol,
                history,
                grad_reference,
                callback,
                stall_window,
                hessian_every,
                newton,
                refresh_evaluations,
            )
        if method != "anderson":
            raise ValueError(f"unknown method {method!r}")
        _ = self.factor  # made before the clock starts: set-up (timings["factor"])
        t_start = time.perf_counter()
        times = {"local": 0.0, "global": 0.0, "accel": 0.0, "hessian": 0.0}
        x = state.positions.astype(np.float64).copy()
        shape = x.shape
        t = time.perf_counter()
        R, E, weighted = self._evaluate(x)
        times["local"] += time.perf_counter() - t
        t = time.perf_counter()
        g = self.factor(self._scatter(weighted))
        times["global"] += time.perf_counter() - t
        grad0 = float(np.linalg.norm(self._L_products @ (x - g)))
        reference = grad_reference if grad_reference is not None else grad0
        energies, grads = [E], [grad0]
        dF: list[Array] = []
        dG: list[Array] = []
        f_prev: Array | None = None
        g_prev: Array | None = None
        converged = reference == 0.0 or grad0 <= tol * reference
        stalled = False
        it = 0
        while not converged and it < max_iterations:
            it += 1
            t = time.perf_counter()
            f = (g - x).reshape(-1)
            g_flat = g.reshape(-1)
            candidate = g
            if anderson > 0 and f_prev is not None and g_prev is not None:
                dF.append(f - f_prev)
                dG.append(g_flat - g_prev)
                if len(dF) > anderson:
                    dF.pop(0)
                    dG.pop(0)
                F = np.stack(dF, axis=1)
                gamma, *_ = np.linalg.lstsq(F, f, rcond=None)
                candidate = (g_flat - np.stack(dG, axis=1) @ gamma).reshape(shape)
            f_prev, g_prev = f, g_flat
            times["accel"] += time.perf_counter() - t
            t = time.perf_counter()
            R_c, E_c, weighted_c = self._evaluate(candidate)
            times["local"] += time.perf_counter() - t
            if E_c <= E or candidate is g:
                x, R, E, weighted = candidate, R_c, E_c, weighted_c
            else:  # the accelerated point raised the energy: take the plain step, reset
                t = time.perf_counter()
                x = g
                R, E, weighted = self._evaluate(x)
                times["local"] += time.perf_counter() - t
                dF.clear()
                dG.clear()
                f_prev = g_prev = None
            t = time.perf_counter()
            g = self.factor(self._scatter(weighted))
            times["global"] += time.perf_counter() - t
            grad = float(np.linalg.norm(self._L_products @ (x - g)))
            energies.append(E)
            grads.append(grad)
            if callback is not None:
                callback(it, E, grad)
            converged = grad <= tol * reference
            if not converged and _is_stalled(energies, stall_window):
                stalled = True
                break
        return self._result(x, R, it, converged, stalled, energies, grads, t_start, times)

    def _result(
        self,
        x: Array,
        R: Array,
        iterations: int,
        converged: bool,
        stalled: bool,
        energies: list[float],
        grads: list[float],
        t_start: float,
        times: dict[str, float],
    ) -> SolveResult:
        """The SolveResult of either method, with the solver's one-off set-up time added (L's
        assembly, and its factorisation if any solve has needed it)."""
        return SolveResult(
            state=State(positions=x, rotations=R),
            iterations=iterations,
            converged=converged,
            energy=energies,
            grad_norm=grads,
            seconds=time.perf_counter() - t_start,
            timings={**times, "factor": self.timings["factor"]},
            stalled=stalled,
        )

    def _solve_lbfgs(
        self,
        state: State,
        max_iterations: int,
        tol: float,
        history: int,
        grad_reference: float | None,
        callback: Callable[[int, float, float], None] | None,
        stall_window: int,
        hessian_every: int = 0,
        newton: Newton = "two-level",
        refresh_evaluations: float | None = None,
    ) -> SolveResult:
        """L-BFGS on E(x) = min_R E(x, R), H0 = L^-1 (see the module docstring).

        The working gradient is G = L x - b(R(x)) = grad E / 2, so H0 G is one CHOLMOD solve and
        the first direction -L^-1 G = L^-1 b - x is the local/global step. Every accepted step
        satisfies Armijo's condition, so the recorded energy never rises.
        """
        if (
            newton == "full"
            and hessian_every == HESSIAN_AUTO
            and len(self.hexes) > HESSIAN_MAX_ELEMENTS
        ):
            hessian_every = 0
        newton_inverse = self.two_level_inverse if newton == "two-level" else self.hessian_inverse
        # a Newton-type H0 is made at the first step; L is factorised here (before the clock
        # starts: it is set-up, timings["factor"]) only if L^-1 is H0
        inverse: Callable[[Array], Array] | None = None if hessian_every else self.factor
        t_start = time.perf_counter()
        times = {"local": 0.0, "global": 0.0, "accel": 0.0, "hessian": 0.0}
        x = state.positions.astype(np.float64).copy()
        since_hessian = 0
        two_level_cost = (
            TWO_LEVEL_REFRESH_EVALUATIONS if refresh_evaluations is None else refresh_evaluations
        )
        refresh_cost = (
            two_level_cost
            if newton == "two-level"
            else max(
                TWO_LEVEL_REFRESH_EVALUATIONS,
                len(self.hexes) / FULL_REFRESH_ELEMENTS_PER_EVALUATION,
            )
        )
        evaluations = 0  # energy evaluations since the last refresh
        # the step's arrays live in buffers made once (at 100 mm a step made and freed some
        # fifteen arrays of 3-18 MB, and glibc's heap kept their pages): one evaluation's room,
        # whose projections are spent on the gradient at once and whose rotations are those of
        # x after an accepted step (``rotations_of_x``); x, G and their trials, swapped on
        # acceptance; and the L-BFGS pairs in history + 1 slots, the spare one for a new pair
        n = len(x)
        evaluation = kernels.evaluation_arrays(len(self.hexes))
        x_t, G, G_t, work = (np.empty((n, 3)) for _ in range(4))
        q, scaled = np.empty((n, 3)), np.empty((n, 3))
        slots = history + 1 if history > 0 else 0
        S_store, Y_store = np.empty((slots, n, 3)), np.empty((slots, n, 3))
        pairs: list[int] = []  # the slots of the kept pairs (s_k, y_k), oldest first
        t = time.perf_counter()
        R, E, weighted = self._energy(x, evaluation)
        rotations_of_x = True
        times["local"] += time.perf_counter() - t
        t = time.perf_counter()
        self._gradient(x, weighted, G, work)
        times["global"] += time.perf_counter() - t
        grad0 = float(np.sqrt(_dot(G, G)))
        reference = grad_reference if grad_reference is not None else grad0
        energies, grads = [E], [grad0]
        rho: list[float] = []
        converged = reference == 0.0 or grad0 <= tol * reference
        stalled = False
        it = 0
        while not converged and it < max_iterations:
            t_step = time.perf_counter()
            if hessian_every and (
                inverse is None
                or (hessian_every > 0 and since_hessian >= hessian_every)
                or (
                    hessian_every == HESSIAN_AUTO
                    and since_hessian >= HESSIAN_MIN_STEPS
                    and evaluations >= HESSIAN_BALANCE * refresh_cost
                )
            ):
                # the old two-level H0 and its coarse factor go before the new one is made (the
                # full Hessian's factor is refactorised in place)
                inverse = None
                inverse = newton_inverse(x)
                since_hessian, evaluations = 0, 0
                times["hessian"] += time.perf_counter() - t_step
            # two-loop recursion: d = -H G with H0 = L^-1 (or the projected Hessian's inverse)
            t = time.perf_counter()
            S, Y = [S_store[i] for i in pairs], [Y_store[i] for i in pairs]
            np.copyto(q, G)
            alphas = []
            for s_k, y_k, r_k in zip(reversed(S), reversed(Y), reversed(rho), strict=True):
                a = r_k * _dot(s_k, q)
                q -= np.multiply(y_k, a, out=scaled)
                alphas.append(a)
            times["accel"] += time.perf_counter() - t
            t = time.perf_counter()
            assert inverse is not None  # made above when hessian_every
            d = np.ascontiguousarray(inverse(q))
            times["global"] += time.perf_counter() - t
            t = time.perf_counter()
            for s_k, y_k, r_k, a in zip(S, Y, rho, reversed(alphas), strict=True):
                d += np.multiply(s_k, a - r_k * _dot(y_k, d), out=scaled)
            np.negative(d, out=d)
            slope = 2.0 * _dot(G, d)  # directional derivative of E
            times["accel"] += time.perf_counter() - t
            accepted = False
            local_global = not pairs and not hessian_every
            for attempt in range(2):
                if attempt == 1 or slope >= 0.0:  # fall back to the local/global direction
                    if local_global and attempt == 1:
                        break  # it was already the local/global direction
                    pairs.clear()
                    rho.clear()
                    factor = self.factor  # a first fallback factorises L: set-up, not "global"
                    t = time.perf_counter()
                    d = -np.ascontiguousarray(factor(G))
                    times["global"] += time.perf_counter() - t
                    slope = 2.0 * _dot(G, d)
                    local_global = True
                plain = local_global
                step = 1.0
                for _ in range(MAX_BACKTRACKS):
                    t = time.perf_counter()
                    np.add(x, np.multiply(d, step, out=x_t), out=x_t)
                    R_t, E_t, weighted_t = self._energy(x_t, evaluation)
                    rotations_of_x = False
                    evaluations += 1
                    times["local"] += time.perf_counter() - t
                    # the local/global step never raises E: at the rounding level accept
                    # "not higher" rather than stall on an unmeasurable decrease
                    if E_t <= E + ARMIJO_C * step * slope or (plain and step == 1.0 and E_t <= E):
                        accepted = True
                        break
                    step *= 0.5
                if accepted or slope >= 0.0:
                    break
            if not accepted:
                stalled = True  # no direction lowers E measurably: not converged
                break
            it += 1
            since_hessian += 1
            t = time.perf_counter()
            self._gradient(x_t, weighted_t, G_t, work)
            times["global"] += time.perf_counter() - t
            t = time.perf_counter()
            if history > 0:
                spare = next(i for i in range(slots) if i not in pairs)
                s_k = np.subtract(x_t, x, out=S_store[spare])
                y_k = np.subtract(G_t, G, out=Y_store[spare])
                sy = _dot(s_k, y_k)
                if sy > 1e-10 * np.sqrt(_dot(s_k, s_k) * _dot(y_k, y_k)):
                    pairs.append(spare)
                    rho.append(1.0 / sy)
                    if len(pairs) > history:
                        pairs.pop(0)
                        rho.pop(0)
            x, x_t, G, G_t = x_t, x, G_t, G
            R, E, rotations_of_x = R_t, E_t, True
            times["accel"] += time.perf_counter() - t
            grad = float(np.sqrt(_dot(G, G)))
            energies.append(E)
            grads.append(grad)
            if callback is not None:
                callback(it, E, grad)
            converged = grad <= tol * reference
            if not converged and _is_stalled(energies, stall_window):
                stalled = True
                break
        if not rotations_of_x:  # the buffer holds a rejected trial's
            R = self._energy(x)[0]
        return self._result(x, R, it, converged, stalled, energies, grads, t_start, times)


def solve_model(model: Model, positions: Array | None = None, **kwargs: Any) -> SolveResult:
    """One-shot: set up and solve ``model`` from ``positions`` (default the rest mesh)."""
    solver = ShapeMatchingSolver(model)
    start = model.mesh.vertices if positions is None else positions
    return solver.solve(State(positions=start), **kwargs)

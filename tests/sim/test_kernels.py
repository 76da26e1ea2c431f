"""The compiled kernels (sim/kernels.py) against their numpy references.

The solver, the Hessians and the coarse space use the kernels where numba is there; the numpy
implementations stay as the reference (and the fallback). These tests hold the two to rounding
on folded, noisy and inverted elements, so a kernel that drifts from the reference fails here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim import kernels
from shrinkfold.sim.hessian import twist_factors, twist_factors_numpy
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import WARP_MODE, WARP_WEIGHT, ShapeMatchingSolver, State

from shrinkfold.layout import layout_from_codes
from tests.sim.test_coarse import space_of
from tests.sim.test_sim import MATERIAL, coupon

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


def noisy_fold(
    seed: int, poisson: float, noise: float, warp_weight: float = WARP_WEIGHT
) -> tuple[ShapeMatchingSolver, np.ndarray]:
    """A coupon part-folded (a few solver steps), then every vertex moved at random by
    ``noise`` mm: elements bent, sheared and stretched unevenly."""
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=6.0)), 0.5)
    model = build_model(mesh, replace(MATERIAL, poisson=poisson))
    solver = ShapeMatchingSolver(model, warp_weight=warp_weight)
    x = solver.solve(State(mesh.vertices), max_iterations=10).state.positions
    rng = np.random.default_rng(seed)
    return solver, x + noise * rng.normal(size=x.shape)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    poisson=st.sampled_from([0.0, 0.45]),
    noise=st.sampled_from([0.0, 0.01, 0.05]),
    warp_weight=st.sampled_from([WARP_WEIGHT, 1.0]),
)
def test_local_step_matches_the_numpy_reference(
    seed: int, poisson: float, noise: float, warp_weight: float
) -> None:
    solver, x = noisy_fold(seed, poisson, noise, warp_weight)
    *_, bad = kernels.evaluate(
        x, solver.hexes, solver.model.targets, solver.weights, WARP_MODE, solver.warp_relief,
        solver.model.area,
    )  # fmt: skip
    # the kernel itself converges on every sound element (not the numpy redo of flagged ones);
    # the inverted elements that 0.05 mm of noise makes on 0.1 mm layers are flagged
    xc = solver.centred_corners(x, slice(None))
    M = np.matmul(xc.transpose(0, 2, 1), solver.model.targets)
    conditioning = np.linalg.det(M) / np.linalg.norm(M, axis=(1, 2)) ** 3
    assert bad[conditioning < 0].all()
    assert not bad[conditioning > 1e-3].any()
    R1, E1, w1 = solver._evaluate_numpy(x)
    R2, E2, w2 = solver._evaluate(x)
    assert np.abs(R1 - R2).max() < 1e-12
    assert abs(E1 - E2) <= 1e-12 * abs(E1)
    assert np.abs(w1 - w2).max() < 1e-12 * np.abs(w1).max()
    b = solver.scatter_corners(w2)  # the compiled scatter (every element)
    m = len(solver.hexes)
    assert np.abs(b - solver.scatter_corners(w2, np.arange(m))).max() < 1e-12 * np.abs(b).max()


def test_inverted_elements_are_flagged_and_redone_with_the_svd() -> None:
    solver, x = noisy_fold(0, 0.45, 0.0)
    inverted = solver.hexes[0]
    # swap one element's bottom and top faces: mirrored through its plane, det M < 0
    x[inverted[:4], 2], x[inverted[4:], 2] = x[inverted[4:], 2].copy(), x[inverted[:4], 2].copy()
    *_, bad = kernels.evaluate(
        x, solver.hexes, solver.model.targets, solver.weights, WARP_MODE, solver.warp_relief,
        solver.model.area,
    )  # fmt: skip
    assert bad[0] and bad.sum() < len(bad) // 4
    R1, E1, _ = solver._evaluate_numpy(x)
    R2, E2, _ = solver._evaluate(x)
    assert np.linalg.det(R2[0]) == pytest.approx(1.0)
    assert np.abs(R1 - R2).max() < 1e-12 and abs(E1 - E2) <= 1e-12 * abs(E1)


def test_a_non_finite_element_is_flagged() -> None:
    """A NaN corner (a line-search trial gone wrong) is not a converged rotation: the element is
    flagged, as numpy's reference flags it, rather than passed on as NaN."""
    solver, x = noisy_fold(1, 0.45, 0.0)
    x[solver.hexes[5, 0]] = np.nan
    *_, bad = kernels.evaluate(
        x, solver.hexes, solver.model.targets, solver.weights, WARP_MODE, solver.warp_relief,
        solver.model.area,
    )  # fmt: skip
    holding = np.flatnonzero((solver.hexes == solver.hexes[5, 0]).any(axis=1))
    assert bad[holding].all() and bad.sum() == len(holding)


def test_fortran_ordered_positions_give_the_same_step() -> None:
    """CHOLMOD returns Fortran-ordered arrays; the kernel reads them as C-ordered copies, so
    they give the same step and no second (F-layout, uncached) compilation."""
    solver, x = noisy_fold(2, 0.45, 0.01)
    R1, E1, w1 = solver._evaluate(x)
    R2, E2, w2 = solver._evaluate(np.asfortranarray(x))
    assert np.array_equal(R1, R2) and E1 == E2 and np.array_equal(w1, w2)
    layouts = {sig[0].layout for sig in kernels._local_kernel.signatures}
    assert layouts == {"C"}


def test_the_local_step_writes_into_given_arrays_what_it_returns() -> None:
    # the solver's buffers: the same figures as fresh arrays, in the arrays given (whatever
    # they held before)
    solver, x = noisy_fold(3, 0.45, 0.01)
    args = (x, solver.hexes, solver.model.targets, solver.weights, WARP_MODE,
            solver.warp_relief, solver.model.area)  # fmt: skip
    fresh = kernels.evaluate(*args)
    room = kernels.evaluation_arrays(len(solver.hexes))
    for a in room:
        a.fill(np.nan if a.dtype.kind == "f" else True)
    given_back = kernels.evaluate(*args, out=room)
    for a, b, c in zip(fresh, given_back, room, strict=True):
        assert b is c and np.array_equal(a, b)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 60), density=st.floats(0.0, 0.5))
def test_the_compiled_product_is_scipys_to_the_bit(seed: int, n: int, density: float) -> None:
    import scipy.sparse as sp

    rng = np.random.default_rng(seed)
    A = sp.random(n, n, density=density, format="csr", random_state=rng)
    x = rng.normal(size=(n, 3))
    out = np.full((n, 3), np.nan)
    assert kernels.csr_product(A, x, out) is out
    assert np.array_equal(out, A @ x)
    with pytest.raises(ValueError, match="a CSR matrix"):  # the kernel checks no bounds
        kernels.csr_product(A.tocsc(), x, out)
    with pytest.raises(ValueError, match="out"):
        kernels.csr_product(A, x, np.empty((n + 1, 3)))


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    noise=st.sampled_from([0.0, 0.02, 0.08]),
    project=st.booleans(),
)
def test_twist_factors_match_the_numpy_reference(seed: int, noise: float, project: bool) -> None:
    solver, x = noisy_fold(seed, 0.0, noise)
    xc = solver.centred_corners(x, slice(None))
    B1 = twist_factors_numpy(xc, solver.model.targets, project)
    B2 = twist_factors(xc, solver.model.targets, project)
    # B is defined up to signs and rotations within equal eigenvalues; B B^T is not
    H1 = np.einsum("mak,mbk->mab", B1, B1)
    H2 = np.einsum("mak,mbk->mab", B2, B2)
    assert np.abs(H1 - H2).max() < 1e-10 * np.abs(H1).max()


@settings(max_examples=6, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    ratio=st.integers(1, 5),
    poisson=st.sampled_from([0.0, 0.45]),
)
def test_coarse_cell_sums_match_the_numpy_reference(seed: int, ratio: int, poisson: float) -> None:
    solver, x = noisy_fold(seed, poisson, 0.02)
    space = space_of(solver, ratio)
    centres = space.centres(x)
    args = (x, centres, solver.weights, solver.model.targets, solver.model.area)
    for relief in (0.0, solver.warp_relief):
        A1 = space._cell_blocks_numpy(*args, relief)
        A2 = space._cell_blocks_compiled(*args, relief)
        assert np.abs(A1 - A2).max() < 1e-10 * np.abs(A1).max()


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), ratio=st.integers(1, 5))
def test_coarse_transfers_match_the_numpy_reference(seed: int, ratio: int) -> None:
    """P^T q and P y by the compiled kernels against the sparse products, on a noisy fold."""
    solver, x = noisy_fold(seed, 0.0, 0.02)
    space = space_of(solver, ratio)
    centres = space.centres(x)
    rng = np.random.default_rng(seed)
    q, y = rng.normal(size=x.shape), rng.normal(size=(space.n_nodes, 6))
    r1, r2 = space.restrict_numpy(q, x, centres), space.restrict(q, x, centres)
    assert np.abs(r1 - r2).max() < 1e-12 * np.abs(r1).max()
    p1, p2 = space.prolong_numpy(y, x, centres), space.prolong(y, x, centres)
    assert np.abs(p1 - p2).max() < 1e-12 * np.abs(p1).max()


def test_coarse_transfers_refuse_mismatched_shapes() -> None:
    """The kernels do not check their bounds, so their wrappers do."""
    solver, x = noisy_fold(0, 0.0, 0.0)
    space = space_of(solver, 2)
    centres = space.centres(x)
    with pytest.raises(ValueError, match="coarse transfer"):
        kernels.restrict(space.phi_t, x[:-1], x[:-1], centres)
    with pytest.raises(ValueError, match="coarse transfer"):
        kernels.prolong(space.phi, np.zeros((space.n_nodes + 1, 6)), x, centres)
    with pytest.raises(ValueError, match="coarse transfer"):
        kernels.prolong(space.phi, np.zeros((space.n_nodes, 6)), x, centres[:-1])
    with pytest.raises(ValueError, match="coarse transfer"):
        kernels.restrict(space.phi_t, x, x, centres[:, :2])
    with pytest.raises(ValueError, match="coarse transfer"):
        kernels.prolong(space.phi, np.zeros((space.n_nodes, 6)), x[:, :2], centres)


def test_numba_can_be_switched_off_and_the_fold_is_the_same() -> None:
    """SHRINKFOLD_NUMBA=0 selects the numpy paths: a coupon then folds to the same energy."""
    script = (
        "from tests.sim.test_sim import coupon, MATERIAL\n"
        "from shrinkfold.layout import layout_from_codes\n"
        "from shrinkfold.sim import kernels\n"
        "from shrinkfold.sim.mesh import build_mesh\n"
        "from shrinkfold.sim.model import build_model\n"
        "from shrinkfold.sim.solver import ShapeMatchingSolver, State\n"
        "mesh = build_mesh(layout_from_codes(coupon(1.0, size=6.0)), 0.5)\n"
        "s = ShapeMatchingSolver(build_model(mesh, MATERIAL))\n"
        "r = s.solve(State(mesh.vertices), hessian_every=-1)\n"
        "print(kernels.AVAILABLE, r.converged, repr(r.energy[-1]), r.iterations)\n"
    )
    out = {}
    for flag in ("0", "1"):
        root = str(Path(__file__).resolve().parents[2])
        env = {**os.environ, "SHRINKFOLD_NUMBA": flag, "PYTHONPATH": root}
        run = subprocess.run(
            [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
        )
        out[flag] = run.stdout.split()
    assert out["0"][:2] == ["False", "True"] and out["1"][:2] == ["True", "True"]
    assert float(out["0"][2]) == pytest.approx(float(out["1"][2]), rel=1e-8)
    # the same path to rounding: a wrong preconditioner would change the steps, not the fold
    assert abs(int(out["0"][3]) - int(out["1"][3])) <= max(2, int(out["1"][3]) // 20)


def test_the_kernels_run_on_openmp_where_it_loads() -> None:
    """OpenMP, not numba's first "threadsafe" choice tbb: Debian's libtbb can spin forever in
    its finalize at interpreter exit (sim/kernels.py). A process that ran a parallel kernel
    says which layer ran it and exits. OMP_WAIT_POLICY: shrinkfold/__init__.py."""
    code = (
        "import numpy as np, numba\n"
        "from shrinkfold.sim import kernels\n"
        "from shrinkfold.sim.kernels import csr_product\n"
        "import scipy.sparse as sp\n"
        "A = sp.random(200, 200, density=0.05, format='csr', random_state=1)\n"
        "x = np.ones((200, 3))\n"
        "out = np.empty((200, 3))\n"
        "csr_product(A, x, out)\n"
        "print(os.environ['OMP_WAIT_POLICY'], numba.threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    run = subprocess.run(
        [sys.executable, "-c", "import os\n" + code],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    try:
        import numba.np.ufunc.omppool  # noqa: F401
    except (ImportError, OSError):
        pytest.skip("numba's OpenMP layer does not load here")
    # and its threads sleep while they wait (spinning made 2 busy cores 4x slower)
    assert run.stdout.split()[-2:] == ["PASSIVE", "omp"], run.stdout

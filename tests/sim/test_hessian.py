"""The projected Hessian (sim/hessian.py) and the Newton-type L-BFGS that uses it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from shrinkfold.sim.hessian import HessianAssembler, twist_factors
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import N8, ShapeMatchingSolver, State
from shrinkfold.sim.stage import align_rigid

from shrinkfold.layout import layout_from_codes
from tests.sim.test_sim import MATERIAL, coupon


def folding_solver(poisson: float = 0.0) -> tuple[ShapeMatchingSolver, np.ndarray]:
    """A one-axis coupon's solver and a part-folded state (a few steps from flat)."""
    mesh = build_mesh(layout_from_codes(coupon(1.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, replace(MATERIAL, poisson=poisson)))
    return solver, solver.solve(State(mesh.vertices), max_iterations=15).state.positions


def centred_corners(solver: ShapeMatchingSolver, positions: np.ndarray) -> np.ndarray:
    x = positions[solver.hexes]
    return np.asarray(x - x.mean(axis=1, keepdims=True))


def gradient(solver: ShapeMatchingSolver, positions: np.ndarray) -> np.ndarray:
    """G = L x - b(R(x)): half the gradient of E."""
    return np.asarray(solver.L @ positions - solver.rhs(positions))


@pytest.mark.parametrize("poisson", [0.0, 0.45])
def test_unprojected_hessian_is_the_derivative_of_the_gradient(poisson: float) -> None:
    solver, x = folding_solver(poisson)
    H = HessianAssembler(solver.L, solver.hexes).assemble(
        solver.weights,
        centred_corners(solver, x),
        solver.model.targets,
        project=False,
        area=solver.model.area,
    )
    rng = np.random.default_rng(3)
    for _ in range(3):
        v = rng.normal(size=x.shape)
        eps = 1e-5
        fd = (gradient(solver, x + eps * v) - gradient(solver, x - eps * v)) / (2 * eps)
        hv = (H @ v.reshape(-1)).reshape(-1, 3)
        assert np.linalg.norm(hv - fd) < 1e-6 * np.linalg.norm(fd)


def test_assembler_matches_a_plain_coo_assembly() -> None:
    solver, x = folding_solver()
    xc = centred_corners(solver, x)
    H = HessianAssembler(solver.L, solver.hexes).assemble(solver.weights, xc, solver.model.targets)
    B = twist_factors(xc, solver.model.targets) * np.sqrt(solver.weights)[:, None, None]
    m = len(solver.hexes)
    dof = (3 * solver.hexes[:, :, None] + np.arange(3)).reshape(m, 24)
    twist = sp.coo_matrix(
        (
            np.matmul(B, B.transpose(0, 2, 1)).reshape(-1),
            (np.repeat(dof, 24, axis=1).reshape(-1), np.tile(dof, (1, 24)).reshape(-1)),
        ),
        shape=H.shape,
    )
    reference = sp.kron(solver.L, sp.identity(3)) - twist
    assert abs(H - reference).max() < 1e-12


@settings(max_examples=40, deadline=None)
@given(
    stretch=st.lists(st.floats(0.5, 1.6), min_size=3, max_size=3),
    shear=st.floats(-0.6, 0.6),
    angle=st.floats(-180.0, 180.0),
    noise_seed=st.integers(0, 10_000),
)
def test_projected_element_hessian_is_positive_semidefinite(
    stretch: list[float], shear: float, angle: float, noise_seed: int
) -> None:
    # a 0.5 x 0.5 x 0.15 mm hex whose target is the shrunk box, deformed arbitrarily
    # (compression buckles: the exact Hessian is then indefinite)
    box = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=float)
    box = box[[0, 1, 3, 2, 4, 5, 7, 6]] * [0.5, 0.5, 0.15]
    box -= box.mean(axis=0)
    target = box * [0.93, 0.93, 1.15]
    F = np.diag(stretch) + shear * np.eye(3, k=1)
    noise = 0.05 * np.random.default_rng(noise_seed).normal(size=(8, 3))
    x = (box @ F.T + noise) @ Rotation.from_euler("z", angle, degrees=True).as_matrix().T
    x -= x.mean(axis=0)
    B = twist_factors(x[None], target[None])[0]
    H = np.kron(N8, np.eye(3)) - B @ B.T  # dof order (corner, axis): 3 a + i
    assert np.linalg.eigvalsh(H).min() > -1e-10


@pytest.mark.parametrize("kind", ["full", "two-level"])
def test_newton_preconditioned_lbfgs_reaches_the_same_fold_in_fewer_steps(kind: str) -> None:
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=10.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    plain = solver.solve(State(mesh.vertices), max_iterations=3000, tol=1e-7)
    assert solver.factor_backend != "none"  # H0 = L^-1 factorised L
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    newton = solver.solve(
        State(mesh.vertices),
        max_iterations=3000,
        tol=1e-7,
        hessian_every=10,
        newton=kind,  # type: ignore[arg-type]
    )
    assert plain.converged and newton.converged
    # 220 plain steps; full 26; two-level 82 with diag(L)^-1 as its fine level (64 with
    # L^-1 there, at one CHOLMOD solve per step)
    assert newton.iterations < plain.iterations / (3.0 if kind == "full" else 2.5)
    assert np.all(np.diff(newton.energy) <= 1e-12 * newton.energy[0])  # energy never rises
    assert np.abs(newton.state.positions - plain.state.positions).max() < 1e-4
    assert newton.timings["hessian"] > 0.0
    if kind == "two-level":  # its fine level is diag(L): no factor of L was needed
        assert solver.factor_backend == "none"
    assert newton.energy[-1] == pytest.approx(plain.energy[-1], rel=1e-8)


def test_automatic_refresh_does_not_depend_on_the_machines_speed() -> None:
    # AUTO counts its costs in energy evaluations, not seconds: a solve whose energy
    # evaluations are slowed down must take exactly the same steps
    import time

    mesh = build_mesh(layout_from_codes(coupon(1.0, size=8.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    fast = solver.solve(State(mesh.vertices), max_iterations=3000, hessian_every=-1)
    energy = solver._energy

    def slowed(positions: np.ndarray, out=None):  # type: ignore[no-untyped-def]
        time.sleep(0.01)
        return energy(positions, out)

    solver._energy = slowed  # type: ignore[method-assign]
    slow = solver.solve(State(mesh.vertices), max_iterations=3000, hessian_every=-1)
    assert slow.timings["local"] > fast.timings["local"] + 0.005 * slow.iterations
    assert fast.iterations == slow.iterations
    assert np.array_equal(fast.state.positions, slow.state.positions)


def test_a_dearer_refresh_is_made_less_often() -> None:
    # AUTO refreshes once the evaluations since the last refresh reach twice its rating: rated
    # at 20 evaluations (a warm start's figure), a solve refreshes less often than at 7, and
    # reaches the same fold
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=8.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    inverse = solver.two_level_inverse
    counts: list[int] = []

    def counted(positions: np.ndarray):  # type: ignore[no-untyped-def]
        counts[-1] += 1
        return inverse(positions)

    solver.two_level_inverse = counted  # type: ignore[method-assign]
    results = []
    for rating in (None, 20.0):
        counts.append(0)
        results.append(
            solver.solve(
                State(mesh.vertices), max_iterations=3000, tol=1e-7, hessian_every=-1,
                refresh_evaluations=rating,
            )
        )  # fmt: skip
    assert all(r.converged for r in results)
    assert results[0].iterations > 30  # long enough for several refreshes
    assert 1 <= counts[1] < counts[0]
    # the same fold up to the (nearly free) rigid rotation about the pins
    a, b = results[0].state.positions, results[1].state.positions
    R, t = align_rigid(b, a)
    assert np.abs(b @ R.T + t - a).max() < 1e-4

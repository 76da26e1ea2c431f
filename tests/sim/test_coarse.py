"""The two-level preconditioner's coarse space (sim/coarse.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.coarse import CoarseSpace
from shrinkfold.sim.hessian import HessianAssembler
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State

from shrinkfold.layout import layout_from_codes
from tests.sim.test_sim import MATERIAL, coupon


def part_folded(
    size: float = 6.0, width: float = 1.0, poisson: float = 0.0
) -> tuple[ShapeMatchingSolver, np.ndarray]:
    mesh = build_mesh(layout_from_codes(coupon(width, size=size)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, replace(MATERIAL, poisson=poisson)))
    return solver, solver.solve(State(mesh.vertices), max_iterations=15).state.positions


def space_of(solver: ShapeMatchingSolver, ratio: int) -> CoarseSpace:
    mesh = solver.model.mesh
    return CoarseSpace(solver.hexes, mesh.column, mesh.n_vertices, ratio)


def test_hats_are_a_partition_of_unity_and_carry_rigid_motions() -> None:
    solver, x = part_folded()
    space = space_of(solver, 3)  # 12 columns: 4 cells a side
    assert np.allclose(np.asarray(space.phi.sum(axis=1)).ravel(), 1.0)
    centres = space.centres(x)
    t, w = np.array([0.3, -0.2, 0.5]), np.array([0.01, -0.02, 0.03])
    # every node moving rigidly with the same (t + w x centre, w) moves the film rigidly
    y = np.concatenate([t + np.cross(w, centres), np.tile(w, (space.n_nodes, 1))], axis=1)
    assert np.abs(space.prolong(y, x, centres) - (t + np.cross(w, x))).max() < 1e-12


def test_restriction_is_the_transpose_of_the_prolongation() -> None:
    solver, x = part_folded()
    space = space_of(solver, 4)
    centres = space.centres(x)
    rng = np.random.default_rng(5)
    q, y = rng.normal(size=x.shape), rng.normal(size=(space.n_nodes, 6))
    lhs = float(np.sum(space.restrict(q, x, centres) * y))
    assert abs(lhs - float(np.sum(q * space.prolong(y, x, centres)))) < 1e-9 * abs(lhs)


@settings(max_examples=6, deadline=None)
@given(
    ratio=st.integers(1, 5),
    noise_seed=st.integers(0, 1000),
    poisson=st.sampled_from([0.0, 0.35]),
)
def test_coarse_hessian_is_the_galerkin_product(
    ratio: int, noise_seed: int, poisson: float
) -> None:
    # any ratio (cells cut by the film's edge when it does not divide the 10 columns a side);
    # with the area term its quadratic part (in L, so in H's constant part) is in H_c too
    solver, x = part_folded(size=5.0, width=1.0, poisson=poisson)
    x = x + 0.01 * np.random.default_rng(noise_seed).normal(size=x.shape)
    space = space_of(solver, ratio)
    Hc = space.assemble(
        x,
        solver.weights,
        solver.model.targets,
        solver.pins,
        solver.pin_weight,
        solver.model.area,
        solver.warp_relief,
    )
    corners = x[solver.hexes] - x[solver.hexes].mean(axis=1, keepdims=True)
    H = HessianAssembler(solver.L, solver.hexes).assemble(
        solver.weights, corners, solver.model.targets, area=solver.model.area
    )
    centres = space.centres(x)
    columns = []
    for j in range(space.size):
        e = np.zeros(space.size)
        e[j] = 1.0
        v = space.prolong(e.reshape(-1, 6), x, centres).reshape(-1)
        columns.append(space.restrict((H @ v).reshape(-1, 3), x, centres).reshape(-1))
    reference = np.array(columns).T
    assert np.abs(Hc.toarray() - reference).max() < 1e-10 * np.abs(reference).max()
    assert np.linalg.eigvalsh(reference).min() > -1e-10 * np.abs(reference).max()

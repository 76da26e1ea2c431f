"""The in-plane area term that gives the shape matching a Poisson's ratio (sim/model.py AreaTerm,
sim/area.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.area import area_projection
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State

from shrinkfold.layout import layout_from_codes
from tests.sim.test_sim import coupon


def _random_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(2, 2)))
    return U[:, :2], V


@settings(max_examples=60, deadline=None)
@given(
    s1=st.floats(0.6, 1.4),
    s2=st.floats(0.6, 1.4),
    target=st.floats(0.5, 1.5),
    seed=st.integers(0, 10_000),
)
def test_area_projection_is_the_nearest_matrix_of_the_target_area(
    s1: float, s2: float, target: float, seed: int
) -> None:
    U, V = _random_frame(np.random.default_rng(seed))
    F = U @ np.diag([s1, s2]) @ V.T
    P, distance = area_projection(F[None], np.array([target]))
    sigma = np.linalg.svd(P[0], compute_uv=False)
    assert sigma[0] * sigma[1] == pytest.approx(target, rel=1e-10)
    assert distance[0] == pytest.approx(float(np.sum((F - P[0]) ** 2)), rel=1e-12, abs=1e-15)
    # the nearest point of the constraint set shares F's singular vectors (von Neumann), so it
    # is the nearest point of the hyperbola a b = target to (s1, s2): search it densely
    a = np.geomspace(0.2, 5.0, 200_001)
    brute = np.min((a - s1) ** 2 + (target / a - s2) ** 2)
    assert distance[0] <= brute + 1e-9
    assert distance[0] >= brute - 1e-6


def test_an_isotropic_element_moves_along_its_own_shape() -> None:
    # s1 = s2: the formula must not divide by s1 - s2
    U, V = _random_frame(np.random.default_rng(3))
    F = 0.9 * U @ V.T
    P, distance = area_projection(F[None], np.array([1.0]))
    assert np.allclose(P[0], U @ V.T, atol=1e-12)
    assert distance[0] == pytest.approx(2 * 0.1**2, rel=1e-10)


def _uniform_stretch_energy(solver: ShapeMatchingSolver, rest: np.ndarray, scales: tuple) -> float:
    return solver.energy(rest * np.asarray(scales)[None, :])[1]


@pytest.mark.parametrize("poisson", [0.0, 0.2, 0.35, 0.45])
def test_a_stretched_film_contracts_by_its_poissons_ratio(poisson: float) -> None:
    """Plane stress: stretched by eps in x, the film settles at -nu eps in y."""
    mesh = build_mesh(layout_from_codes(coupon(0.0, size=4.0)), 0.5)
    material = Material(shrink_ratio=1.0, side_difference=0.0, thicken=False, poisson=poisson)
    solver = ShapeMatchingSolver(build_model(mesh, material))
    rest = mesh.vertices - mesh.vertices[solver.pins[0]]
    eps, h = 1e-4, 1e-5
    # the energy is quadratic in the lateral and thickness strains (s, r): fit it on a 3 x 3
    # stencil and take its minimum
    values = np.array(
        [
            [_uniform_stretch_energy(solver, rest, (1 + eps, 1 + s, 1 + r)) for r in (-h, 0, h)]
            for s in (-h, 0, h)
        ]
    )
    g = np.array([values[2, 1] - values[0, 1], values[1, 2] - values[1, 0]]) / (2 * h)
    hss = (values[2, 1] - 2 * values[1, 1] + values[0, 1]) / h**2
    hrr = (values[1, 2] - 2 * values[1, 1] + values[1, 0]) / h**2
    hsr = (values[2, 2] - values[2, 0] - values[0, 2] + values[0, 0]) / (4 * h * h)
    s, _ = -np.linalg.solve(np.array([[hss, hsr], [hsr, hrr]]), g)
    assert -s / eps == pytest.approx(poisson, abs=2e-3)


def test_the_area_term_keeps_the_fold_a_minimum_of_a_consistent_energy() -> None:
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=6.0)), 0.5)
    material = Material(0.93, 0.004, 5.0, poisson=0.35)
    solver = ShapeMatchingSolver(build_model(mesh, material))
    rng = np.random.default_rng(1)
    x = mesh.vertices + 0.03 * rng.normal(size=mesh.vertices.shape)
    direction = rng.normal(size=x.shape)
    G = solver.L @ x - solver.rhs(x)
    h = 1e-5
    numeric = (solver.energy(x + h * direction)[1] - solver.energy(x - h * direction)[1]) / (2 * h)
    assert numeric == pytest.approx(2 * float(np.sum(G * direction)), rel=1e-6)
    result = solver.solve(State(mesh.vertices), max_iterations=2000, tol=1e-6)
    assert result.converged and np.all(np.diff(result.energy) <= 1e-12 * result.energy[0])


@settings(max_examples=20, deadline=None)
@given(
    s=st.floats(0.7, 1.3),
    target=st.floats(0.8, 1.1),
    off=st.sampled_from([1.0, 0.97, 1.05]),
    seed=st.integers(0, 10_000),
)
def test_the_area_hessian_factors_leave_the_exact_hessian(
    s: float, target: float, off: float, seed: int
) -> None:
    """The Newton-type Hessians take B B^T off L's block w_a Q Q^T (x) I_3. On the constraint
    set (``off`` = 1) what is left of the preconditioner's factors must be the exact Hessian
    2 w_a g g^T; the sensitivities' factors must leave the exact Hessian anywhere."""
    from shrinkfold.sim.area import area_exact_factors, area_tangent_factors

    rng = np.random.default_rng(seed)
    rest = np.array([[i * 0.5, j * 0.5, k * 0.15] for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    rest -= rest.mean(axis=0)
    Q = rest @ np.linalg.inv(rest.T @ rest)[:, :2]
    U, V = _random_frame(rng)
    in_plane = U @ np.diag([s, off * target / s]) @ V.T
    F = np.concatenate([in_plane, rng.normal(size=(3, 1))], axis=1)
    x = rest @ F.T  # an element whose in-plane area ratio is off x the target
    w_a = 2.5

    def gradient(corners: np.ndarray) -> np.ndarray:
        Fx = corners.T @ Q
        P, _ = area_projection(Fx[None], np.array([target]))
        return (2 * w_a * Q @ (Fx - P[0]).T).reshape(-1)

    h = 1e-6
    numeric = np.empty((24, 24))
    for k in range(24):
        e = np.zeros(24)
        e[k] = h
        numeric[:, k] = (gradient(x + e.reshape(8, 3)) - gradient(x - e.reshape(8, 3))) / (2 * h)
    args = (x[None], Q[None], np.array([w_a]), np.array([target]))
    factors = [area_exact_factors] + ([area_tangent_factors] if off == 1.0 else [])
    for factor in factors:
        B = factor(*args)[0]
        left = 2 * (w_a * np.kron(Q @ Q.T, np.eye(3)) - B @ B.T)
        assert np.abs(numeric - left).max() < 1e-5 * np.abs(left).max(), factor.__name__
    if off != 1.0:  # off the set the normal-only Hessian is not exact: the test can tell
        B = area_tangent_factors(*args)[0]
        left = 2 * (w_a * np.kron(Q @ Q.T, np.eye(3)) - B @ B.T)
        assert np.abs(numeric - left).max() > 1e-3 * np.abs(left).max()

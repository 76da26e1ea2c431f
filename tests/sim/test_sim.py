"""The fold simulator: mesh, caliper, solver invariants, outputs, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.caliper import read_patch
from shrinkfold.sim.mesh import FILM, RESIN_BOTTOM, RESIN_TOP, build_mesh
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.solver import (
    ShapeMatchingSolver,
    State,
    assemble_vertex_matrix,
    polar_rotations,
)
from shrinkfold.sim.stage import SimSettings, centre_frame, check_memory

from shrinkfold.codes import Codes, Patch, Pattern
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import layout_from_codes

MATERIAL = Material(shrink_ratio=0.94, side_difference=0.0, resin_stiffness=5.0)


def coupon(
    width: float, orientation: str = "up", dual: bool = False, axis: float = 0.0, size: float = 6.0
) -> Codes:
    side = "bottom" if orientation == "up" else "top"
    kind = "cross" if dual else "bars"
    pattern = Pattern(kind, side, width) if width else Pattern()  # type: ignore[arg-type]
    ptype = "dual_axis" if dual else "one_axis"
    return Codes(
        size, (Patch(0, 0, (size / 2, size / 2), ptype, axis, 0.2, orientation, pattern=pattern),)
    )  # type: ignore[arg-type]


def solve(  # type: ignore[no-untyped-def]
    codes: Codes,
    material: Material = MATERIAL,
    h: float = 0.5,
    iters: int = 3000,
    method: str | None = None,
):
    mesh = build_mesh(layout_from_codes(codes), h)
    solver = ShapeMatchingSolver(build_model(mesh, material))
    kwargs = {} if method is None else {"method": method}
    result = solver.solve(State(mesh.vertices), max_iterations=iters, **kwargs)  # type: ignore[arg-type]
    return mesh, solver, result


def test_mesh_layers_and_coverage() -> None:
    mesh = build_mesh(layout_from_codes(coupon(1.0)), 0.5)
    columns = 12 * 12
    assert (mesh.kind == FILM).sum() == 2 * columns
    # three 1 mm bars on 6 mm: 2 cell columns each, 12 rows
    assert (mesh.kind == RESIN_BOTTOM).sum() == 3 * 2 * 12
    assert (mesh.kind == RESIN_TOP).sum() == 0
    assert mesh.vertices[:, 2].min() == pytest.approx(-0.1)


def test_element_larger_than_the_smallest_bar_is_refused() -> None:
    with pytest.raises(
        ShrinkfoldError, match=r"larger than the 0\.\d+ mm bottom resin feature of patch \(0, 0\)"
    ):
        build_mesh(layout_from_codes(coupon(0.5)), 0.75)


def test_an_element_coarser_than_the_film_is_refused() -> None:
    bare = Codes(6.0, (Patch(0, 0, (3.0, 3.0), "flat"),))  # no resin: no bar to name
    with pytest.raises(ShrinkfoldError, match=r"element edge 50 mm is too coarse for the 6 x 6"):
        build_mesh(layout_from_codes(bare), 50.0)


def test_a_mesh_too_large_for_memory_is_refused_with_a_coarser_edge() -> None:
    big = Codes(
        10.0,
        tuple(Patch(r, c, (10 * c + 5, 10 * r + 5), "flat") for r in range(20) for c in range(20)),
    )
    with pytest.raises(ShrinkfoldError, match=r"need about .* GiB.*use --element-mm"):
        check_memory(layout_from_codes(big), SimSettings(element_mm=0.005))


def test_polar_rotations_match_the_svd() -> None:
    rng = np.random.default_rng(1)
    M = np.eye(3) * 0.9 + 0.2 * rng.normal(size=(500, 3, 3))
    M[:5] = rng.normal(size=(5, 3, 3))  # some inverted ones take the SVD path
    U, _, Vt = np.linalg.svd(M)
    d = np.linalg.det(U @ Vt)
    U[:, :, 2] *= d[:, None]
    assert np.abs(polar_rotations(M) - U @ Vt).max() < 1e-8


def test_bare_film_without_side_difference_stays_flat_and_shrinks_by_r() -> None:
    _, _, result = solve(coupon(0.0), Material(shrink_ratio=0.95, side_difference=0.0))
    p = result.state.positions
    assert result.converged
    assert np.ptp(p[:, 0]) == pytest.approx(0.95 * 6.0, rel=1e-6)
    assert np.ptp(p[:, 2]) == pytest.approx(0.3 / 0.95**2, rel=1e-6)  # thickens, keeps volume


@pytest.mark.parametrize("method", ["anderson", "lbfgs"])
@settings(max_examples=8)
@given(
    width=st.sampled_from([0.0, 0.5, 1.0, 1.5]), dual=st.booleans(), stiffness=st.floats(0.5, 20)
)
def test_energy_never_rises(width: float, dual: bool, stiffness: float, method: str) -> None:
    _, _, result = solve(
        coupon(width, dual=dual), Material(0.93, 0.01, stiffness), iters=150, method=method
    )
    e = np.asarray(result.energy)
    assert np.all(np.diff(e) <= 1e-12 * max(1.0, e[0]))
    assert len(e) == len(result.grad_norm) == result.iterations + 1


def test_lbfgs_and_anderson_reach_the_same_fold() -> None:
    codes = coupon(1.0)
    _, solver, lbfgs = solve(codes, method="lbfgs")
    _, _, anderson = solve(codes, method="anderson")
    assert lbfgs.converged and anderson.converged and not lbfgs.stalled
    assert lbfgs.grad_norm[-1] <= 1e-6 * lbfgs.grad_norm[0]
    # the reported gradient is the true one at the returned state
    state = lbfgs.state
    assert state.rotations is not None
    assert solver.gradient_norm(state.positions) == pytest.approx(lbfgs.grad_norm[-1], rel=1e-6)
    assert lbfgs.energy[-1] == pytest.approx(anderson.energy[-1], rel=1e-6)
    assert np.abs(lbfgs.state.positions - anderson.state.positions).max() < 1e-3
    assert set(lbfgs.timings) == {"local", "global", "accel", "hessian", "factor"}
    assert set(anderson.timings) == set(lbfgs.timings)


@pytest.mark.parametrize("max_iterations", [1, 7, 40, 400])
def test_the_solve_returns_the_rotations_of_its_positions(max_iterations: int) -> None:
    # the L-BFGS steps reuse one evaluation's arrays: what the result says are the rotations
    # must be those of the positions it returns, however the solve stopped
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=6.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    result = solver.solve(State(mesh.vertices), max_iterations=max_iterations, history=2)
    assert np.array_equal(result.state.rotations, solver.local(result.state.positions)[0])
    # and asked for more than rounding allows, from its own fold: it stops on a trial that
    # does not lower E (the arrays hold that trial's rotations)
    again = solver.solve(result.state, max_iterations=400, tol=0.0, stall_window=10**6)
    assert again.stalled
    assert np.array_equal(again.state.rotations, solver.local(again.state.positions)[0])


def _textbook_lbfgs(solver: ShapeMatchingSolver, x0: np.ndarray, steps: int, history: int):  # type: ignore[no-untyped-def]
    """L-BFGS as Nocedal & Wright write it (lists of fresh arrays, H0 = L^-1, Armijo halving,
    the first step the plain local/global one): what the solver's buffers must reproduce."""
    from shrinkfold.sim.solver import ARMIJO_C, MAX_BACKTRACKS

    def gradient(x: np.ndarray) -> np.ndarray:
        return np.asarray(solver._L_products @ x - solver.rhs(x))

    x, E, G = x0.copy(), solver.energy(x0)[1], gradient(x0)
    S: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    for _ in range(steps):
        q, alphas = G.copy(), []
        for s, y in zip(reversed(S), reversed(Y), strict=True):
            alphas.append(float(np.sum(s * q)) / float(np.sum(s * y)))
            q = q - alphas[-1] * y
        d = np.asarray(solver.factor(q))
        for s, y, a in zip(S, Y, reversed(alphas), strict=True):
            d = d + s * (a - float(np.sum(y * d)) / float(np.sum(s * y)))
        d = -d
        slope = 2.0 * float(np.sum(G * d))
        assert slope < 0.0
        step = 1.0
        for _ in range(MAX_BACKTRACKS):
            x_t = x + step * d
            E_t = solver.energy(x_t)[1]
            if E_t <= E + ARMIJO_C * step * slope or (not S and step == 1.0 and E_t <= E):
                break
            step /= 2
        else:
            raise AssertionError("no step lowers E")
        G_t = gradient(x_t)
        s, y = x_t - x, G_t - G
        if float(np.sum(s * y)) > 1e-10 * float(np.linalg.norm(s) * np.linalg.norm(y)):
            S, Y = [*S, s][-history:], [*Y, y][-history:]
        x, E, G = x_t, E_t, G_t
    return x


@pytest.mark.parametrize("history", [1, 3])
def test_the_lbfgs_buffers_take_the_textbook_steps(history: int) -> None:
    # the solver keeps its pairs in history + 1 reused slots and swaps x, G with their trials:
    # 30 steps (the ring wraps many times) land where the textbook recursion does
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=6.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    result = solver.solve(
        State(mesh.vertices), max_iterations=30, history=history, hessian_every=0, tol=0.0
    )
    assert result.iterations == 30
    expected = _textbook_lbfgs(solver, mesh.vertices, 30, history)
    moved = float(np.abs(expected - mesh.vertices).max())
    assert moved > 0.1
    assert float(np.abs(result.state.positions - expected).max()) < 1e-9 * moved


def test_a_solve_that_cannot_converge_is_not_reported_converged() -> None:
    mesh = build_mesh(layout_from_codes(coupon(1.0)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    result = solver.solve(State(mesh.vertices), max_iterations=3, tol=1e-30, method="lbfgs")
    assert not result.converged and result.iterations == 3
    with pytest.raises(ValueError, match="unknown method"):
        solver.solve(State(mesh.vertices), method="newton")  # type: ignore[arg-type]


def test_mirroring_the_pattern_mirrors_the_fold() -> None:
    mesh_up, _, up = solve(coupon(1.0, "up"))
    mesh_dn, _, down = solve(coupon(1.0, "down"))
    mid = 0.15
    pu = centre_frame(mesh_up, up.state.positions, 3.0)
    pd = centre_frame(mesh_dn, down.state.positions, 3.0)
    su = np.isclose(mesh_up.vertices[:, 2], mid)
    sd = np.isclose(mesh_dn.vertices[:, 2], mid)
    key_u = np.lexsort((mesh_up.vertices[su, 1], mesh_up.vertices[su, 0]))
    key_d = np.lexsort((mesh_dn.vertices[sd, 1], mesh_dn.vertices[sd, 0]))
    zu, zd = pu[su][key_u, 2] - mid, pd[sd][key_d, 2] - mid
    assert np.ptp(zu) > 0.5  # it folded
    assert np.abs(zu + zd).max() < 1e-4 * np.ptp(zu) + 1e-6
    # and up curls toward +z: the edges rise above the centre
    assert zu.max() > -zu.min()


def test_a_quarter_turn_of_the_layout_commutes_with_the_solve() -> None:
    mesh0, _, r0 = solve(coupon(1.0, axis=0.0))
    mesh90, _, r90 = solve(coupon(1.0, axis=90.0))
    a = read_patch(mesh0, r0.state.positions, (3, 3), 6.0, 0.0, False)
    b = read_patch(mesh90, r90.state.positions, (3, 3), 6.0, 90.0, False)
    assert a.phi == pytest.approx(b.phi, rel=1e-6)
    assert r0.energy[-1] == pytest.approx(r90.energy[-1], rel=1e-6)


def test_caliper_reads_an_analytic_cylinder() -> None:
    mesh = build_mesh(layout_from_codes(coupon(0.0, size=10.0)), 0.5)
    rho = 8.0  # wrap the rest mesh around a cylinder of radius rho about the x axis (axis 0 deg)
    v = mesh.vertices.copy()
    y, z = v[:, 1] - 5.0, v[:, 2]
    r = rho - z  # film bottom on radius rho, centre of curvature on +z: an 'up' cup
    theta = y / rho
    folded = np.stack([v[:, 0], r * np.sin(theta), rho - r * np.cos(theta)], axis=1)
    reading = read_patch(mesh, folded, (5, 5), 10.0, 0.0, False)
    half = 5.0 / rho
    depth = rho * (1 - math.cos(half)) + 0.3 * math.cos(half)  # bottom centre to the top rim
    width = 2 * rho * math.sin(half)  # the bottom face's rim edges
    assert reading.width_mm == pytest.approx(width, rel=2e-3)
    assert reading.depth_mm == pytest.approx(depth, rel=5e-3)


def test_the_local_global_matrix_is_exactly_symmetric() -> None:
    """The solver's products use L's transpose (its CSC arrays read as CSR, no second copy),
    which is L itself only if L is symmetric to the last bit."""
    # without the area term, summing the duplicates left 66 entries of this L 1.4e-17 off
    mesh = build_mesh(layout_from_codes(coupon(1.5)), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, MATERIAL))
    L = solver.L
    assert abs(L - L.T).max() == 0.0
    x = np.random.default_rng(3).normal(size=(L.shape[0], 3))
    assert np.array_equal(solver._L_products @ x, L @ x)


@settings(max_examples=40, deadline=None)
@given(
    n_vertices=st.integers(8, 40),
    n_elements=st.integers(1, 30),
    chunk=st.integers(1, 32),
    seed=st.integers(0, 2**16),
)
def test_chunked_assembly_is_the_sum_of_the_element_blocks(
    n_vertices: int, n_elements: int, chunk: int, seed: int
) -> None:
    """L assembled in chunks of elements is every element's (8, 8) block added on its corners
    (the chunks' sums may round differently: 1e-12)."""
    rng = np.random.default_rng(seed)
    hexes = np.stack([rng.choice(n_vertices, 8, replace=False) for _ in range(n_elements)])
    blocks = rng.normal(size=(n_elements, 8, 8))
    L = assemble_vertex_matrix(hexes, lambda b: blocks[b].copy(), n_vertices, chunk=chunk)
    dense = np.zeros((n_vertices, n_vertices))
    for h, b in zip(hexes, blocks, strict=True):
        dense[np.ix_(h, h)] += b
    assert L.shape == (n_vertices, n_vertices)
    np.testing.assert_allclose(L.toarray(), dense, rtol=0, atol=1e-12)

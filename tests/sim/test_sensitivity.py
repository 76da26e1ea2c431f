"""Fold sensitivities through the prefactored solver (sim/sensitivity.py) against re-solves."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shrinkfold.sim.mesh import RESIN_BOTTOM, RESIN_TOP, build_mesh
from shrinkfold.sim.model import Model, build_model
from shrinkfold.sim.sensitivity import fold_sensitivities, patch_shares
from shrinkfold.sim.solver import HESSIAN_AUTO, ShapeMatchingSolver, State

from shrinkfold.layout import layout_from_codes
from tests.sim.test_sim import MATERIAL, coupon


def solved(model: Model) -> tuple[ShapeMatchingSolver, np.ndarray]:
    solver = ShapeMatchingSolver(model)
    result = solver.solve(
        State(model.mesh.vertices), max_iterations=3000, tol=1e-7, hessian_every=HESSIAN_AUTO
    )
    assert result.converged
    return solver, result.state.positions


def boundary_distance(points: np.ndarray, rings: list[np.ndarray]) -> np.ndarray:
    """(n,) distance of each point (n, 2) to the nearest edge of the rings (mm)."""
    best = np.full(len(points), np.inf)
    for ring in rings:
        a, b = ring, np.roll(ring, -1, axis=0)
        ab = b - a
        t = ((points[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None]
        foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
        best = np.minimum(best, np.linalg.norm(points[:, None, :] - foot, axis=2).min(axis=1))
    return best


def element_centres_xy(mesh, elements: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.asarray(mesh.vertices[mesh.hexes[elements]].mean(axis=1)[:, :2])


def pair_lengths(x: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Rigid-invariant figures of a fold: distances between vertex pairs (mm)."""
    return np.asarray(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1))


@pytest.mark.parametrize("poisson", [0.0, 0.45])
def test_sensitivity_matches_the_central_difference_of_two_solves(poisson: float) -> None:
    # with the area term its weights follow the shape-matching ones (w_a is proportional to w)
    mesh = build_mesh(layout_from_codes(coupon(1.0, size=8.0)), 0.5)
    model = build_model(mesh, replace(MATERIAL, poisson=poisson))
    solver, x = solved(model)
    # stiffen the resin of the bars on one side of the centre line (an asymmetric change)
    centre = mesh.vertices[mesh.hexes].mean(axis=1)
    elements = np.flatnonzero((mesh.kind == RESIN_BOTTOM) & (centre[:, 0] < 4.0))
    dw = 0.5 * model.weights[elements]
    predicted = fold_sensitivities(solver, x, [(elements, dw)])[0]
    eps = 1e-2
    folds = []
    for sign in (1.0, -1.0):
        weights = model.weights.copy()
        weights[elements] += sign * eps * dw
        area = model.area
        if area is not None:
            area = replace(area, weights=area.weights * weights / model.weights)
        folds.append(solved(Model(mesh, model.targets, weights, model.material, area))[1])
    rng = np.random.default_rng(0)
    pairs = rng.integers(0, mesh.n_vertices, size=(200, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    fd = (pair_lengths(folds[0], pairs) - pair_lengths(folds[1], pairs)) / (2 * eps)
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    dd = predicted[pairs[:, 0]] - predicted[pairs[:, 1]]
    ours = np.einsum("ki,ki->k", d, dd) / np.linalg.norm(d, axis=1)
    assert np.abs(fd).max() > 1e-3  # the change does move the fold
    assert np.abs(ours - fd).max() < 0.03 * np.abs(fd).max()


def test_patch_shares_are_the_mesh_fills_at_the_same_pattern() -> None:
    codes = coupon(0.9, size=10.0)
    mesh = build_mesh(layout_from_codes(codes), 0.5)
    elements, share = patch_shares(mesh, codes, (0, 0))
    assert len(elements) == int((mesh.kind == RESIN_BOTTOM).sum())
    assert share == pytest.approx(mesh.fills[elements])


@pytest.mark.parametrize("edge", [3.2, 4.2, 4.3, 4.96, 5.55, 6.1, 7.37])
def test_clamp_derivative_follows_the_clamps_area(edge: float) -> None:
    # a 10 mm coupon with a cross on the bottom and a two-sided clamp: on the top side the
    # clamp alone is resin, so its covered area, sum of share x cell area, grows as d(e^2)/de
    # = 2 e whatever the edge's phase against the cells and their share samples
    from shrinkfold.sim.sensitivity import clamp_weight_derivatives

    from shrinkfold.layout import attach_clamps

    base = coupon(0.6, dual=True, size=10.0)

    def codes_at(edges: np.ndarray):  # type: ignore[no-untyped-def]
        return attach_clamps(base, {(0, 0): float(edges[0])})

    assert codes_at(np.array([edge])).patch(0, 0).pattern.clamp_mm == edge  # fits as asked
    mesh = build_mesh(layout_from_codes(codes_at(np.array([edge]))), 0.5)
    model = build_model(mesh, MATERIAL)
    [(elements, dw)] = clamp_weight_derivatives(
        mesh, model.weights, codes_at, np.array([edge]), [(0, 0)]
    )
    share_rate = dw * mesh.fills[elements] / model.weights[elements]  # d share / d edge, 1/mm
    top = mesh.kind[elements] == RESIN_TOP
    area_rate = float(share_rate[top].sum()) * 0.5**2
    assert area_rate == pytest.approx(2 * edge, rel=0.1)
    # the rate sits where the clamp's sides are: within a cell of them, on all four
    moving = elements[top & (np.abs(share_rate) > 1e-9)]
    centre = element_centres_xy(mesh, moving) - 5.0
    reach = np.abs(centre).max(axis=1)
    assert np.all(np.abs(reach - edge / 2) <= 0.5 + 1e-9)
    assert all((c > 0).any() and (c < 0).any() for c in centre.T)
    # on the bottom the cross's arms are resin already where they cross the clamp's sides
    bottom = float(share_rate[mesh.kind[elements] == RESIN_BOTTOM].sum()) * 0.5**2
    assert 0 < bottom < area_rate


@pytest.mark.parametrize(
    ("dual", "psi"), [(False, 0.24), (False, 0.262), (False, 0.29), (True, 0.09), (True, 0.15)]
)
def test_phi_derivative_follows_the_patterns_area(dual: bool, psi: float) -> None:
    # the weights' rate in the requested phi, summed as covered area (share x cell area), is
    # the pattern's exact area rate whatever the features' phase against the cells: a rate
    # from the mesh's sampled shares reads 0 when no edge crosses a sample row in the step
    from shrinkfold.sim.optimize import codes_for
    from shrinkfold.sim.sensitivity import FILL_STEP, weight_derivatives

    from shrinkfold.calibration import load_calibration
    from shrinkfold.layout import film_section, patch_pattern

    calibration = load_calibration()
    base = coupon(1.0, dual=dual, size=10.0)

    def codes_at(psi_: np.ndarray):  # type: ignore[no-untyped-def]
        return codes_for(base, calibration, {(0, 0): float(psi_[0])})

    def area(value: float) -> float:
        codes = codes_at(np.array([value]))
        return float(patch_pattern(codes.patch(0, 0), 10.0, film_section(codes)).area())

    mesh = build_mesh(layout_from_codes(codes_at(np.array([psi]))), 0.5)
    model = build_model(mesh, MATERIAL)
    [(elements, dw)] = weight_derivatives(mesh, model.weights, codes_at, np.array([psi]), [(0, 0)])
    share_rate = dw * mesh.fills[elements] / model.weights[elements]  # d share / d phi
    expected = (area(psi + FILL_STEP) - area(psi - FILL_STEP)) / (2 * FILL_STEP)
    assert abs(expected) > 1.0  # the step does move the pattern (mm^2 per unit phi)
    assert float(share_rate.sum()) * 0.5**2 == pytest.approx(expected, rel=0.02)
    # and it sits where the pattern's edges are: within a cell of them
    codes = codes_at(np.array([psi]))
    rings = [r for q in patch_pattern(codes.patch(0, 0), 10.0, film_section(codes)).to_polygons()
             for r in [np.asarray(q)]]  # fmt: skip
    moving = elements[np.abs(share_rate) > 1e-9]
    assert len(moving) > 4
    assert boundary_distance(element_centres_xy(mesh, moving), rings).max() <= 0.5 + 1e-9

"""Grid anisotropy of the hex energy: a bend costs the same in every direction (sim/solver.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.caliper import arc_phi, read_arc, read_patch
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.solver import WARP_WEIGHT, ShapeMatchingSolver

from shrinkfold.codes import Codes, Patch, Pattern
from shrinkfold.layout import layout_from_codes

#: No shrink, no side difference: the targets are the rest shape, so E is the bend's alone.
RIGID = Material(shrink_ratio=1.0, side_difference=0.0, resin_stiffness=1.0)


def _film(size: float = 6.0) -> Codes:
    return Codes(size, (Patch(0, 0, (size / 2, size / 2), "flat", 0.0, 0.0, "flat", Pattern()),))


def _bent(vertices: np.ndarray, kappa: float, deg: float, z_mid: float) -> np.ndarray:
    """Kirchhoff bending of the rest mesh: curvature ``kappa`` (1/mm) across direction ``deg``."""
    a = math.radians(deg)
    d = np.array([math.cos(a), math.sin(a)])
    xy = vertices[:, :2] - vertices[:, :2].mean(axis=0)
    s = xy @ d
    z = vertices[:, 2] - z_mid
    out = vertices.copy()
    out[:, :2] -= (z * kappa * s)[:, None] * d
    out[:, 2] += 0.5 * kappa * s * s
    return out


def _bend_energy(deg: float, warp_weight: float) -> float:
    mesh = build_mesh(layout_from_codes(_film()), 0.5)
    solver = ShapeMatchingSolver(build_model(mesh, RIGID), warp_weight=warp_weight)
    return solver.local(_bent(mesh.vertices, 0.02, deg, mesh.film_thickness_mm / 2))[1]


@settings(max_examples=8, deadline=None)
@given(deg=st.floats(0.0, 90.0))
def test_a_bend_costs_the_same_in_every_direction(deg: float) -> None:
    ratio = _bend_energy(deg, WARP_WEIGHT) / _bend_energy(0.0, WARP_WEIGHT)
    assert 0.95 < ratio < 1.2


def test_the_papers_energy_charges_a_diagonal_bend_more() -> None:
    # what the warp weight mends: |N X - T R^T|^2 alone makes a 45 deg fold over twice as stiff
    assert _bend_energy(45.0, 1.0) > 2.0 * _bend_energy(0.0, 1.0)


def test_warp_weight_out_of_range_is_refused() -> None:
    mesh = build_mesh(layout_from_codes(_film()), 0.5)
    with pytest.raises(ValueError, match="warp_weight"):
        ShapeMatchingSolver(build_model(mesh, RIGID), warp_weight=0.0)


def _cylinder(mesh_vertices: np.ndarray, rho: float, centre: float, deg: float) -> np.ndarray:
    """Wrap the rest mesh around a cylinder of radius ``rho`` whose axis lies at ``deg``."""
    a = math.radians(deg)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    xy = mesh_vertices[:, :2] - np.array([centre, centre])
    along, across = xy @ u, xy @ v
    r = rho - mesh_vertices[:, 2]
    theta = across / rho
    x2 = r * np.sin(theta)
    return np.stack(
        [along * u[0] + x2 * v[0], along * u[1] + x2 * v[1], rho - r * np.cos(theta)], axis=1
    )


@pytest.mark.parametrize("deg", [0.0, 5.0, 17.0, 30.0, 45.0, 60.0])
def test_the_arc_reading_of_an_analytic_cylinder(deg: float) -> None:
    mesh = build_mesh(layout_from_codes(_film(20.0)), 0.5)
    # flat reads the thickness alone (an oblique station's plain mean would zigzag: 0.069)
    flat = read_arc(mesh, mesh.vertices, (10.0, 10.0), 10.0, deg, 0.3)
    assert flat == pytest.approx(0.03, abs=1e-4)
    rho = 12.0
    folded = _cylinder(mesh.vertices, rho, 10.0, deg)
    phi = read_arc(mesh, folded, (10.0, 10.0), 10.0, deg, 0.3)
    # the mid-surface lies on rho - t/2, where the patch's 10 mm shorten to 10 (rho - t/2) / rho
    mid = rho - 0.15
    assert phi == pytest.approx(arc_phi(1.0 / mid, 10.0 * mid / rho, 0.3), rel=0.015)


def test_the_caliper_reads_an_oblique_patch_in_the_coupons_square() -> None:
    # the coupon laid on a patch turns with its axis: on a cylinder it reads what an aligned
    # coupon reads (the grid's square would hold corners the chord does not cross)
    mesh = build_mesh(layout_from_codes(_film(24.0)), 0.5)
    aligned = read_patch(mesh, _cylinder(mesh.vertices, 12.0, 12.0, 0.0), (12, 12), 10.0, 0, False)
    oblique = _cylinder(mesh.vertices, 12.0, 12.0, 30.0)
    turned = read_patch(mesh, oblique, (12, 12), 10.0, 30.0, False)
    assert turned.phi == pytest.approx(aligned.phi, rel=0.05)


def _fold_axis(warp_weight: float) -> float:
    """The axis (deg from +x) a 2 x 2 part of short bars across a 30 deg axis rolls about: the
    direction its mid-surface normals are all perpendicular to."""
    from shrinkfold.sim.output import mid_surface
    from shrinkfold.sim.solver import State

    bar = Pattern("bars", "bottom", 0.5, count=1, length_mm=6.0)
    patches = tuple(
        Patch(i, j, ((j + 0.5) * 10, (i + 0.5) * 10), "one_axis", 30.0, 0.15, "up", pattern=bar)
        for i in range(2)
        for j in range(2)
    )
    mesh = build_mesh(layout_from_codes(Codes(10.0, patches)), 0.5)
    material = Material(shrink_ratio=0.95, side_difference=0.0037, resin_stiffness=10.0)
    solver = ShapeMatchingSolver(build_model(mesh, material), warp_weight=warp_weight)
    result = solver.solve(State(mesh.vertices), max_iterations=3000)
    assert result.converged
    used, tris = mid_surface(mesh)
    p = result.state.positions[used]
    n = np.cross(p[tris[:, 1]] - p[tris[:, 0]], p[tris[:, 2]] - p[tris[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    axis = np.linalg.eigh(n.T @ n)[1][:, 0]
    return math.degrees(math.atan2(axis[1], axis[0])) % 180.0


def test_an_oblique_part_rolls_about_its_own_axis() -> None:
    # measured: 26 deg with the warp weight, 10 deg with the paper's energy (the bare film
    # between the bars rolls along the grid, where a bend is cheapest)
    assert abs(_fold_axis(WARP_WEIGHT) - 30.0) < 8.0
    assert abs(_fold_axis(1.0) - 30.0) > 15.0

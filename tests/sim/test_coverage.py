"""The area coverage rule of the hex mesh: a resin element weighs what its column's resin covers,
so the fold follows a feature's width continuously (what inverse design needs)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.caliper import read_patch
from shrinkfold.sim.mesh import RESIN_BOTTOM, build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State
from shrinkfold.sim.stage import material_from_calibration

from shrinkfold.calibration import load_calibration
from shrinkfold.codes import Codes, Patch, Pattern
from shrinkfold.layout import layout_from_codes


def one_bar(width: float, size: float = 10.0) -> Codes:
    pattern = Pattern("bars", "bottom", width, count=1)
    patch = Patch(0, 0, (size / 2, size / 2), "one_axis", 0.0, 0.2, "up", pattern=pattern)
    return Codes(size, (patch,))


@settings(max_examples=15)
@given(st.floats(0.5, 3.0), st.sampled_from([0.5, 0.25]))
def test_covered_share_integrates_to_the_resin_area(width: float, h: float) -> None:
    layout = layout_from_codes(one_bar(width))
    mesh = build_mesh(layout, h)
    resin = mesh.kind == RESIN_BOTTOM
    area = float(mesh.fills[resin].sum()) * h * h
    exact = width * 10.0
    # 4 x 4 sub-samples: each of the two boundary columns is off by at most 1/8 of a cell
    assert area == pytest.approx(exact, abs=2 * (h / 8) * 10.0 + 1e-9)
    assert np.all((mesh.fills[resin] > 0) & (mesh.fills[resin] <= 1))
    centre = build_mesh(layout, h, coverage="centre")
    assert np.all(centre.fills == 1.0)
    # the exact rule: the covered area itself, whatever the bar's phase to the cells
    exact_mesh = build_mesh(layout, h, coverage="exact")
    resin = exact_mesh.kind == RESIN_BOTTOM
    assert float(exact_mesh.fills[resin].sum()) * h * h == pytest.approx(exact, rel=1e-6)


@settings(max_examples=25)
@given(
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(0.3, 3.0),
    st.floats(0.0, 90.0),
    st.sampled_from([0.5, 0.25]),
)
def test_exact_share_is_the_covered_area_of_every_cell(
    x: float, y: float, size: float, angle: float, h: float
) -> None:
    # a rotated square anywhere on the grid: the shares sum to its area, each lies in [0, 1],
    # and fine sampling agrees with each cell's share to its sampling error
    from shrinkfold.sim.mesh import covered_share, exact_share

    from shrinkfold.layout import Polygon

    t = np.radians(angle)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * size / 2
    rotated = corners @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])
    square = Polygon(rotated + np.array([x, y]))
    centres = np.arange(-5.0, 5.0, h) + h / 2
    share = exact_share([square], centres, centres, (h, h))
    assert float(share.sum()) * h * h == pytest.approx(size * size, rel=1e-6)
    assert np.all((share >= 0) & (share <= 1 + 1e-9))
    sampled = covered_share([square], centres, centres, (h, h), samples=64)
    assert np.abs(share - sampled).max() < 4 / 64
    # cells in any order: the same shares, in that order
    order = np.random.default_rng(int(size * 1000)).permutation(len(centres))
    shuffled = exact_share([square], centres[order], centres[::-1], (h, h))
    assert shuffled == pytest.approx(share[::-1][:, order], abs=1e-12)


def test_fold_follows_the_bar_width_between_element_steps() -> None:
    """Under the centre rule 0.6 and 0.9 mm bars cover the same two columns and fold alike;
    the area rule tells them apart, in the right order."""
    cal = load_calibration()
    material = material_from_calibration(cal)
    phis = {}
    for rule in ("centre", "area"):
        for width in (0.6, 0.9):
            mesh = build_mesh(layout_from_codes(one_bar(width)), 0.5, coverage=rule)  # type: ignore[arg-type]
            solver = ShapeMatchingSolver(build_model(mesh, material))
            result = solver.solve(State(mesh.vertices), max_iterations=3000)
            assert result.converged
            phis[rule, width] = read_patch(
                mesh, result.state.positions, (5, 5), 10.0, 0.0, False
            ).phi
    assert phis["centre", 0.6] == pytest.approx(phis["centre", 0.9], abs=1e-6)
    assert phis["area", 0.9] > phis["area", 0.6] + 0.005


def test_cells_touching_the_body_only_diagonally_are_left_out() -> None:
    from shrinkfold.sim.mesh import _face_connected

    film = np.zeros((6, 6), dtype=bool)
    film[1:4, 1:4] = True  # a 3 x 3 body
    film[4, 4] = True  # touches it at a corner only: a hinge
    film[0, 5] = True  # alone
    kept = _face_connected(film)
    assert kept.sum() == 9 and not kept[4, 4] and not kept[0, 5]

"""Layout: pattern geometry in the patch frame (CONTRACT), clipping, areas, layout.json."""

from __future__ import annotations

import math

import manifold3d as mf
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.codes import Codes, Patch, Pattern, Piece
from shrinkfold.layout import (
    cross_section,
    layout_from_codes,
    layout_from_json,
    layout_to_json,
    patch_pattern,
    ring_area,
)

L = 10.0


def square_chord(u: np.ndarray, axis_deg: float, size: float) -> np.ndarray:
    """Length of the line {u fixed} (running along v) inside the square |x|,|y| <= size/2.

    An independent way to get a clipped strip's area: integrate this over the strip's u-range.
    """
    a = math.radians(axis_deg)
    ux, uy, vx, vy = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
    lo, hi = np.full_like(u, -np.inf), np.full_like(u, np.inf)
    for p0, d in ((u * ux, vx), (u * uy, vy)):  # slab test per coordinate
        if abs(d) < 1e-15:
            inside = np.abs(p0) <= size / 2
            lo = np.where(inside, lo, np.inf)
            continue
        t1, t2 = (-size / 2 - p0) / d, (size / 2 - p0) / d
        lo, hi = np.maximum(lo, np.minimum(t1, t2)), np.minimum(hi, np.maximum(t1, t2))
    return np.clip(hi - lo, 0, None)


def strip_area(c: float, w: float, axis_deg: float) -> float:
    u = np.linspace(c - w / 2, c + w / 2, 4001)
    return float(np.trapezoid(square_chord(u, axis_deg, L), u))


@given(
    width=st.floats(0.5, 2.5),
    axis=st.floats(0, 180, exclude_max=True),
    count=st.integers(1, 4),
)
def test_bars_area_matches_independent_integration(width: float, axis: float, count: int) -> None:
    patch = Patch(
        0,
        0,
        (5, 5),
        "one_axis",
        axis,
        0.24,
        "up",
        pattern=Pattern("bars", "bottom", width, count=count),
    )
    area = patch_pattern(patch, L).area()
    expected = sum(strip_area((i + 0.5) / count * L - L / 2, width, axis) for i in range(count))
    assert area == pytest.approx(expected, rel=2e-4)


def test_bars_are_perpendicular_to_the_axis_and_placed_at_sixths() -> None:
    patch = Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up", pattern=Pattern("bars", "bottom", 1.0))
    parts = sorted(patch_pattern(patch, L).decompose(), key=lambda cs: cs.bounds()[0])
    bounds = [cs.bounds() for cs in parts]  # (xmin, ymin, xmax, ymax)
    centres = [(b[0] + b[2]) / 2 for b in bounds]
    assert centres == pytest.approx([L / 6, L / 2, 5 * L / 6])
    for b in bounds:  # axis along x: bars run along y through the whole patch
        assert (b[2] - b[0], b[3] - b[1]) == pytest.approx((1.0, L))


def test_cross_arms_default_to_l_minus_one() -> None:
    patch = Patch(
        0, 0, (5, 5), "dual_axis", 0.0, 0.15, "up", pattern=Pattern("cross", "bottom", 2.0)
    )
    cs = patch_pattern(patch, L)
    assert cs.bounds() == pytest.approx((0.5, 0.5, 9.5, 9.5))
    assert cs.area() == pytest.approx(2 * 9 * 2 - 4)


@given(
    theta=st.floats(-180, 180),
    axis=st.floats(0, 90),
    width=st.floats(0.5, 1.5),
    kind=st.sampled_from(["bars", "cross"]),
)
def test_rotating_the_axis_rotates_the_pattern(
    theta: float, axis: float, width: float, kind: str
) -> None:
    # short bars / arms stay inside the square at any angle, so clipping does not interfere
    pattern = Pattern(kind, "bottom", width, length_mm=4.0, arm_length_mm=6.0)  # type: ignore[arg-type]
    ptype = "one_axis" if kind == "bars" else "dual_axis"
    center = (5.0, 5.0)
    base = patch_pattern(Patch(0, 0, center, ptype, axis, 0.2, "up", pattern=pattern), L)  # type: ignore[arg-type]
    turned = patch_pattern(
        Patch(0, 0, center, ptype, (axis + theta) % 180, 0.2, "up", pattern=pattern),
        L,  # type: ignore[arg-type]
    )
    rotated = base.translate((-5, -5)).rotate(theta).translate(center)
    assert (rotated ^ turned).area() == pytest.approx(turned.area(), rel=1e-6)
    assert (rotated - turned).area() < 1e-5 and (turned - rotated).area() < 1e-5


def test_outline_clips_resin_and_film() -> None:
    triangle = Piece(((0.0, 0.0), (20.0, 0.0), (0.0, 10.0)))
    codes = Codes(
        10.0,
        (
            Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up", clipped=True),
            Patch(0, 1, (15, 5), "one_axis", 0.0, 0.24, "up", clipped=True),
        ),
        outline=(triangle,),
    )
    layout = layout_from_codes(assign_patterns(codes, load_calibration()))
    assert layout.film_area == pytest.approx(100.0)
    film = cross_section(layout.pieces)
    for region in layout.resin["bottom"]:
        assert (cross_section(region.polygons) - film).area() < 1e-9


def test_grid_without_outline_is_the_union_of_squares_and_orientation_picks_the_side() -> None:
    codes = Codes(
        10.0,
        (
            Patch(0, 0, (5, 5), "one_axis", 90.0, 0.24, "up"),
            Patch(0, 1, (15, 5), "one_axis", 90.0, 0.24, "down"),
            Patch(1, 0, (5, 15), "flat"),
        ),
    )
    layout = layout_from_codes(assign_patterns(codes, load_calibration()))
    assert len(layout.pieces) == 1 and layout.film_area == pytest.approx(300.0)
    assert ring_area(layout.pieces[0].outer) > 0  # counter-clockwise
    assert [r.patch for r in layout.resin["bottom"]] == [(0, 0)]
    assert [r.patch for r in layout.resin["top"]] == [(0, 1)]
    assert layout.z == {"film": (0.0, 0.3), "top": (0.3, 0.4), "bottom": (-0.1, 0.0)}


def test_layout_json_round_trip() -> None:
    codes = Codes(10.0, (Patch(0, 0, (5, 5), "dual_axis", 30.0, 0.15, "down"),))
    layout = layout_from_codes(assign_patterns(codes, load_calibration()))
    doc = layout_to_json(layout)
    again = layout_from_json(doc)
    assert layout_to_json(again) == doc
    assert again.resin_area("top") == pytest.approx(layout.resin_area("top"), rel=1e-6)
    assert isinstance(cross_section(again.pieces), mf.CrossSection)

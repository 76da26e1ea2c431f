"""Layout: pattern geometry in the patch frame (CONTRACT), clipping, areas, layout.json."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import manifold3d as mf
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.checks import check_feature_geometry
from shrinkfold.codes import Codes, Patch, Pattern, Piece, dots_per_row, validate_pattern
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import (
    cross_section,
    layout_from_codes,
    layout_from_json,
    layout_to_json,
    patch_pattern,
    read_layout,
    ring_area,
)
from shrinkfold.rules import FEATURE_PROBE_MM
from tests.core.families import analytic_area, bar_patterns, dual_patterns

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


def _edited_layout(tmp_path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    codes = Codes(
        10.0,
        (
            Patch(0, 0, (5, 5), "one_axis", 90.0, 0.24, "up"),
            Patch(0, 1, (15, 5), "one_axis", 90.0, 0.24, "up"),
        ),
    )
    doc = layout_to_json(layout_from_codes(assign_patterns(codes, load_calibration())))
    edit(doc)
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(doc))
    return path


def _shift_first_bottom_polygon(doc: dict[str, Any]) -> None:
    item = doc["resin"]["bottom"][0]
    item["outer"] = [[x - 15.0, y] for x, y in item["outer"]]


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (
            _shift_first_bottom_polygon,
            r"of patch \(0, 0\)'s bottom resin lies off the film; .* edited by hand\?",
        ),
        (
            lambda doc: doc["z"].__setitem__("film", [0.0, -0.3]),
            r"z\.film \[0, -0\.3\]: its top must lie above its bottom",
        ),
        (
            lambda doc: doc["pieces"][0]["outer"].__setitem__(1, [1.0, "x"]),
            r"pieces\[0\]\.outer: a point is not two numbers",
        ),
        (
            lambda doc: doc["resin"]["bottom"][1].__setitem__("outer", [[0, 0], [1, 1]]),
            r"resin\.bottom\[1\]\.outer: a ring needs 3 or more",
        ),
    ],
)
def test_a_hand_edited_layout_is_refused_naming_what_and_where(
    tmp_path: Path, edit: Callable[[dict[str, Any]], None], needle: str
) -> None:
    path = _edited_layout(tmp_path, edit)
    with pytest.raises(ShrinkfoldError, match=needle) as caught:
        read_layout(path)
    assert str(caught.value).startswith(f"{path}: ")
    read_layout(_edited_layout(tmp_path, lambda doc: None))  # the unedited one reads


def _nudge_first_bottom_polygon(dx: float) -> Callable[[dict[str, Any]], None]:
    def edit(doc: dict[str, Any]) -> None:
        item = doc["resin"]["bottom"][0]
        item["outer"] = [[x + dx, y] for x, y in item["outer"]]

    return edit


def test_resin_within_a_rounding_of_the_film_edge_reads_back(tmp_path: Path) -> None:
    # a clipped bar ends on the film's edge; layout.json rounds to 1e-6 mm, which can put it a
    # hair past the edge: that is not a hand edit
    codes = Codes(
        10.0,
        (Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up", clipped=True),),
        outline=(Piece(((0.0, 0.0), (10.0, 0.0), (10.0, 7.3), (0.0, 7.3))),),
    )
    doc = layout_to_json(layout_from_codes(assign_patterns(codes, load_calibration())))
    tops = [max(y for _, y in item["outer"]) for item in doc["resin"]["bottom"]]
    assert max(tops) == pytest.approx(7.3)  # the bars run to the edge
    for item in doc["resin"]["bottom"]:
        item["outer"] = [[x, y + 2e-6 if y > 7.29 else y] for x, y in item["outer"]]
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(doc))
    read_layout(path)
    for item in doc["resin"]["bottom"]:
        item["outer"] = [[x, y + 0.05 if y > 7.29 else y] for x, y in item["outer"]]
    path.write_text(json.dumps(doc))
    with pytest.raises(ShrinkfoldError, match="lies off the film"):
        read_layout(path)


def test_a_build_that_allowed_its_resin_off_the_film_reads_back(tmp_path: Path) -> None:
    path = _edited_layout(tmp_path, _shift_first_bottom_polygon)
    check = {"ok": False, "checks": [{"name": "resin_inside_film", "ok": False, "detail": "x"}]}
    (tmp_path / "check.json").write_text(json.dumps(check))
    read_layout(path)  # --allow-failed-checks wrote it so: masks OUT and simulate OUT take it


def test_a_design_scripts_clipped_flags_are_taken_from_its_outline_silently() -> None:
    import warnings

    from shrinkfold.layout import with_outline_clipping

    codes = Codes(
        10.0,
        (Patch(0, 0, (5, 5), "flat"), Patch(0, 1, (15, 5), "flat")),
        outline=(Piece(((0.0, 0.0), (20.0, 0.0), (20.0, 9.0), (0.0, 9.0))),),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        fixed = with_outline_clipping(codes, "d.py (its codes)", warn=False)
    assert [p.clipped for p in fixed.patches] == [True, True]
    with pytest.warns(UserWarning, match=r"says false, 10 mm\^2 of its square is not film"):
        with_outline_clipping(codes, "codes.json")


def test_layout_json_round_trip() -> None:
    codes = Codes(10.0, (Patch(0, 0, (5, 5), "dual_axis", 30.0, 0.15, "down"),))
    layout = layout_from_codes(assign_patterns(codes, load_calibration()))
    doc = layout_to_json(layout)
    again = layout_from_json(doc)
    assert layout_to_json(again) == doc
    assert again.resin_area("top") == pytest.approx(layout.resin_area("top"), rel=1e-6)
    assert isinstance(cross_section(again.pieces), mf.CrossSection)


# -- pattern families (docs/patterns.md) ---------------------------------------------------------


@st.composite
def family_patches(draw: st.DrawFn, axis: float | None = None) -> Patch:
    """One patch at (5, 5) of L = 10 with a valid family pattern; ``axis`` None = any axis."""
    ptype = draw(st.sampled_from(["one_axis", "dual_axis"]))
    upper = 180.0 if ptype == "one_axis" else 90.0
    a = draw(st.floats(0.0, upper, exclude_max=True)) if axis is None else axis
    family = bar_patterns if ptype == "one_axis" else dual_patterns
    pattern = draw(family("bottom", L))
    validate_pattern(pattern, L)  # the strategies draw what the reader accepts
    return Patch(0, 0, (5.0, 5.0), ptype, a, 0.2, "up", pattern=pattern)  # type: ignore[arg-type]


@settings(max_examples=60)
@given(family_patches())
def test_every_family_feature_and_gap_is_at_least_05_mm(patch: Patch) -> None:
    """An inward offset of just under 0.25 mm keeps every component (features >= 0.5 mm), an
    outward one merges none (gaps >= 0.5 mm), and the build's geometric checks agree."""
    cs = patch_pattern(patch, L)
    parts = cs.decompose()
    assert parts
    for part in parts:
        shrunk = part.offset(-FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
        assert not shrunk.is_empty() and len(shrunk.decompose()) == 1
    assert len(cs.offset(FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0).decompose()) == len(parts)
    layout = layout_from_codes(Codes(L, (patch,)))
    assert all(c.ok for c in check_feature_geometry(layout))


@settings(max_examples=60)
@given(family_patches(axis=0.0), st.sampled_from([0.0, 90.0]))
def test_family_area_is_the_analytic_area(patch: Patch, axis: float) -> None:
    """count x dashes x dash x width, n^2 x edge^2, ... (axis 0 and 90: nothing is clipped at an
    angle; dots are square to the patch at any axis, tested below)."""
    assert patch.pattern is not None
    if patch.type == "dual_axis":
        axis = 0.0  # the dual-axis range is [0, 90)
    turned = Patch(0, 0, patch.center_mm, patch.type, axis, 0.2, "up", pattern=patch.pattern)
    expected = analytic_area(patch.pattern, L)
    assert patch_pattern(turned, L).area() == pytest.approx(expected, rel=1e-6)


@given(
    edge=st.floats(0.5, 2.0),
    gap=st.floats(0.5, 3.0),
    axis=st.floats(0.0, 90.0, exclude_max=True),
)
def test_dots_are_square_to_the_patch_at_any_axis(edge: float, gap: float, axis: float) -> None:
    pattern = Pattern("dots", "bottom", edge, params={"pitch_mm": edge + gap})
    at = patch_pattern(Patch(0, 0, (5.0, 5.0), "dual_axis", axis, 0.2, "up", pattern=pattern), L)
    ref = patch_pattern(Patch(0, 0, (5.0, 5.0), "dual_axis", 0.0, 0.2, "up", pattern=pattern), L)
    assert at.area() == pytest.approx(analytic_area(pattern, L), rel=1e-6)
    assert (at - ref).area() < 1e-6 and (ref - at).area() < 1e-6
    n = dots_per_row(pattern, L)
    assert len(at.decompose()) == n * n
    x0, y0, x1, y1 = at.bounds()  # centred, within L - 1 mm
    assert (x0 + x1) / 2 == pytest.approx(5.0) and (y0 + y1) / 2 == pytest.approx(5.0)
    assert x1 - x0 <= L - 1.0 + 1e-6


@settings(max_examples=60)
@given(family_patches())
def test_family_patterns_are_symmetric_under_the_half_turn(patch: Patch) -> None:
    cs = patch_pattern(patch, L)
    turned = cs.translate((-5.0, -5.0)).rotate(180.0).translate((5.0, 5.0))
    assert (cs - turned).area() < 1e-6 * max(cs.area(), 1.0)
    assert (turned - cs).area() < 1e-6 * max(cs.area(), 1.0)


def test_dashes_are_whole_centred_and_keep_the_clearance() -> None:
    pattern = Pattern("bars", "bottom", 0.8, count=1, params={"dash_mm": 1.0, "gap_mm": 1.0})
    patch = Patch(0, 0, (5.0, 5.0), "one_axis", 0.0, 0.2, "up", pattern=pattern)
    parts = sorted((p.bounds() for p in patch_pattern(patch, L).decompose()), key=lambda b: b[1])
    # dashes at v = 0, +-2, +-4 (ends at +-4.5 = L/2 - 0.5); the next one (+-6) is left out
    assert [round((b[1] + b[3]) / 2 - 5.0, 6) for b in parts] == [-4.0, -2.0, 0.0, 2.0, 4.0]
    assert all((b[2] - b[0], b[3] - b[1]) == pytest.approx((0.8, 1.0)) for b in parts)
    # at 45 deg the dashes that would leave the square are dropped, never cut
    three = replace(pattern, count=3)
    oblique = Patch(0, 0, (5.0, 5.0), "one_axis", 45.0, 0.2, "up", pattern=three)
    cs = patch_pattern(oblique, L)
    kept = len(cs.decompose())
    assert kept < 15 and cs.area() == pytest.approx(kept * 0.8, rel=1e-6)


def test_dashed_bars_never_run_on_into_the_neighbour() -> None:
    from shrinkfold.checks import check_neighbour_fusion

    dashed = Pattern("bars", "bottom", 1.0, params={"dash_mm": 4.5, "gap_mm": 0.5})
    solid = Pattern("bars", "bottom", 1.0)
    for a, b in ((dashed, dashed), (solid, dashed)):
        codes = Codes(
            L,
            (
                Patch(0, 0, (5.0, 5.0), "one_axis", 0.0, 0.2, "up", pattern=a),
                Patch(1, 0, (5.0, 15.0), "one_axis", 0.0, 0.2, "up", pattern=b),
            ),
        )
        layout = layout_from_codes(codes)
        assert all(c.ok for c in check_neighbour_fusion(codes, layout))
        assert len(layout.resin["bottom"][1].polygons) == 3  # one 4.5 mm dash per bar

"""build123d features and the sheet: volumes equal layout areas x thickness, named STEP bodies."""

from __future__ import annotations

from pathlib import Path

import build123d as bd
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.cad import (
    Cross,
    DashedBars,
    FilmSheet,
    IslandArray,
    Lines,
    ParallelBars,
    build_sheet,
    export_sheet,
)
from shrinkfold.cad.manifold_check import manifold_checks, merged_mesh, to_manifold

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.codes import Codes, Patch, Pattern, parse_codes
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import layout_from_codes, patch_pattern
from tests.conftest import families_doc

CAL = load_calibration()


def test_parallel_bars_feature_is_the_layout_pattern() -> None:
    bars = ParallelBars(patch_size=10.0, bar_width=1.2, axis_deg=30.0, thickness=0.1)
    patch = Patch(
        0, 0, (0, 0), "one_axis", 30.0, 0.24, "up", pattern=Pattern("bars", "bottom", 1.2)
    )
    assert bars.volume == pytest.approx(patch_pattern(patch, 10.0).area() * 0.1, rel=1e-9)
    assert len(bars.solids()) == 3
    bb = bars.bounding_box()
    assert pytest.approx(0.0) == bb.min.Z and pytest.approx(0.1) == bb.max.Z


def test_cross_feature_and_align() -> None:
    cross = Cross(patch_size=10.0, bar_width=2.0, thickness=0.2)
    assert cross.volume == pytest.approx((2 * 9 * 2 - 4) * 0.2)
    lifted = Cross(10.0, 2.0, align=(bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN))
    assert pytest.approx(0.0) == lifted.bounding_box().min.Z


def test_film_sheet_feature() -> None:
    codes = Codes(10.0, (Patch(0, 0, (5, 5), "flat"), Patch(0, 1, (15, 5), "flat")))
    layout = layout_from_codes(codes)
    film = FilmSheet(layout.pieces, thickness=0.3)
    assert film.volume == pytest.approx(60.0)


@st.composite
def code_grids(draw: st.DrawFn) -> Codes:
    rows, cols = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    patches = []
    for r in range(rows):
        for c in range(cols):
            ptype = draw(st.sampled_from(["flat", "one_axis", "dual_axis"]))
            center = (10.0 * c + 5, 10.0 * r + 5)
            if ptype == "flat":
                patches.append(Patch(r, c, center, "flat"))
                continue
            lo = 0.226 if ptype == "one_axis" else 0.08
            hi = 0.313 if ptype == "one_axis" else 0.192
            axis = draw(st.floats(0, 180 if ptype == "one_axis" else 90, exclude_max=True))
            patches.append(
                Patch(
                    r,
                    c,
                    center,
                    ptype,
                    axis,
                    draw(st.floats(lo, hi)),
                    draw(st.sampled_from(["up", "down"])),
                )  # type: ignore[arg-type]
            )
    return assign_patterns(Codes(10.0, tuple(patches)), CAL)


def float32_volume_tolerance(manifold: object, V: np.ndarray) -> float:
    """How far manifold3d's volume may read off: it keeps vertices in float32, each moving by
    up to |x| 2^-24 per axis, so the volume by up to the surface area times that (a 1.2 mm^3
    cross 30 mm out read 1.2e-6 off, which a flat rel=1e-6 failed on)."""
    shift = float(np.abs(V).max()) * 2.0**-24 * np.sqrt(3.0)
    return float(manifold.surface_area()) * shift  # type: ignore[attr-defined]


@settings(max_examples=15)
@given(code_grids())
def test_resin_volume_is_pattern_area_times_thickness(codes: Codes) -> None:
    layout = layout_from_codes(codes)
    bodies = build_sheet(layout)
    for side, body in (("top", bodies.resin_top), ("bottom", bodies.resin_bottom)):
        expected = (
            sum(
                patch_pattern(p, 10.0).area()
                for p in codes.patches
                if p.pattern is not None and p.pattern.side == side
            )
            * 0.1
        )
        if body is None:
            assert expected == 0.0
            continue
        V, F = merged_mesh(body)
        manifold = to_manifold(V, F)
        tolerance = float32_volume_tolerance(manifold, V)
        assert manifold.volume() == pytest.approx(expected, rel=1e-9, abs=tolerance)
    checks, _ = manifold_checks(bodies, layout)
    assert all(c.ok for c in checks), [c.detail for c in checks if not c.ok]


def test_resin_volume_of_a_cross_far_from_the_origin() -> None:
    # the case hypothesis found: float32 vertices 30 mm out move the volume by 1.2e-6 of it,
    # inside the rounding bound; a cross 0.01 mm wider would be 1e-2 off and must fail
    patches = [
        Patch(r, c, (10.0 * c + 5, 10.0 * r + 5), "flat")
        for r in range(2)
        for c in range(3)
        if (r, c) != (1, 2)
    ]
    cross = Pattern("cross", "bottom", 0.705)
    patches.append(Patch(1, 2, (25.0, 15.0), "dual_axis", 0.0, 0.0898, "up", pattern=cross))
    layout = layout_from_codes(Codes(10.0, tuple(patches)))
    body = build_sheet(layout).resin_bottom
    assert body is not None
    V, F = merged_mesh(body)
    manifold = to_manifold(V, F)
    tolerance = float32_volume_tolerance(manifold, V)
    exact = patch_pattern(patches[-1], 10.0).area() * 0.1
    wider = (
        patch_pattern(
            Patch(
                1,
                2,
                (25.0, 15.0),
                "dual_axis",
                0.0,
                0.0898,
                "up",
                pattern=Pattern("cross", "bottom", 0.715),
            ),
            10.0,
        ).area()
        * 0.1
    )
    assert abs(manifold.volume() - exact) <= tolerance
    assert abs(manifold.volume() - wider) > 100 * tolerance


def test_step_has_three_named_bodies(tmp_path: Path) -> None:
    codes = assign_patterns(
        Codes(
            10.0,
            (
                Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up"),
                Patch(0, 1, (15, 5), "dual_axis", 0.0, 0.15, "down"),
            ),
        ),
        CAL,
    )
    layout = layout_from_codes(codes)
    written = export_sheet(build_sheet(layout), tmp_path)
    assert {p.name for p in written} == {
        "flat.step",
        "film.stl",
        "resin_top.stl",
        "resin_bottom.stl",
    }
    step = bd.import_step(tmp_path / "flat.step")
    labels = {child.label: child.volume for child in step.children}
    assert labels == {
        "film": pytest.approx(200 * 0.3),
        "resin_top": pytest.approx(layout.resin_area("top") * 0.1),
        "resin_bottom": pytest.approx(layout.resin_area("bottom") * 0.1),
    }


def test_side_without_resin_has_no_body(tmp_path: Path) -> None:
    codes = assign_patterns(Codes(10.0, (Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up"),)), CAL)
    bodies = build_sheet(layout_from_codes(codes))
    assert bodies.resin_top is None
    written = export_sheet(bodies, tmp_path)
    assert not (tmp_path / "resin_top.stl").exists() and len(written) == 3


def test_a_broken_mesh_is_not_a_manifold() -> None:
    cube = bd.Box(1, 1, 1)
    V, F = merged_mesh(cube)
    assert to_manifold(V, F).volume() == pytest.approx(1.0)
    broken = to_manifold(V, F[:-1])  # one triangle missing: open
    assert broken.is_empty()


def test_dashed_bars_and_island_array_are_the_layout_patterns() -> None:
    dashed = DashedBars(10.0, 0.8, dash=1.5, gap=0.75, axis_deg=30.0, count=2, thickness=0.1)
    pattern = Pattern("bars", "bottom", 0.8, count=2, params={"dash_mm": 1.5, "gap_mm": 0.75})
    patch = Patch(0, 0, (0, 0), "one_axis", 30.0, 0.24, "up", pattern=pattern)
    area = patch_pattern(patch, 10.0)
    assert dashed.volume == pytest.approx(area.area() * 0.1, rel=1e-9)
    assert len(dashed.solids()) == len(area.decompose())
    islands = IslandArray(10.0, edge=0.7, pitch=1.5, thickness=0.2)
    assert len(islands.solids()) == 25  # (5 - 1) * 1.5 + 0.7 <= 9 mm < (7 - 1) * 1.5 + 0.7
    assert islands.volume == pytest.approx(25 * 0.7 * 0.7 * 0.2, rel=1e-6)  # Clipper2 grid
    assert len(IslandArray(10.0, 0.7, 1.5, count=3).solids()) == 9
    with pytest.raises(ShrinkfoldError, match=r"CAD dots: .*leaves 0.3 mm between 0.7 mm"):
        IslandArray(10.0, edge=0.7, pitch=1.0)
    with pytest.raises(ShrinkfoldError, match=r"'params.gap_mm' 0.2 mm is below"):
        DashedBars(10.0, 0.8, dash=1.0, gap=0.2)


def test_lines_are_the_layout_pattern() -> None:
    lines = Lines(10.0, 0.5, pitch=4.0, phase=1.2, axis_deg=30.0, thickness=0.1)
    params = {"line_pitch_mm": 4.0, "offset_mm": [1.2, 0.0]}
    pattern = Pattern("bars", "bottom", 0.5, count=1, params=params)
    area = patch_pattern(Patch(0, 0, (0, 0), "one_axis", 30.0, 0.15, "up", pattern=pattern), 10.0)
    assert lines.volume == pytest.approx(area.area() * 0.1, rel=1e-9)
    assert len(lines.solids()) == len(area.decompose()) >= 3
    with pytest.raises(ShrinkfoldError, match=r"CAD bars: .*leaves -0.05 mm between 0.5 mm lines"):
        Lines(10.0, 0.5, pitch=0.7)


def test_family_sheet_volumes_are_layout_areas_times_thickness() -> None:
    codes = parse_codes(families_doc(), "families.json")
    layout = layout_from_codes(assign_patterns(codes, CAL))
    bodies = build_sheet(layout)
    for side, body in (("top", bodies.resin_top), ("bottom", bodies.resin_bottom)):
        assert body is not None
        V, F = merged_mesh(body)
        expected = layout.resin_area(side) * layout.thickness(side)
        assert to_manifold(V, F).volume() == pytest.approx(expected, rel=1e-6)
    assert len(bodies.resin_top.solids()) == 25 + 1  # type: ignore[union-attr]  # dots + cross
    checks, _ = manifold_checks(bodies, layout)
    assert all(c.ok for c in checks), [c.detail for c in checks if not c.ok]

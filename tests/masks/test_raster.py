"""The exact rasteriser and the frame: pixel area = polygon area, mirror, centring, clipping."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from shrinkfold.masks.frame import Frame, side_frame
from shrinkfold.masks.profile import load_profile
from shrinkfold.masks.raster import coverage, pixel_area, rasterize, ring_signed_area

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import Layout, Polygon


def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


coord = st.floats(2.0, 190.0, allow_nan=False)


@given(coord, coord, st.floats(0.3, 60.0), st.floats(0.3, 60.0), st.booleans())
def test_rectangle_coverage_is_exact(x: float, y: float, w: float, h: float, ccw: bool) -> None:
    ring = rect(x, y, min(x + w, 199.0), min(y + h, 199.0))
    if not ccw:
        ring = ring[::-1]
    cov = coverage([ring], (200, 200))
    assert cov.min() >= 0.0 and cov.max() <= 1.0
    assert cov.sum() == pytest.approx(abs(ring_signed_area(ring)), rel=1e-9, abs=1e-9)


@given(
    st.floats(30.0, 170.0),
    st.floats(30.0, 170.0),
    st.floats(10.0, 25.0),
    st.integers(3, 40),
    st.floats(0.0, 6.3),
)
def test_polygon_with_hole_area_exact_and_grey_within_rounding(
    cx: float, cy: float, r: float, n: int, phase: float
) -> None:
    t = phase + np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    outer = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    hole = np.column_stack([cx + 0.4 * r * np.cos(t), cy + 0.4 * r * np.sin(t)])[::-1]
    area = ring_signed_area(outer) + ring_signed_area(hole)
    cov = coverage([outer, hole], (200, 200))
    assert cov.sum() == pytest.approx(area, rel=1e-9)
    mask = rasterize([outer, hole], (200, 200))
    assert mask.dtype == np.uint8
    # 8-bit grey rounds each partly covered pixel by at most half a level
    partial = int(((cov > 0) & (cov < 1)).sum())
    assert abs(mask.sum() / 255.0 - area) <= 0.5 / 255 * partial + 1e-9
    # the centre lies in the hole, a point between the rings is cured
    assert mask[int(cy), int(cx)] == 0


def test_clipping_at_the_image_edges_keeps_what_is_inside() -> None:
    ring = rect(-20.5, -3.25, 30.5, 12.75)
    assert coverage([ring], (10, 25)).sum() == pytest.approx(25 * 10)
    ring = rect(-20.5, 2.25, 10.5, 4.75)
    assert coverage([ring], (10, 25)).sum() == pytest.approx(10.5 * 2.5)


def test_pillow_over_fills_and_we_do_not() -> None:
    """FACTS: a 1 mm bar at 50 um: Pillow about +5 %, exact coverage within 0.1 %."""
    from PIL import Image, ImageDraw

    ring = rect(40.3, 30.3, 60.3, 230.3)  # 20 x 200 px: 1 x 10 mm at 50 um
    ours = rasterize([ring], (300, 100)).sum() / 255
    img = Image.new("L", (100, 300))
    ImageDraw.Draw(img).polygon([tuple(p) for p in ring], fill=255)
    pillow = np.asarray(img).sum() / 255
    assert abs(ours - 4000) / 4000 < 1e-3
    assert (pillow - 4000) / 4000 > 0.03


def test_full_hd_mask_is_fast() -> None:
    t = np.linspace(0, 2 * math.pi, 4000, endpoint=False)
    rings = [np.column_stack([960 + 500 * np.cos(t), 540 + 500 * np.sin(t)])]
    rings += [rect(100 + 40 * i, 100, 120 + 40 * i, 980) for i in range(20)]
    rasterize(rings, (1080, 1920))
    start = time.perf_counter()
    for _ in range(5):
        rasterize(rings, (1080, 1920))
    ms = (time.perf_counter() - start) / 5 * 1000
    assert ms < 500  # the CONTRACT figure (<= 50 ms) is measured by bench/mask_bench.py


def _layout(poly: Polygon) -> Layout:
    return Layout(
        pieces=(poly,),
        resin={"top": (), "bottom": ()},
        z={"film": (0.0, 0.3), "top": (0.3, 0.4), "bottom": (-0.1, 0.0)},
        patch_size_mm=10.0,
        origin=(0.0, 0.0),
    )


@given(st.floats(-500, 500), st.floats(-500, 500))
def test_frame_centres_the_part_and_mirrors_the_bottom(dx: float, dy: float) -> None:
    profile = load_profile()
    layout = _layout(Polygon(rect(dx, dy, dx + 30.0, dy + 20.0)))
    top = side_frame(layout, profile, "top")
    bottom = side_frame(layout, profile, "bottom")
    # a small square near the film's lower-left (-x, -y) corner
    mark = rect(dx + 1, dy + 1, dx + 3, dy + 2)
    mt = rasterize([top.to_pixels(mark)], top.shape)
    mb = rasterize([bottom.to_pixels(mark)], bottom.shape)
    assert mt.sum() == mb.sum()
    np.testing.assert_array_equal(mb, mt[:, ::-1])  # turned over about y: mirrored in x
    rows, cols = np.nonzero(mt)
    # the part's box is centred: the mark sits 14..12 mm left and 9..8 mm below the centre
    assert cols.min() == 960 - 280 and cols.max() == 960 - 240 - 1
    assert rows.max() == 540 + 180 - 1 and rows.min() == 540 + 160  # row 0 = +y edge
    full = rasterize([top.to_pixels(rect(dx, dy, dx + 30.0, dy + 20.0))], top.shape)
    r, c = np.nonzero(full)
    assert (c.min() + c.max() + 1) / 2 == pytest.approx(960, abs=0.5)
    assert (r.min() + r.max() + 1) / 2 == pytest.approx(540, abs=0.5)


def test_too_big_part_names_the_overshoot() -> None:
    layout = _layout(Polygon(rect(0, 0, 100.5, 40)))
    with pytest.raises(ShrinkfoldError, match=r"4\.50 mm too wide \(try --printer mipsl_4k\)$"):
        side_frame(layout, load_profile(), "top")
    both = _layout(Polygon(rect(0, 0, 200, 110)))
    with pytest.raises(ShrinkfoldError, match=r"8\.00 mm too wide and 2\.00 mm too tall$"):
        side_frame(both, load_profile("mipsl_4k"), "top")  # the largest field: no hint


def test_pixel_area_units() -> None:
    frame = Frame((0.0, 0.0), 0.05, (1920, 1080), False)
    mask = rasterize([frame.to_pixels(rect(-5, -0.5, 5, 0.5))], frame.shape)
    assert pixel_area(mask, 0.05) == pytest.approx(10.0, rel=1e-3)

"""The fold pictures' captions and the error map's colour bar (sim/output.py)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image, ImageDraw
from shrinkfold.sim.output import (
    CAPTION_PX,
    caption_font,
    distance_rgb,
    draw_colour_bar,
    draw_scale_bar,
    scale_bar_mm,
)


def test_the_colour_bar_runs_blue_to_red_and_is_labelled() -> None:
    image = Image.new("RGB", (640, 420), (255, 255, 255))
    draw_colour_bar(image, 2.07)
    pixels = np.asarray(image).astype(int)
    # the bar's row: its left end is the map's 0 (blue), its right end the map's max (red)
    bar = pixels[420 - 10 - CAPTION_PX - 10 + 5]
    coloured = np.flatnonzero((bar != 255).any(axis=1))
    left, right = bar[coloured[1]], bar[coloured[-2]]
    assert np.abs(left - distance_rgb(np.array([0.0]))[0]).max() < 12
    assert np.abs(right - distance_rgb(np.array([1.0]))[0]).max() < 12
    # the labels below and above it are drawn (dark text), not left out
    below = pixels[420 - CAPTION_PX - 5 : 420 - 2, 12:240]
    above = pixels[420 - 10 - 2 * CAPTION_PX - 15 : 420 - 10 - CAPTION_PX - 12, 12:240]
    assert (below.sum(axis=2) < 200).sum() > 20 and (above.sum(axis=2) < 200).sum() > 20


def test_captions_are_larger_than_the_bitmap_font() -> None:
    font = caption_font()
    box = font.getbbox("distance to target, blue 0 - red 2.07 mm")
    assert box[3] - box[1] >= 10  # Pillow's bitmap default is about 8 px tall


@given(st.floats(0.5, 500.0), st.integers(200, 2000))
def test_the_scale_bar_is_a_round_length_of_about_a_fifth_of_the_width(
    px_per_mm: float, width: int
) -> None:
    length = scale_bar_mm(px_per_mm, width)
    mantissa = length / 10 ** math.floor(math.log10(length))
    assert any(math.isclose(mantissa, m) for m in (1.0, 2.0, 5.0))
    assert width / 12.5 <= length * px_per_mm <= width / 5 * (1 + 1e-9)


def test_the_scale_bar_is_drawn_at_the_bottom_right_as_long_as_it_says() -> None:
    image = Image.new("RGB", (640, 420), (255, 255, 255))
    draw_scale_bar(ImageDraw.Draw(image), image.size, 20.0)  # 5 mm: 100 px
    row = np.asarray(image)[420 - 14].astype(int)
    dark = np.flatnonzero(row.sum(axis=1) < 200)
    assert abs(dark.max() - (640 - 14)) <= 1 and abs((dark.max() - dark.min()) - 100) <= 3

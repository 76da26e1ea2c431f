"""Pattern offsets (params.offset_mm) and placing clipped patches' patterns on the film."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from shrinkfold.codes import (
    OFFSET_PARAM,
    Codes,
    Patch,
    Pattern,
    Piece,
    codes_to_json,
    parse_codes,
)
from shrinkfold.layout import (
    film_section,
    patch_pattern,
    pattern_local,
    place_on_film,
    square,
)
from shrinkfold.rules import AREA_EPS_MM2, PATTERN_CLEARANCE_MM

L = 10.0
SHORT_BAR = Pattern("bars", "bottom", 0.5, count=1, length_mm=5.6)


def shifted(pattern: Pattern, du: float, dv: float) -> Pattern:
    return Pattern(
        pattern.kind,
        pattern.side,
        pattern.bar_width_mm,
        count=pattern.count,
        length_mm=pattern.length_mm,
        arm_length_mm=pattern.arm_length_mm,
        params={**pattern.params, OFFSET_PARAM: [du, dv]},
    )


@pytest.mark.parametrize(
    "pattern",
    [
        SHORT_BAR,
        Pattern("cross", "bottom", 0.5, arm_length_mm=2.4),
        Pattern("dots", "bottom", 0.5, params={"pitch_mm": 2.0}),
    ],
)
def test_offset_shifts_every_ring_in_the_patch_frame(pattern: Pattern) -> None:
    base = pattern_local(pattern, L, 0.0)
    moved = pattern_local(shifted(pattern, 1.25, -0.75), L, 0.0)
    assert len(base) == len(moved)
    for a, b in zip(base, moved, strict=True):
        assert np.allclose(b - a, [1.25, -0.75])


def test_offset_is_along_the_axis_in_the_world() -> None:
    # u runs along the axis: at 90 deg a shift du moves the resin along +y
    patch = Patch(0, 0, (5.0, 5.0), "one_axis", 90.0, 0.15, "up", pattern=SHORT_BAR)
    moved = Patch(0, 0, (5.0, 5.0), "one_axis", 90.0, 0.15, "up", pattern=shifted(SHORT_BAR, 2, 0))
    bounds0 = np.asarray(patch_pattern(patch, L).bounds())
    bounds1 = np.asarray(patch_pattern(moved, L).bounds())
    assert np.allclose(bounds1 - bounds0, [0.0, 2.0, 0.0, 2.0], atol=1e-9)


def test_offset_round_trips_and_bad_offsets_name_the_field() -> None:
    patch = Patch(0, 0, (5.0, 5.0), "one_axis", 0.0, 0.15, "up", pattern=shifted(SHORT_BAR, 1, 2))
    doc = codes_to_json(Codes(L, (patch,)))
    assert doc["patches"][0]["pattern"]["params"][OFFSET_PARAM] == [1, 2]
    back = parse_codes(json.loads(json.dumps(doc)))
    assert back.patches[0].pattern is not None
    assert back.patches[0].pattern.offset == (1.0, 2.0)
    for bad, message in [
        ("left", "must be \\[du, dv\\]"),
        ([1.0, 2.0, 3.0], "must be \\[du, dv\\]"),
        ([1.0, True], "must be \\[du, dv\\]"),
        ([6.0, 5.0], "off the 10 mm patch"),
    ]:
        doc["patches"][0]["pattern"]["params"][OFFSET_PARAM] = bad
        with pytest.raises(Exception, match=f"params.{OFFSET_PARAM}.*{message}|{message}"):
            parse_codes(json.loads(json.dumps(doc)))


def grazed_codes(angle_deg: float, pattern: Pattern) -> Codes:
    """A 10 mm patch of which the outline keeps the lower-left 6.5 x 6.5 mm (the film
    continues to the lower left), with ``pattern`` on it."""
    a = math.radians(angle_deg)
    # a large square turned by angle_deg whose corner region covers the patch's lower left
    half = 20.0
    corner = np.array([6.5, 6.5])
    ring = np.array([[0, 0], [-1, 0], [-1, -1], [0, -1]], dtype=float) * 2 * half
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    outer = tuple((float(x), float(y)) for x, y in (ring @ rot.T + corner))
    patch = Patch(0, 0, (5.0, 5.0), "one_axis", 30.0, 0.15, "up", clipped=True, pattern=pattern)
    return Codes(L, (patch,), outline=(Piece(outer),))


def test_a_grazed_patch_gets_its_short_bar_on_the_film() -> None:
    codes = grazed_codes(0.0, SHORT_BAR)
    film = film_section(codes)
    before = patch_pattern(codes.patches[0], L, film).area()
    placed = place_on_film(codes)
    patch = placed.patches[0]
    assert patch.pattern is not None and OFFSET_PARAM in patch.pattern.params
    resin = patch_pattern(patch, L)
    assert (resin - film).area() <= AREA_EPS_MM2  # wholly on the film (the placement's rule)
    assert resin.area() == pytest.approx(0.5 * 5.6, rel=1e-6)  # the whole bar is printed
    assert resin.area() > before + 0.5


def test_unclipped_explicit_and_full_length_patterns_stay() -> None:
    codes = grazed_codes(0.0, SHORT_BAR)
    assert place_on_film(codes, keys=[]) == codes  # an explicit pattern is kept as written
    full = grazed_codes(0.0, Pattern("bars", "bottom", 0.5))
    # full-length bars reach the square's edge: any shift would fuse them with a neighbour
    assert place_on_film(full) == full
    open_patch = Codes(
        L, (Patch(0, 0, (5.0, 5.0), "one_axis", 30.0, 0.15, "up", pattern=SHORT_BAR),)
    )
    assert place_on_film(open_patch) == open_patch


@settings(max_examples=25, deadline=None)
@example(angle=67.375, length=4.7578125, axis=45.0)  # left 1e-8 mm^2 off the film (round-off)
@given(
    angle=st.floats(0.0, 90.0),
    length=st.floats(1.0, 8.0),
    axis=st.sampled_from([0.0, 30.0, 45.0, 90.0, 135.0]),
)
def test_placed_patterns_are_on_the_film_and_clear_of_the_edge(
    angle: float, length: float, axis: float
) -> None:
    pattern = Pattern("bars", "bottom", 0.5, count=1, length_mm=length)
    base = grazed_codes(angle, pattern)
    codes = base.with_patches([Patch(**{**base.patches[0].__dict__, "axis_deg": axis})])
    placed = place_on_film(codes).patches[0]
    assert placed.pattern is not None
    if OFFSET_PARAM not in placed.pattern.params:
        return  # no step fits it wholly on the film: it stays where CONTRACT draws it
    resin = patch_pattern(placed, L)
    # within the placement's own rule (AREA_EPS_MM2): clipping leaves 1e-8 mm^2 of round-off
    # (angle 67.375, length 4.758, axis 45)
    assert (resin - film_section(codes)).area() <= AREA_EPS_MM2
    assert (resin - square(placed.center_mm, L - PATTERN_CLEARANCE_MM)).area() <= AREA_EPS_MM2
    assert resin.area() == pytest.approx(0.5 * length, rel=1e-6)

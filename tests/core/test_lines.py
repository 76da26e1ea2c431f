"""Lines: bars every pitch, phased to run on across patches (docs/patterns.md, "Lines")."""

from __future__ import annotations

import math

import manifold3d as mf
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from shrinkfold.checks import check_feature_geometry, check_neighbour_fusion
from shrinkfold.codes import Codes, Patch, Pattern, codes_to_json, parse_codes, validate_pattern
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import cross_section, layout_from_codes, phase_lines
from shrinkfold.lookup import Family, lookup_toml, parse_family, reads_as_part

L = 10.0


def _lines(pitch: float, width: float = 0.5) -> Pattern:
    return Pattern("bars", "bottom", width, count=1, params={"line_pitch_mm": pitch})


def _grid(pattern: Pattern, axis: float, n: int = 3) -> Codes:
    patches = tuple(
        Patch(i, j, ((j + 0.5) * L, (i + 0.5) * L), "one_axis", axis, 0.15, "up", pattern=pattern)
        for i in range(n)
        for j in range(n)
    )
    return Codes(L, patches)


def _chord(u0: float, axis: float, size: float) -> float:
    """Length of the line {x . u = u0} inside the square [0, size]^2 (mm)."""
    a = math.radians(axis)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    lo, hi = -math.inf, math.inf
    for k in range(2):  # 0 <= u0 u_k + s v_k <= size
        if abs(v[k]) < 1e-12:
            if not 0.0 <= u0 * u[k] <= size:
                return 0.0
            continue
        s1, s2 = (0.0 - u0 * u[k]) / v[k], (size - u0 * u[k]) / v[k]
        lo, hi = max(lo, min(s1, s2)), min(hi, max(s1, s2))
    return max(0.0, hi - lo)


def _shortfalls(codes: Codes, axis: float) -> list[float]:
    """How much shorter than its chord through the grid each line is (mm): the bottom resin
    with the gaps at the patch edges closed (a 0.35 mm closing), one component per line."""
    layout = layout_from_codes(codes)
    resin = cross_section([p for r in layout.resin["bottom"] for p in r.polygons])
    closed = resin.offset(0.35, mf.JoinType.Miter, 2.0).offset(-0.35, mf.JoinType.Miter, 2.0)
    a = math.radians(axis)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    n = round(math.sqrt(len(codes.patches)))
    pieces = []  # (line position u, length of resin) per component
    for part in closed.decompose():
        pts = np.concatenate([np.asarray(ring) for ring in part.to_polygons()])
        pieces.append((float(np.mean(pts @ u)), float(np.ptp(pts @ v))))
    pieces.sort()
    runs: list[list[float]] = []  # [u, length on that line]
    for u0, length in pieces:
        if runs and u0 - runs[-1][0] < 0.3:  # the same line
            runs[-1][1] += length
        else:
            runs.append([u0, length])
    return [c - run for u0, run in runs if (c := _chord(u0, axis, n * L)) > 3.0]


@settings(max_examples=6, deadline=None)
@given(axis=st.sampled_from([0.0, 20.0, 30.0, 45.0, 60.0]), pitch=st.floats(4.0, 12.0))
@example(axis=20.0, pitch=9.375)  # four lines, two of them past corners: mean 2.59 mm
def test_phased_lines_run_on_across_the_patches(axis: float, pitch: float) -> None:
    short = _shortfalls(phase_lines(_grid(_lines(pitch), axis)), axis)
    # each line runs through the whole grid, short only by its ends' insets and where it passes
    # a patch corner (the corner patch's tip of it is too small to print): one line at 30 deg,
    # 4.03 mm pitch, passes close to three corners and loses 5.7 mm of 34; at a wide pitch
    # there are few lines, so one or two such lines weigh on the mean
    assert short and max(short) < 8.0 and float(np.mean(short)) < 4.0  # unphased: 17-19


def test_unphased_lines_stop_at_the_patch_edges() -> None:
    # what phase_lines mends: a line through each patch's centre does not meet the next one's
    assert max(_shortfalls(_grid(_lines(10.0), 30.0), 30.0)) > 5.0


@pytest.mark.parametrize("axis", [0.0, 30.0, 45.0])
def test_phased_lines_pass_the_printing_checks(axis: float) -> None:
    codes = phase_lines(_grid(_lines(6.0), axis))
    layout = layout_from_codes(codes)
    for check in check_feature_geometry(layout) + check_neighbour_fusion(codes, layout):
        assert check.ok, check.message


@pytest.mark.parametrize(
    ("pattern", "message"),
    [
        (Pattern("bars", "bottom", 0.5, count=3, params={"line_pitch_mm": 6.0}), "count"),
        (_lines(0.8), "leaves 0.05 mm"),
        (_lines(14.2), "wider than the 14.14 mm diagonal"),
        (
            Pattern("bars", "bottom", 0.5, count=1, length_mm=5.0, params={"line_pitch_mm": 6.0}),
            "whole patch",
        ),
        (Pattern("bars", "bottom", 0.5, count=1, params={"line_pitch_mm": "6"}), "number"),
    ],
)
def test_bad_lines_are_named(pattern: Pattern, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        validate_pattern(pattern, L)


def test_lines_survive_the_codes_file() -> None:
    codes = phase_lines(_grid(_lines(7.0), 30.0, n=2))
    again = parse_codes(codes_to_json(codes), "codes.json")
    assert [p.pattern for p in again.patches] == [p.pattern for p in codes.patches]
    with pytest.raises(ShrinkfoldError, match=r"patch \(0, 0\) pattern: lines"):
        doc = codes_to_json(codes)
        doc["patches"][0]["pattern"]["count"] = 2
        parse_codes(doc, "codes.json")


def test_the_choice_reads_the_bend_in_a_part() -> None:
    fam = Family(
        "one_axis",
        "lines",
        {"kind": "bars", "count": 1, "bar_width_mm": 0.5, "params": {"line_pitch_mm": 10.0}},
        "params.line_pitch_mm",
        (12.0, 6.0),
        (0.15, 0.18),  # the coupon's reading
        (0.15, 0.18),
        (9.6, 9.5),
        1,
        phi_part=(0.13, 0.17),  # the bend in a part
    )
    assert fam.covers(0.13) and not fam.covers(0.175)
    assert fam.value_for(0.15) == pytest.approx(9.0)
    again = parse_family(
        __import__("tomllib").loads(lookup_toml([fam]))["lookup"]["one_axis"][0], "one_axis", 0, "t"
    )
    assert again.phi_part == fam.phi_part and again.phi == fam.phi
    assert reads_as_part("one_axis", _lines(6.0))
    assert not reads_as_part("one_axis", Pattern("bars", "bottom", 1.0))  # Table 2's bars
    assert not reads_as_part("dual_axis", Pattern("cross", "bottom", 1.0))

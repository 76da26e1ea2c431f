"""Calibration: Table 2 as data, interpolation and inverse, the range rules, the scaling rule."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shrinkfold.calibration import (
    SHIPPED_DIR,
    assign_patterns,
    load_calibration,
    parse_calibration,
)
from shrinkfold.codes import Codes, Patch
from shrinkfold.errors import ShrinkfoldError

CAL = load_calibration()
TABLE2 = {  # the paper's Table 2 (bar width mm -> phi), typed in independently of the TOML
    "one_axis": [(0, 0.062), (0.5, 0.226), (1, 0.238), (1.5, 0.245), (2, 0.266), (2.5, 0.313)],
    "dual_axis": [(0, 0.044), (1, 0.109), (2, 0.115), (3, 0.134), (4, 0.170), (5, 0.192)],
}


@pytest.mark.parametrize("ptype", ["one_axis", "dual_axis"])
def test_shipped_calibration_is_table_2(ptype: str) -> None:
    curve = CAL.curve(ptype)
    assert list(zip(curve.widths_mm, curve.phis, strict=True)) == [
        (float(w), p) for w, p in TABLE2[ptype]
    ]
    for w, phi in TABLE2[ptype]:
        assert CAL.bar_width(ptype, phi) == pytest.approx(w)  # type: ignore[arg-type]


def test_interpolation_between_rows_is_linear() -> None:
    # halfway between rows iii (1.0 mm, 0.238) and iv (1.5 mm, 0.245)
    assert CAL.bar_width("one_axis", 0.2415) == pytest.approx(1.25)
    assert CAL.phi_for_width("dual_axis", 2.5) == pytest.approx((0.115 + 0.134) / 2)


@pytest.mark.parametrize("ptype", ["one_axis", "dual_axis"])
@given(a=st.floats(0, 1), b=st.floats(0, 1))
def test_bar_width_monotone_and_invertible(ptype: str, a: float, b: float) -> None:
    curve = CAL.curve(ptype)
    lo, hi = curve.phi_min, curve.phi_max
    pa, pb = lo + a * (hi - lo), lo + b * (hi - lo)
    wa, wb = curve.bar_width(pa), curve.bar_width(pb)
    if pa < pb:
        assert wa < wb
    assert curve.phi_for_width(wa) == pytest.approx(pa, abs=1e-12)


def test_shrink_ratio_from_uncoated_coupons() -> None:
    # arc lengths of the uncoated coupons over their cut lengths: one side and the diagonal
    assert 0.96 < CAL.shrink_ratio < 0.98


def _patch(ptype: str, phi: float) -> Patch:
    return Patch(0, 0, (5, 5), ptype, 0.0, phi, "up")  # type: ignore[arg-type]


def test_beyond_range_is_an_error_naming_patch_phi_range_and_fix() -> None:
    with pytest.raises(ShrinkfoldError) as err:
        CAL.pattern_for(_patch("one_axis", 0.35))
    msg = str(err.value)
    assert "patch (0, 0)" in msg and "0.350" in msg and "0.313" in msg and "--patch-size" in msg
    assert "use larger patches (up to 20 mm" in msg
    with pytest.raises(ShrinkfoldError, match="lower the phi: 20 mm is the largest patch") as big:
        CAL.for_patch_size(20.0).pattern_for(_patch("one_axis", 0.9))
    assert "larger patches" not in str(big.value)
    # the advice holds: a larger patch reaches the phi, a smaller one reaches less
    assert CAL.for_patch_size(20.0).curves["one_axis"].phi_max > 0.35
    assert CAL.for_patch_size(8.0).curves["one_axis"].phi_max < 0.313
    with pytest.raises(ShrinkfoldError, match="dual_axis calibration range"):
        CAL.pattern_for(_patch("dual_axis", 0.2))
    # just past the end, the phi is shown with the digits that tell it from the end
    top = CAL.curves["one_axis"].phi_max
    with pytest.raises(ShrinkfoldError, match=r"phi 0\.3130001 is beyond .* 0\.044-0\.3130000 "):
        CAL.pattern_for(_patch("one_axis", top + 1e-7))
    small = CAL.for_patch_size(6.0)  # its end, 0.222792, rounds up to 0.223 at 3 decimals
    end = small.curves["one_axis"].phi_max
    assert f"{end:.3f}" == "0.223" and end < 0.2229
    with pytest.raises(ShrinkfoldError, match=r"phi 0\.2229 is beyond .* 0\.044-0\.2228 "):
        small.pattern_for(_patch("one_axis", 0.22289))


def test_patterns_side_and_none_rules() -> None:
    bars = CAL.pattern_for(_patch("one_axis", 0.24))
    assert bars.kind == "bars" and bars.side == "bottom" and bars.count == 3
    assert bars.bar_width_mm == pytest.approx(1.143, abs=1e-3)
    down = CAL.pattern_for(Patch(0, 0, (5, 5), "dual_axis", 0.0, 0.15, "down"))
    assert down.kind == "cross" and down.side == "top"
    # between the flat threshold and the bare film's own reading: no pattern
    assert CAL.pattern_for(_patch("one_axis", 0.05)).kind == "none"
    assert CAL.pattern_for(_patch("dual_axis", 0.044)).kind == "none"
    # below the 0.5 mm minimum, without a pattern lookup: reported as is (the build's check
    # judges printability); with the shipped lookup, a printable family instead (issue 7)
    bare = replace(CAL, lookup=None)
    assert bare.pattern_for(_patch("one_axis", 0.15)).bar_width_mm == pytest.approx(0.268, abs=1e-3)
    family = CAL.pattern_for(_patch("one_axis", 0.15))
    assert family.bar_width_mm is not None and family.bar_width_mm >= 0.5


def test_assign_patterns_keeps_explicit_ones_and_pins_calibration() -> None:
    codes = Codes(10.0, (_patch("one_axis", 0.24),))
    out = assign_patterns(codes, CAL)
    assert out.calibration.sha256 == CAL.sha256
    assert out.patches[0].pattern is not None


def test_scaling_rule_is_identity_at_the_measured_size() -> None:
    same = CAL.for_patch_size(10.0)
    assert same.curve("one_axis").phis == CAL.curve("one_axis").phis


def radius(depth: float, chord: float, thickness: float = 0.4) -> float:
    """Bend radius of a coated coupon from its caliper reading (film + resin thickness)."""
    s = depth - thickness
    return (chord**2 / 4 + s**2) / (2 * s)


def test_scaling_rule_keeps_the_bend_radius() -> None:
    small = CAL.for_patch_size(6.0)
    for ptype in ("one_axis", "dual_axis"):
        big_c, small_c = CAL.curve(ptype), small.curve(ptype)
        for k in range(1, len(big_c.phis)):
            assert radius(small_c.depths_mm[k], small_c.chords_mm[k]) == pytest.approx(
                radius(big_c.depths_mm[k], big_c.chords_mm[k]), rel=1e-9
            )
            assert small_c.widths_mm[k] == pytest.approx(big_c.widths_mm[k] * 0.6)
            assert small_c.phis[k] < big_c.phis[k]  # a smaller patch curves less


@pytest.mark.parametrize("size", [4.0, 25.0, 0.0, -1.0])
def test_patch_sizes_outside_the_covered_range_are_refused(size: float) -> None:
    with pytest.raises(ShrinkfoldError, match="patch size"):
        CAL.for_patch_size(size)


def _toml(tmp_path: Path, edit: str, new: str) -> Path:
    text = (SHIPPED_DIR / "default.toml").read_text()
    assert edit in text
    path = tmp_path / "mine.toml"
    path.write_text(text.replace(edit, new, 1))
    return path


def test_non_monotone_calibration_is_refused(tmp_path: Path) -> None:
    path = _toml(
        tmp_path,
        "bar_width_mm = 1.5\ndepth_mm = 2.13\nwidth_mm = 8.69\ncurvature = 0.245",
        "bar_width_mm = 1.5\ndepth_mm = 2.04\nwidth_mm = 8.69\ncurvature = 0.235",
    )
    with pytest.raises(
        ShrinkfoldError, match=r"one_axis row 4 \('iv'\): curvature 0.235 is not above"
    ):
        load_calibration(path)


def test_calibration_missing_a_column_is_refused(tmp_path: Path) -> None:
    path = _toml(tmp_path, "depth_mm = 1.99\n", "")
    with pytest.raises(ShrinkfoldError, match="one_axis row 2: column 'depth_mm' is missing"):
        load_calibration(path)


def test_curvature_must_be_depth_over_width() -> None:
    text = (
        (SHIPPED_DIR / "default.toml").read_text().replace("curvature = 0.238", "curvature = 0.25")
    )
    with pytest.raises(ShrinkfoldError, match="is not depth/width"):
        parse_calibration(text, "x.toml")


def test_unknown_calibration_name() -> None:
    with pytest.raises(ShrinkfoldError, match="shipped: default"):
        load_calibration("nonesuch")


def test_printable_range_at_the_05_mm_rule() -> None:
    lo, hi = CAL.printable_phi("one_axis", 0.5)  # type: ignore[misc]
    assert (lo, hi) == (pytest.approx(0.226), pytest.approx(0.313))
    lo, _ = CAL.printable_phi("dual_axis", 0.5)  # type: ignore[misc]
    assert lo == pytest.approx(0.044 + 0.5 * (0.109 - 0.044))
    assert math.isfinite(lo)

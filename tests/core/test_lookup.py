"""The pattern lookup: parsing, the choice rule, the patch-size rule, printability (issue 7)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shrinkfold.calibration import load_calibration, parse_calibration
from shrinkfold.codes import Codes, Patch
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import layout_from_codes
from shrinkfold.lookup import Family, lookup_toml, min_feature_mm, parse_lookup
from shrinkfold.rules import MIN_FEATURE_MM

CAL = load_calibration()


def _patch(ptype: str, phi: float) -> Patch:
    return Patch(0, 0, (5.0, 5.0), ptype, 0.0, phi, "up")  # type: ignore[arg-type]


def test_shipped_calibration_has_a_lookup_for_both_types() -> None:
    assert CAL.lookup is not None
    for ptype in ("one_axis", "dual_axis"):
        families = CAL.lookup.families[ptype]
        assert families, ptype
        for fam in families:
            assert all(b > a for a, b in zip(fam.phi, fam.phi[1:], strict=False))


@pytest.mark.parametrize(
    ("ptype", "phi", "w", "count"),
    [("one_axis", 0.24, 1.143, 3), ("one_axis", 0.313, 2.5, 3), ("dual_axis", 0.134, 3.0, None)],
)
def test_table_2_range_keeps_the_measured_pattern(
    ptype: str, phi: float, w: float, count: int | None
) -> None:
    """Where Table 2 covers phi with printable widths, the measured pattern wins."""
    pattern = CAL.pattern_for(_patch(ptype, phi))
    assert pattern.kind == ("bars" if ptype == "one_axis" else "cross")
    assert pattern.bar_width_mm == pytest.approx(w, abs=2e-3)
    assert pattern.length_mm is None and pattern.arm_length_mm is None
    if count is not None:
        assert pattern.count == count


@pytest.mark.parametrize(("ptype", "phi"), [("one_axis", 0.145), ("dual_axis", 0.062)])
def test_the_hole_below_table_2_gets_a_printable_family(ptype: str, phi: float) -> None:
    """The gentle cylinder's and bowl's phi: Table 2 would need < 0.5 mm features."""
    assert CAL.curve(ptype).bar_width(phi) < MIN_FEATURE_MM  # the hole is real
    pattern = CAL.pattern_for(_patch(ptype, phi))
    assert pattern.kind != "none"
    assert (pattern.bar_width_mm or 0) >= MIN_FEATURE_MM
    family = (
        pattern.length_mm is not None
        or pattern.arm_length_mm is not None
        or pattern.count < 3
        or bool(set(pattern.params) - {"offset_mm"})  # dashed bars, lines
    )
    assert family, f"the paper's pattern, not a family's: {pattern}"


@given(st.floats(0.0625, 0.313))
def test_every_one_axis_phi_gets_a_pattern_whose_predicted_phi_is_close(phi: float) -> None:
    assert CAL.lookup is not None
    side = "bottom"
    pattern, fam = CAL.lookup.choose(
        "one_axis", phi, side, CAL.measured_family("one_axis"), CAL.curve("one_axis").phi_min
    )
    reachable = min(
        [abs(phi - CAL.curve("one_axis").phi_min)]
        + [abs(phi - e) for f in CAL.lookup.families["one_axis"] for e in f.phi_range]
    )
    if fam is None:
        assert pattern.kind == "none"
        return
    part = fam.choice_phi  # what the choice matched: the bend in a part where known
    predicted = part[0] if phi < part[0] else min(phi, part[-1])
    assert abs(predicted - phi) <= max(reachable, 1e-6) + 1e-9
    layout = layout_from_codes(
        Codes(10.0, (Patch(0, 0, (5, 5), "one_axis", 0.0, phi, "up", pattern=pattern),))
    )
    for region in layout.resin["bottom"]:
        assert region.polygons  # printable geometry exists


def test_the_gentle_cylinder_gets_a_bar_through_the_patch() -> None:
    """phi 0.145 (R 12 mm at 10 mm patches): a bar through the patch, which spreads the bend as
    the target's arc; one short bar's coupon reads that phi too, but tiled it folds the part to
    R 20 mm. Below one 0.5 mm bar's reach in a part, lines."""
    pattern = CAL.pattern_for(_patch("one_axis", 0.145))
    assert pattern.kind == "bars" and pattern.length_mm is None and pattern.count == 1
    gentler = CAL.pattern_for(_patch("one_axis", 0.13))
    assert gentler.line_pitch_mm is not None and 10.0 < gentler.line_pitch_mm < 14.0
    lines = next(f for f in CAL.lookup.families["one_axis"] if f.label == "lines")  # type: ignore[union-attr]
    short = next(f for f in CAL.lookup.families["one_axis"] if f.label == "1 short bar")  # type: ignore[union-attr]
    # in a part the short bar bends less than its coupon reads; the lines about as much
    assert short.phi_part is not None and lines.phi_part is not None
    assert max(c - p for c, p in zip(short.phi, short.phi_part, strict=True)) > 0.02
    assert max(abs(c - p) for c, p in zip(lines.phi, lines.phi_part, strict=True)) < 0.04


def test_ties_prefer_fewer_features() -> None:
    """Two families covering the same phi: the one with fewer components is chosen."""
    base = dict(vary="bar_width_mm", phi_sim=(0.1, 0.2), chord_mm=(9.0, 9.0))
    many = Family(
        "one_axis",
        "many",
        {"kind": "bars", "count": 3},
        values=(0.5, 1.0),
        phi=(0.1, 0.2),
        components=3,
        **base,
    )  # type: ignore[arg-type]
    few = Family(
        "one_axis",
        "few",
        {"kind": "bars", "count": 1},
        values=(0.5, 1.0),
        phi=(0.1, 0.2),
        components=1,
        **base,
    )  # type: ignore[arg-type]
    lookup = parse_lookup(
        __import__("tomllib").loads(lookup_toml([many, few]))["lookup"], 10.0, "test"
    )
    assert lookup is not None
    pattern, fam = lookup.choose("one_axis", 0.15, "bottom", None, 0.062)
    assert fam is not None and fam.label == "few" and pattern.count == 1
    assert pattern.bar_width_mm == pytest.approx(0.75)


def test_smaller_patches_drop_members_that_would_not_print() -> None:
    scaled = CAL.for_patch_size(8.0)
    assert scaled.lookup is not None
    for fams in scaled.lookup.families.values():
        for fam in fams:
            for v in fam.values:
                probe = fam.pattern_json(v, "bottom")
                assert min_feature_mm(probe, 8.0) >= MIN_FEATURE_MM - 1e-9


def test_lookup_round_trips_through_toml() -> None:
    assert CAL.lookup is not None
    fams = [f for ptype in ("one_axis", "dual_axis") for f in CAL.lookup.families[ptype]]
    text = CAL.text.split("[[lookup.")[0] + lookup_toml(fams)
    again = parse_calibration(text, "again.toml")
    assert again.lookup == CAL.lookup


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ('pattern = {kind = "cross"}\nvary = "bar_width_mm"', "kind 'cross'"),
        ('pattern = {kind = "bars"}\nvary = "depth_mm"', "'vary'"),
        ('pattern = {kind = "bars"}\nvary = "bar_width_mm"\nphi = [0.2, 0.1]', "increasing"),
        ('pattern = {kind = "bars"}\nvary = "bar_width_mm"\nphi = [0.1]', "list of 2"),
    ],
)
def test_malformed_lookup_is_a_clear_error(table: str, message: str) -> None:
    head = CAL.text.split("[[lookup.")[0]
    body = "[[lookup.one_axis]]\n" + table + "\n"
    if "values" not in body:
        body += "values = [0.5, 1.0]\n"
    if "phi =" not in body:
        body += "phi = [0.1, 0.2]\n"
    body += "chord_mm = [9.0, 9.0]\n"
    with pytest.raises(ShrinkfoldError, match=message) as err:
        parse_calibration(head + body, "mine.toml")
    assert "mine.toml: [[lookup.one_axis]] 1" in str(err.value)
    assert "\n" not in str(err.value)


def test_a_misspelt_template_field_is_warned_once_naming_the_file() -> None:
    import warnings

    from shrinkfold.errors import ShrinkfoldWarning

    with warnings.catch_warnings():  # the shipped lookup's templates are all known fields
        warnings.simplefilter("error", ShrinkfoldWarning)
        parse_calibration(CAL.text, "shipped.toml")
    head = CAL.text.split("[[lookup.")[0]
    body = (
        '[[lookup.one_axis]]\npattern = {kind = "bars", count = 1, lenght_mm = 5.0}\n'
        'vary = "bar_width_mm"\nvalues = [0.5, 1.0]\nphi = [0.1, 0.2]\nchord_mm = [9.0, 9.0]\n'
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ShrinkfoldWarning)
        mine = parse_calibration(head + body, "mine.toml")
        assert mine.lookup is not None
        family = mine.lookup.families["one_axis"][0]
        for width in (0.5, 0.7, 1.0):
            family.pattern(width, "bottom")  # choosing patterns repeats nothing
    messages = [str(w.message) for w in caught if issubclass(w.category, ShrinkfoldWarning)]
    assert messages == [
        "mine.toml: [[lookup.one_axis]] 1: unknown pattern fields ignored: lenght_mm (misspelt?)"
    ]

"""Two-sided clamps (metric control): the codes field, the layout's squares, the [clamp] table."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shrinkfold.calibration import load_calibration
from shrinkfold.clamp import ClampCurve, parse_clamp
from shrinkfold.codes import (
    Codes,
    Patch,
    Pattern,
    Piece,
    codes_to_json,
    parse_codes,
    validate_pattern,
    with_clamp,
)
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import layout_from_codes

L = 10.0


def _one(
    pattern: Pattern, ptype: str = "one_axis", outline: tuple[Piece, ...] | None = None
) -> Codes:
    orientation = "flat" if ptype == "flat" else "up"
    phi = 0.0 if ptype == "flat" else 0.24
    patch = Patch(0, 0, (5.0, 5.0), ptype, 0.0, phi, orientation, pattern=pattern)  # type: ignore[arg-type]
    return Codes(L, (patch,), outline=outline)


def test_a_clamp_goes_on_both_sides_and_joins_the_pattern_on_its_side() -> None:
    bars = with_clamp(Pattern("bars", "bottom", 1.0, count=3), 4.0)
    layout = layout_from_codes(_one(bars))
    # three 1 x 10 mm bars at u = -10/3, 0, 10/3; the 4 mm square overlaps the middle one 1 x 4
    assert layout.resin_area("bottom") == pytest.approx(30.0 + 16.0 - 4.0, abs=1e-6)
    assert layout.resin_area("top") == pytest.approx(16.0, abs=1e-6)


def test_a_clamp_alone_on_a_flat_patch() -> None:
    layout = layout_from_codes(_one(with_clamp(Pattern(), 6.0), "flat"))
    assert layout.resin_area("top") == pytest.approx(36.0, abs=1e-6)
    assert layout.resin_area("bottom") == pytest.approx(36.0, abs=1e-6)


def test_a_clamp_is_clipped_to_the_film() -> None:
    # the film keeps x <= 6 of the patch: the 8 mm square (1..9) keeps 1..6 in x
    half = Piece(((0.0, 0.0), (6.0, 0.0), (6.0, 10.0), (0.0, 10.0)))
    layout = layout_from_codes(_one(with_clamp(Pattern(), 8.0), "flat", (half,)))
    assert layout.resin_area("top") == pytest.approx(5.0 * 8.0, abs=1e-6)


def test_clamp_survives_the_codes_file() -> None:
    codes = _one(with_clamp(Pattern("bars", "bottom", 1.0), 3.25))
    back = parse_codes(codes_to_json(codes), "t")
    assert back.patches[0].pattern is not None
    assert back.patches[0].pattern.clamp_mm == 3.25
    assert with_clamp(back.patches[0].pattern, None).params == {}


@pytest.mark.parametrize(
    ("edge", "message"),
    [(0.3, "below the 0.5 mm"), (9.5, "wider than L - 1"), ("big", "finite number")],
)
def test_bad_clamps_are_named(edge: object, message: str) -> None:
    doc = codes_to_json(_one(Pattern("bars", "bottom", 1.0)))
    doc["patches"][0]["pattern"]["params"] = {"clamp_mm": edge}
    with pytest.raises(ShrinkfoldError, match=rf"patch \(0, 0\).*params\.clamp_mm.*{message}"):
        parse_codes(doc, "bad.json")


def test_validate_pattern_without_patch_size_skips_the_width_rule() -> None:
    validate_pattern(with_clamp(Pattern(), 20.0), None)
    with pytest.raises(ValueError, match="wider"):
        validate_pattern(with_clamp(Pattern(), 20.0), L)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"edge_mm": [0, 1, 2], "shrink": [0.95, 0.96]}, "one per edge"),
        ({"edge_mm": [1, 2], "shrink": [0.95, 0.96]}, "start at 0"),
        ({"edge_mm": [0, 1], "shrink": [0.96, 0.95]}, "rise"),
        ({"edge_mm": [0, 1], "shrink": [0.95, 1.2]}, r"\(0, 1.05\]"),
        ({"edge_mm": "0 1", "shrink": [0.95, 0.96]}, "array"),
        ([1, 2], "table"),
    ],
)
def test_bad_clamp_tables_are_named(table: object, message: str) -> None:
    with pytest.raises(ShrinkfoldError, match=rf"cal.toml: \[clamp\].*{message}"):
        parse_clamp(table, L, "cal.toml")


CURVE = ClampCurve(L, (0.0, 1.0, 3.0, 6.0, 9.0), (0.948, 0.9487, 0.9525, 0.965, 0.983))


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0))
def test_edge_for_inverts_shrink_for(t: float) -> None:
    ratio = CURVE.shrink_for(0.5) + t * (CURVE.most - CURVE.shrink_for(0.5))
    assert CURVE.shrink_for(CURVE.edge_for(ratio)) == pytest.approx(ratio, abs=1e-9)


def test_edge_for_rounds_below_the_smallest_clamp_and_caps_at_the_largest() -> None:
    tiny = CURVE.shrink_for(0.5)
    assert CURVE.edge_for(CURVE.bare + 0.4 * (tiny - CURVE.bare)) == 0.0
    assert CURVE.edge_for(CURVE.bare + 0.6 * (tiny - CURVE.bare)) == 0.5
    assert CURVE.edge_for(1.0) == 9.0
    assert CURVE.for_patch_size(20.0).edges_mm[-1] == 18.0
    # on 6 mm patches the 9 mm clamp scales to 5.4 mm, more than L - 1 = 5 mm: cut there
    small = CURVE.for_patch_size(6.0)
    assert small.edges_mm[-1] == pytest.approx(5.0)
    assert small.most == pytest.approx(CURVE.shrink_for(5.0 / 0.6), abs=1e-12)


def test_the_shipped_calibration_has_a_rising_clamp_table() -> None:
    curve = load_calibration().clamp
    assert curve is not None
    assert curve.edges_mm[0] == 0 and curve.edges_mm[-1] == L - 1
    # the bare coupon shrinks by the fitted R; a 9 mm clamp keeps most of its length
    assert curve.bare == pytest.approx(load_calibration().sim["shrink_ratio"], abs=2e-3)
    assert curve.most > curve.bare + 0.02


def test_attach_clamps_moves_an_edge_off_a_narrow_neck() -> None:
    from shrinkfold.checks import check_feature_geometry
    from shrinkfold.layout import attach_clamps

    # 1 mm islands at -3, 0, 3 mm: a 5.2 mm clamp overlaps the corner islands by 0.1 x 0.1 mm,
    # a neck no mask can print; the nearest edge that clears it is 6 mm (0.5 mm contacts)
    dots = Pattern("dots", "bottom", 1.0, params={"pitch_mm": 3.0, "count": 3})
    codes = Codes(L, (Patch(0, 0, (5.0, 5.0), "dual_axis", 0.0, 0.1, "up", pattern=dots),))
    naive = codes.with_patches([replace(codes.patches[0], pattern=with_clamp(dots, 5.2))])
    assert not all(c.ok for c in check_feature_geometry(layout_from_codes(naive)))
    fitted = attach_clamps(codes, {(0, 0): 5.2})
    pattern = fitted.patches[0].pattern
    assert pattern is not None and pattern.clamp_mm == pytest.approx(6.0, abs=0.101)
    assert all(c.ok for c in check_feature_geometry(layout_from_codes(fitted)))


def test_no_clamps_strips_them_from_a_codes_file(cli, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    source = tmp_path / "clamped.json"
    clamped = _one(with_clamp(Pattern("bars", "bottom", 1.0), 4.0))
    source.write_text(json.dumps(codes_to_json(clamped)))
    for flag, expected in (([], 4.0), (["--no-clamps"], None)):
        out = tmp_path / f"out{len(flag)}"
        run = cli("build", source, "-o", out, "--skip", "sim,masks,report", *flag)
        assert run.returncode == 0, run.stderr
        written = json.loads((out / "codes.json").read_text())["patches"][0]["pattern"]
        assert written.get("params", {}).get("clamp_mm") == expected

"""codes.json: the model, the validating reader, the writer, the shipped JSON Schema."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import jsonschema
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shrinkfold.codes import (
    Codes,
    Patch,
    Pattern,
    codes_to_json,
    dots_per_row,
    dumps_codes,
    parse_codes,
    parse_pattern,
    read_codes,
)
from shrinkfold.errors import ShrinkfoldError, ShrinkfoldWarning
from shrinkfold.paths import PACKAGE_DIR
from tests.conftest import codes_doc, write_json
from tests.core.families import bar_patterns, dual_patterns

SCHEMA = json.loads((PACKAGE_DIR / "schema" / "codes.schema.json").read_text())


def test_valid_document_reads_and_validates_against_schema() -> None:
    doc = codes_doc()
    jsonschema.validate(doc, SCHEMA)
    codes = parse_codes(doc, "x.json")
    assert [p.key for p in codes.patches] == [(0, 0), (0, 1)]
    assert codes.origin() == (0.0, 0.0)


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d.update(version=2), "codes version 2 is not supported"),
        (lambda d: d.update(units="cm"), 'units "cm"'),
        (lambda d: d.update(patch_size_mm=0), "'patch_size_mm' must be > 0"),
        (lambda d: d.update(patch_size_mm=-3), "'patch_size_mm' must be > 0"),
        (lambda d: d["patches"][0].update(type="triple_axis"), "patch (0, 0): field 'type'"),
        (lambda d: d["patches"][0].update(axis_deg=180.0), "'axis_deg' 180 is outside [0, 180)"),
        (lambda d: d["patches"][0].update(axis_deg=-1.0), "outside [0, 180)"),
        (lambda d: d["patches"][1].update(axis_deg=95.0), "patch (0, 1): field 'axis_deg' 95"),
        (lambda d: d["patches"][0].update(phi=float("nan")), "'phi' is nan"),
        (lambda d: d["patches"][0].update(phi=-0.1), "'phi' must be >= 0"),
        (lambda d: d["patches"][0].update(phi=0.03), "below the flat threshold 0.044"),
        (lambda d: d["patches"][1].update(row=0, col=0, center_mm=[5.0, 5.0]), "duplicate"),
        (lambda d: d["patches"][0].update(center_mm=[6.0, 5.0]), "is not the grid centre"),
        (lambda d: d["patches"][0].update(orientation="sideways"), "field 'orientation'"),
        (
            lambda d: d["patches"][0].update(
                pattern={"kind": "bars", "side": "top", "bar_width_mm": 1.0}
            ),
            "pattern side 'top' disagrees with orientation 'up'",
        ),
        (
            lambda d: d["patches"][0].update(
                pattern={"kind": "cross", "side": "bottom", "bar_width_mm": 1.0}
            ),
            "pattern kind 'cross' does not fit a one_axis patch",
        ),
        (
            lambda d: d["patches"][1].update(
                pattern={"kind": "cross", "side": "top", "bar_width_mm": 1.0, "count": 3}
            ),
            "a cross has no field 'count'",
        ),
        (
            lambda d: d["patches"][0].update(
                pattern={"kind": "bars", "side": "bottom", "bar_width_mm": 1.0, "arm_length_mm": 5}
            ),
            "patch (0, 0) pattern: field 'arm_length_mm' belongs to 'cross' patterns, not to a "
            "'bars' pattern",
        ),
        (
            lambda d: d["patches"][1].update(
                pattern={"kind": "cross", "side": "top", "bar_width_mm": 1.0, "length_mm": 5}
            ),
            "field 'length_mm' belongs to 'bars' patterns, not to a 'cross' pattern",
        ),
        (lambda d: d["patches"][0].pop("phi"), "field 'phi' is missing"),
        (lambda d: d["patches"][0].update(row=True), "'row' must be an integer"),
        (lambda d: d.update(patches={}), "'patches' must be a list"),
        (
            lambda d: d["patches"].__setitem__(
                0, {"row": 0, "col": 0, "center_mm": [5, 5], "type": "flat", "phi": 0.1}
            ),
            "a flat patch carries phi 0.0",
        ),
    ],
)
def test_reader_names_file_patch_and_field(mutate, expected: str) -> None:  # type: ignore[no-untyped-def]
    doc = codes_doc()
    mutate(doc)
    with pytest.raises(ShrinkfoldError) as err:
        parse_codes(doc, "demo.json")
    message = str(err.value)
    assert message.startswith("demo.json: ")
    assert expected in message
    assert "\n" not in message


def test_malformed_json_names_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text('{"version": 1,\n "patches": [}\n')
    with pytest.raises(ShrinkfoldError, match=r"bad\.json: line 2 column 14: malformed JSON"):
        read_codes(path)


def test_outline_sets_origin_and_grid(tmp_path: Path) -> None:
    doc = codes_doc(
        outline=[{"outer": [[2, 3], [22, 3], [22, 13], [2, 13]], "holes": []}],
        patches=[
            {"row": 0, "col": 1, "center_mm": [17, 8], "type": "flat"},
        ],
    )
    codes = read_codes(write_json(tmp_path / "c.json", doc))
    assert codes.origin() == (2.0, 3.0)
    assert codes.patches[0].orientation == "flat"


def test_without_outline_grid_starts_at_zero() -> None:
    doc = codes_doc(patches=[{"row": 1, "col": 1, "center_mm": [15, 15], "type": "flat"}])
    with pytest.raises(ShrinkfoldError, match="lowest row and col must be 0"):
        parse_codes(doc, "x.json")


# -- round trip ---------------------------------------------------------------------------------

_types = st.sampled_from(["flat", "one_axis", "dual_axis"])


@st.composite
def random_codes(draw: st.DrawFn) -> Codes:
    L = round(draw(st.floats(5.0, 20.0)), 6)
    keys = draw(st.sets(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=1, max_size=12))
    keys = {(r, c) for r, c in keys} | {(0, 0)}
    patches = []
    for r, c in sorted(keys):
        ptype = draw(_types)
        center = ((c + 0.5) * L, (r + 0.5) * L)
        if ptype == "flat":
            patches.append(Patch(r, c, center, "flat"))
            continue
        orientation = draw(st.sampled_from(["up", "down"]))
        side = "bottom" if orientation == "up" else "top"
        upper = 180.0 if ptype == "one_axis" else 90.0
        axis = draw(st.floats(0.0, upper, exclude_max=True))
        phi = draw(st.floats(0.044, 0.3))
        family = bar_patterns if ptype == "one_axis" else dual_patterns
        pattern = draw(st.one_of(st.none(), st.just(Pattern()), family(side, L)))
        patches.append(
            Patch(r, c, center, ptype, axis, round(phi, 6), orientation, pattern=pattern)  # type: ignore[arg-type]
        )
    return Codes(patch_size_mm=round(L, 6), patches=tuple(patches))


@given(random_codes())
def test_codes_round_trip(codes: Codes) -> None:
    text = dumps_codes(codes)
    doc = json.loads(text)
    jsonschema.validate(doc, SCHEMA)
    with warnings.catch_warnings():  # every field shrinkfold writes is one it knows
        warnings.simplefilter("error", ShrinkfoldWarning)
        again = parse_codes(doc, "rt.json")
    assert codes_to_json(again) == doc
    for a, b in zip(sorted(codes.patches, key=lambda p: p.key), again.patches, strict=True):
        assert a.key == b.key and a.type == b.type and a.orientation == b.orientation
        assert math.isclose(a.phi, b.phi, abs_tol=1e-6)
        assert (a.pattern is None) == (b.pattern is None)
        if a.pattern is not None and b.pattern is not None:
            assert (a.pattern.kind, a.pattern.side, a.pattern.count) == (
                b.pattern.kind,
                b.pattern.side,
                b.pattern.count,
            )
            assert set(a.pattern.params) == set(b.pattern.params)
            for key, value in a.pattern.params.items():
                assert math.isclose(value, b.pattern.params[key], abs_tol=1e-6)


def test_unknown_fields_are_read_past_with_one_warning_naming_each() -> None:
    """The schema lets readers ignore fields they do not know, but a misspelt optional field
    (``axis_degs``) would silently fall back to its default: each one is named."""
    doc = codes_doc()
    doc["patches"][0]["axis_degs"] = doc["patches"][0].pop("axis_deg")
    doc["film"] = {"thicknes_mm": 0.3}
    doc["patches"][1]["pattern"] = {"kind": "cross", "side": "top", "bar_width_mm": 0.9, "w": 1}
    doc["comment"] = "mine"
    with pytest.warns(ShrinkfoldWarning) as caught:
        codes = parse_codes(doc, "typo.json")
    assert len(caught) == 1
    message = str(caught[0].message)
    assert message.startswith("typo.json: unknown fields ignored: 'comment', film 'thicknes_mm'")
    assert "patch (0, 0) 'axis_degs'" in message and "patch (0, 1) pattern 'w'" in message
    assert codes.patches[0].axis_deg == 0.0  # read past, as the schema says


def test_schema_rejects_what_the_reader_rejects() -> None:
    doc = codes_doc()
    doc["patches"][0]["type"] = "triple_axis"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, SCHEMA)


# -- pattern families (docs/patterns.md) ---------------------------------------------------------


def _with_pattern(index: int, pattern: dict[str, object], **patch: object) -> dict[str, object]:
    """``codes_doc()`` with patch ``index`` (0: one_axis up, 1: dual_axis down) given a pattern."""
    doc = codes_doc()
    doc["patches"][index].update(pattern=pattern, **patch)
    return doc


def test_an_old_file_without_family_fields_reads_as_before() -> None:
    """Bars with count and length, a cross with arm length, no params: the same model as
    before the families, and written back field for field."""
    bars = {"kind": "bars", "side": "bottom", "bar_width_mm": 1.1, "count": 2, "length_mm": 6.0}
    cross = {"kind": "cross", "side": "top", "bar_width_mm": 0.9, "arm_length_mm": 8.0}
    doc = codes_doc()
    doc["patches"][0]["pattern"] = bars
    doc["patches"][1]["pattern"] = cross
    jsonschema.validate(doc, SCHEMA)
    codes = parse_codes(doc, "old.json")
    assert codes.patches[0].pattern == Pattern("bars", "bottom", 1.1, count=2, length_mm=6.0)
    assert codes.patches[1].pattern == Pattern("cross", "top", 0.9, arm_length_mm=8.0)
    for p in codes.patches:
        assert p.pattern is not None and p.pattern.params == {} and p.pattern.dashes is None
    written = codes_to_json(codes)["patches"]
    assert [w["pattern"] for w in written] == [bars, cross]
    default = parse_codes(
        _with_pattern(0, {"kind": "bars", "side": "bottom", "bar_width_mm": 1.0}), "d.json"
    )
    assert default.patches[0].pattern == Pattern("bars", "bottom", 1.0, count=3)


def test_family_fields_read_and_write() -> None:
    dashed = {
        "kind": "bars",
        "side": "bottom",
        "bar_width_mm": 0.6,
        "count": 1,
        "length_mm": 7.0,
        "params": {"dash_mm": 1.2, "gap_mm": 0.5},
    }
    dots = {"kind": "dots", "side": "top", "bar_width_mm": 0.7, "params": {"pitch_mm": 1.5}}
    doc = _with_pattern(0, dashed)
    doc["patches"][1]["pattern"] = dots
    jsonschema.validate(doc, SCHEMA)
    codes = parse_codes(doc, "f.json")
    a, b = (p.pattern for p in codes.patches)
    assert a is not None and a.dashes == (1.2, 0.5) and a.count == 1 and a.length_mm == 7.0
    assert b is not None and b.kind == "dots" and b.pitch_mm == 1.5
    assert dots_per_row(b, 10.0) == 5  # (5 - 1) * 1.5 + 0.7 = 6.7; 7 would need 9.7 > 9
    assert [p["pattern"] for p in codes_to_json(codes)["patches"]] == [dashed, dots]


def test_dots_per_row_is_the_largest_odd_count_that_fits() -> None:
    def n(edge: float, pitch: float, L: float = 10.0) -> int:
        return dots_per_row(Pattern("dots", "top", edge, params={"pitch_mm": pitch}), L)

    assert n(1.0, 2.0) == 5  # 4 * 2 + 1 = 9 = L - 1: fits exactly
    assert n(1.0, 2.001) == 3
    assert n(0.5, 1.0) == 9  # 8.5 fits, 9.5 does not
    assert n(8.0, 9.0) == 1 and n(9.5, 10.0) == 0


def _dots(edge: float = 0.8, side: str = "top", **params: object) -> dict[str, object]:
    return {"kind": "dots", "side": side, "bar_width_mm": edge, "params": params}


def _bars(
    side: str = "bottom", params: dict[str, object] | None = None, **kw: object
) -> dict[str, object]:
    out: dict[str, object] = {"kind": "bars", "side": side, "bar_width_mm": 0.8, **kw}
    if params is not None:
        out["params"] = params
    return out


# (patch index, pattern, message, does the JSON Schema refuse it too?)
BAD_FAMILIES = [
    (1, _dots(pitch_mm=-1.0), "(0, 1) pattern: field 'params.pitch_mm' must be > 0, got -1", True),
    (1, _dots(pitch_mm=1.2), "'params.pitch_mm' 1.2 mm leaves 0.4 mm between 0.8 mm", False),
    (1, {**_dots(), "params": {}}, "field 'params.pitch_mm' is missing", True),
    (1, _dots(pitch_mm="2"), "'params.pitch_mm' must be a finite number", True),
    (1, _dots(pitch_mm=2, count=4), "'params.count' must be an odd integer >= 1", False),
    (1, _dots(pitch_mm=2, count=7), "7 islands per row span 12.8 mm, more than L - 1", False),
    (1, _dots(9.5, pitch_mm=10), "a 9.5 mm island does not fit a 10 mm patch", False),
    (1, {**_dots(pitch_mm=2), "count": 3}, "dots have no field 'count'", True),
    (
        0,
        _dots(side="bottom", pitch_mm=2),
        "patch (0, 0): pattern kind 'dots' does not fit a one_axis patch (allowed: none, bars)",
        False,
    ),
    (1, _bars("top"), "pattern kind 'bars' does not fit a dual_axis patch", False),
    (0, _bars(count=4), "patch (0, 0) pattern: field 'count' must be 1, 2 or 3 bars, got 4", True),
    (0, _bars(count=0), "field 'count' must be >= 1, got 0", True),
    (0, _bars(params={"dash_mm": 0.3, "gap_mm": 1}), "'params.dash_mm' 0.3 mm is below", True),
    (0, _bars(params={"dash_mm": 1, "gap_mm": 0.2}), "'params.gap_mm' 0.2 mm is below", True),
    (0, _bars(params={"dash_mm": 1}), "dashed bars need both 'params.dash_mm' and", True),
    (
        0,
        _bars(length_mm=4.0, params={"dash_mm": 5, "gap_mm": 1}),
        "'params.dash_mm' 5 mm: no dash fits the bar's 4 mm",
        False,
    ),
    (0, _bars(params={"pitch_mm": 2}), "'params.pitch_mm' belongs to 'dots' patterns", True),
    (
        1,
        {"kind": "cross", "side": "top", "bar_width_mm": 1, "params": {"dash_mm": 1, "gap_mm": 1}},
        "'params.dash_mm' belongs to 'bars' patterns, not to a 'cross' pattern",
        True,
    ),
]  # fmt: skip


@pytest.mark.parametrize(("index", "pattern", "expected", "schema"), BAD_FAMILIES)
def test_bad_family_values_are_one_line_naming_the_patch(
    index: int, pattern: dict[str, object], expected: str, schema: bool
) -> None:
    doc = _with_pattern(index, pattern)
    with pytest.raises(ShrinkfoldError) as err:
        parse_codes(doc, "fam.json")
    message = str(err.value)
    assert message.startswith(f"fam.json: patch (0, {index})")
    assert expected in message, message
    assert "\n" not in message
    if schema:  # what the schema can state without L or the width, it states too
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(doc, SCHEMA)


def test_parse_pattern_applies_the_family_rules() -> None:
    dots = {"kind": "dots", "side": "top", "bar_width_mm": 0.8, "params": {"pitch_mm": 2}}
    assert parse_pattern(dots, "lookup").pitch_mm == 2.0
    wide = {**dots, "params": {"pitch_mm": 2, "count": 7}}
    assert parse_pattern(wide, "lookup").kind == "dots"  # without L the fit is not judged
    with pytest.raises(ShrinkfoldError, match=r"^lookup: pattern: field 'params.count' 7: "):
        parse_pattern(wide, "lookup", patch_size_mm=10.0)
    with pytest.raises(ShrinkfoldError, match=r"^lookup: pattern: field 'params.gap_mm' 0.3 mm"):
        parse_pattern(_bars(params={"dash_mm": 1, "gap_mm": 0.3}), "lookup")

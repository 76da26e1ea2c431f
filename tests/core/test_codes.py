"""codes.json: the model, the validating reader, the writer, the shipped JSON Schema."""

from __future__ import annotations

import json
import math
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
    dumps_codes,
    parse_codes,
    read_codes,
)
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.paths import PACKAGE_DIR
from tests.conftest import codes_doc, write_json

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
    L = draw(st.floats(5.0, 20.0))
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
        kind = "bars" if ptype == "one_axis" else "cross"
        pattern = draw(
            st.one_of(
                st.none(),
                st.just(Pattern()),
                st.builds(
                    Pattern,
                    st.just(kind),
                    st.just(side),
                    st.floats(0.1, 3.0),
                    st.integers(1, 4) if kind == "bars" else st.just(3),
                ),
            )
        )
        patches.append(
            Patch(r, c, center, ptype, axis, round(phi, 6), orientation, pattern=pattern)  # type: ignore[arg-type]
        )
    return Codes(patch_size_mm=round(L, 6), patches=tuple(patches))


@given(random_codes())
def test_codes_round_trip(codes: Codes) -> None:
    text = dumps_codes(codes)
    doc = json.loads(text)
    jsonschema.validate(doc, SCHEMA)
    again = parse_codes(doc, "rt.json")
    assert codes_to_json(again) == doc
    for a, b in zip(sorted(codes.patches, key=lambda p: p.key), again.patches, strict=True):
        assert a.key == b.key and a.type == b.type and a.orientation == b.orientation
        assert math.isclose(a.phi, b.phi, abs_tol=1e-6)
        assert (a.pattern is None) == (b.pattern is None)


def test_schema_rejects_what_the_reader_rejects() -> None:
    doc = codes_doc()
    doc["patches"][0]["type"] = "triple_axis"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, SCHEMA)

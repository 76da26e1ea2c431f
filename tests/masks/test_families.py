"""Masks of the pattern families (docs/patterns.md): dashed bars and an island array print with
pixel area = polygon area, like the paper's bars and crosses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shrinkfold.masks.stage import AREA_RTOL

from shrinkfold.build import BuildOptions, build
from shrinkfold.layout import read_layout
from tests.conftest import families_doc, write_json


def test_dashed_bars_and_dots_masks_match_the_polygons(tmp_path: Path) -> None:
    source = write_json(tmp_path / "families.json", families_doc())
    out = build(source, BuildOptions(out=tmp_path / "out", skip=frozenset({"sim", "report"}))).out
    layout = read_layout(out / "layout.json")
    assert {r.patch for r in layout.resin["bottom"]} == {(0, 0), (1, 0)}  # dashes, short bars
    assert {r.patch for r in layout.resin["top"]} == {(0, 1), (1, 1)}  # dots, short cross
    for side in ("top", "bottom"):
        job = json.loads((out / f"{side}.job.json").read_text())
        assert job["layers"]
        for layer in job["layers"]:
            assert layer["area_mm2"] == pytest.approx(layout.resin_area(side), rel=1e-6)
            assert layer["pixel_area_mm2"] == pytest.approx(layer["area_mm2"], rel=AREA_RTOL)
    assert json.loads((out / "check.json").read_text())["ok"] is True

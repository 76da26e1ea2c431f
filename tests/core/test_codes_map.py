"""The codes map (Table 1 symbols) as SVG and PNG."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET

from PIL import Image

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.codes import Codes, Patch
from shrinkfold.layout import layout_from_codes
from shrinkfold.report.codes_map import render_png, render_svg, scene

SVG = "{http://www.w3.org/2000/svg}"


def _codes() -> Codes:
    return assign_patterns(
        Codes(
            10.0,
            (
                Patch(0, 0, (5, 5), "one_axis", 45.0, 0.24, "up"),
                Patch(0, 1, (15, 5), "dual_axis", 0.0, 0.15, "down"),
                Patch(0, 2, (25, 5), "flat"),
            ),
        ),
        load_calibration(),
    )


def test_svg_has_one_square_per_patch_axis_lines_and_phi() -> None:
    codes = _codes()
    items, bounds = scene(codes, layout_from_codes(codes), "t")
    root = ET.fromstring(render_svg(items, bounds))
    texts = [t.text for t in root.iter(f"{SVG}text")]
    assert "0.240" in texts and "0.150" in texts and "0" in texts
    lines = list(root.iter(f"{SVG}line"))
    # one axis line (one-axis) + two (dual) + arrow shafts: up, down, flat, and 3 in the legend
    assert len(lines) == 1 + 2 + 3 + 3
    squares = [p for p in root.iter(f"{SVG}polygon") if p.get("fill") == "none"]
    assert len(squares) == 3


def test_png_renders_resin_colours() -> None:
    codes = _codes()
    items, bounds = scene(codes, layout_from_codes(codes), "t")
    img = Image.open(io.BytesIO(render_png(items, bounds))).convert("RGB")
    colours = {c for _, c in img.getcolors(1 << 20)}  # type: ignore[union-attr]
    assert (242, 200, 40) in colours  # top resin (the down patch)
    assert (235, 140, 30) in colours  # bottom resin (the up patch)

"""The codes map (Table 1 symbols) as SVG and PNG."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET

from PIL import Image

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.codes import Codes, Patch, Piece
from shrinkfold.layout import layout_from_codes
from shrinkfold.report.codes_map import Poly, Text, render_png, render_svg, scene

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
    x0, _, _, y1 = bounds

    def patch_colours(col: int) -> set[tuple[int, int, int]]:
        # the patch's square on the page (12 px per mm, y down), not the legend's swatches
        box = (round((10 * col - x0) * 12), round((y1 - 10) * 12))
        crop = img.crop((*box, box[0] + 120, box[1] + 120))
        return {c for _, c in crop.getcolors(1 << 20)}  # type: ignore[union-attr]

    assert (235, 140, 30) in patch_colours(0)  # bottom resin (the up patch)
    assert (242, 200, 40) not in patch_colours(0)
    assert (242, 200, 40) in patch_colours(1)  # top resin (the down patch)
    legend = {t.text for t in items if isinstance(t, Text)}
    assert {"bottom resin", "top resin"} <= legend


def test_the_page_holds_every_patch_square_and_the_title_above_them() -> None:
    # a clipped top row: its squares reach 9 mm past the 11 mm tall film
    sliver = Piece(((0.0, 0.0), (20.0, 0.0), (20.0, 11.0), (0.0, 11.0)))
    patches = [Patch(r, c, (5 + 10 * c, 5 + 10 * r), "flat") for r in range(2) for c in range(2)]
    codes = Codes(10.0, tuple(patches), outline=(sliver,))
    items, (x0, y0, x1, y1) = scene(codes, layout_from_codes(codes), "sliver")
    squares = [p for p in items if isinstance(p, Poly) and p.fill is None]
    top = max(y for sq in squares for _, y in sq.points)
    assert top == 20.0 and y1 > top
    assert x0 < 0.0 < 20.0 < x1 and y0 < 0.0
    (title,) = [t for t in items if isinstance(t, Text) and t.text == "sliver"]
    assert title.at[1] > top

"""The film's cut outline: ``outline.svg`` and ``outline.dxf`` (pieces, their holes, and the
registration holes as circles), in mm, in the layout frame (looking down on the top side)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import atomic_write_bytes, atomic_write_text
from shrinkfold.layout import Layout

#: Margin around the part in the SVG, mm.
SVG_MARGIN_MM = 2.0


def _path(ring: NDArray[np.float64], y_top: float) -> str:
    pts = " L ".join(f"{x:.4f} {y_top - y:.4f}" for x, y in ring)
    return f"M {pts} Z"


def outline_svg(layout: Layout) -> str:
    """An SVG document (mm units, y flipped so +y is up) of the cut outline."""
    x0, y0, x1, y1 = layout.bounds()
    m = SVG_MARGIN_MM
    w, h = x1 - x0 + 2 * m, y1 - y0 + 2 * m
    top = y1 + m
    paths = []
    for piece in layout.pieces:
        d = " ".join(_path(r, top) for r in piece.rings())
        paths.append(f'  <path class="cut" d="{d}"/>')
    circles = [
        f'  <circle class="registration" cx="{hole.x:.4f}" cy="{top - hole.y:.4f}" '
        f'r="{hole.diameter_mm / 2:.4f}"/>'
        for hole in layout.registration
    ]
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.3f}mm" height="{h:.3f}mm" '
            f'viewBox="{x0 - m:.4f} 0 {w:.4f} {h:.4f}">',
            "  <title>shrinkfold film cut outline (mm)</title>",
            "  <style>path, circle { fill: none; stroke: #000; stroke-width: 0.05 }"
            " .registration { stroke: #d00 }</style>",
            *paths,
            *circles,
            "</svg>",
            "",
        ]
    )


def outline_dxf_bytes(layout: Layout) -> bytes:
    """A DXF (R2010, mm) with layer ``CUT`` (closed polylines) and ``REGISTRATION`` (circles)."""
    import io

    import ezdxf  # type: ignore[import-untyped,unused-ignore]

    doc = ezdxf.new("R2010", units=4)  # type: ignore[attr-defined,unused-ignore]  # 4 = millimetres
    doc.layers.add("CUT", color=7)
    doc.layers.add("REGISTRATION", color=1)
    msp = doc.modelspace()
    for piece in layout.pieces:
        for ring in piece.rings():
            msp.add_lwpolyline(
                [(float(x), float(y)) for x, y in ring], close=True, dxfattribs={"layer": "CUT"}
            )
    for hole in layout.registration:
        msp.add_circle((hole.x, hole.y), hole.diameter_mm / 2, dxfattribs={"layer": "REGISTRATION"})
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode("utf-8")


def write_outline(layout: Layout, folder: Path) -> list[Path]:
    """Write ``outline.svg`` and ``outline.dxf`` into ``folder``."""
    svg, dxf = Path(folder) / "outline.svg", Path(folder) / "outline.dxf"
    atomic_write_text(svg, outline_svg(layout))
    atomic_write_bytes(dxf, outline_dxf_bytes(layout))
    return [svg, dxf]

"""The codes map: the patch grid in the paper's Table 1 symbols, as SVG and PNG.

Each patch is a square; a solid line is its folding axis (two for dual-axis); phi is written
inside; an arrow tells up or down, a horizontal double arrow flat. Resin is drawn underneath
(yellow on top, orange on the bottom) so the map also shows the pattern; a two-sided clamp
(metric control, docs/patterns.md) is drawn green over both.

One list of drawing primitives feeds both renderers, so the SVG and the PNG cannot disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape
from io import BytesIO
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from shrinkfold.codes import Codes, Patch
from shrinkfold.errors import atomic_write_bytes, atomic_write_text
from shrinkfold.layout import Layout, film_section, patch_clamp, polygons_of

Color = tuple[int, int, int]
Pt = tuple[float, float]

FILM: Color = (226, 228, 232)
GRID: Color = (110, 110, 120)
TOP: Color = (242, 200, 40)
BOTTOM: Color = (235, 140, 30)
CLAMP: Color = (70, 165, 95)
INK: Color = (20, 20, 30)
UP: Color = (30, 90, 200)
DOWN: Color = (200, 40, 40)
FLAT: Color = (90, 90, 90)
MARGIN_MM = 6.0
LEGEND_MM = 9.0


@dataclass(frozen=True)
class Poly:
    points: tuple[Pt, ...]
    fill: Color | None
    stroke: Color | None = None
    width: float = 0.0


@dataclass(frozen=True)
class Line:
    a: Pt
    b: Pt
    color: Color
    width: float


@dataclass(frozen=True)
class Text:
    at: Pt
    text: str
    size: float
    color: Color


Item = Poly | Line | Text


def _arrow(tail: Pt, head: Pt, color: Color, width: float, both: bool = False) -> list[Item]:
    """A straight arrow with a filled triangular head (and a second head when ``both``)."""
    items: list[Item] = [Line(tail, head, color, width)]
    ends = [(tail, head)] + ([(head, tail)] if both else [])
    for a, b in ends:
        dx, dy = b[0] - a[0], b[1] - a[1]
        n = math.hypot(dx, dy) or 1.0
        ux, uy = dx / n, dy / n
        size = 4 * width
        base = (b[0] - ux * size, b[1] - uy * size)
        left = (base[0] - uy * size * 0.5, base[1] + ux * size * 0.5)
        right = (base[0] + uy * size * 0.5, base[1] - ux * size * 0.5)
        items.append(Poly((b, left, right), color))
    return items


def _symbol(patch: Patch, L: float) -> list[Item]:
    """Table 1 symbol of one patch, in world mm."""
    cx, cy = patch.center_mm
    items: list[Item] = []
    w = 0.03 * L
    if patch.type == "flat":
        items += _arrow(
            (cx - 0.22 * L, cy - 0.22 * L), (cx + 0.22 * L, cy - 0.22 * L), FLAT, w, True
        )
        items += _boxed_text((cx - 0.46 * L, cy + 0.28 * L), "0", 0.14 * L)
        return items
    color = UP if patch.orientation == "up" else DOWN
    axes = [patch.axis_deg] + ([patch.axis_deg + 90.0] if patch.type == "dual_axis" else [])
    for deg in axes:
        a = math.radians(deg)
        dx, dy = 0.42 * L * math.cos(a), 0.42 * L * math.sin(a)
        items.append(Line((cx - dx, cy - dy), (cx + dx, cy + dy), INK, 1.6 * w))
    # arrow at the right of the square: up = toward +y of the page
    ax = cx + 0.32 * L
    if patch.orientation == "up":
        items += _arrow((ax, cy - 0.18 * L), (ax, cy + 0.18 * L), color, w)
    else:
        items += _arrow((ax, cy + 0.18 * L), (ax, cy - 0.18 * L), color, w)
    items += _boxed_text((cx - 0.46 * L, cy + 0.28 * L), f"{patch.phi:.3f}", 0.14 * L)
    if patch.label:
        items += _boxed_text((cx - 0.46 * L, cy - 0.42 * L), patch.label, 0.1 * L)
    return items


def _boxed_text(at: Pt, text: str, size: float) -> list[Item]:
    """Text on a white box so axis lines and resin do not hide it (box width estimated)."""
    x, y = at
    w, pad = 0.6 * size * len(text), 0.15 * size
    box = (
        (x - pad, y - 0.3 * size),
        (x + w, y - 0.3 * size),
        (x + w, y + size),
        (x - pad, y + size),
    )
    return [Poly(box, (255, 255, 255)), Text(at, text, size, INK)]


def scene(
    codes: Codes, layout: Layout, title: str
) -> tuple[list[Item], tuple[float, float, float, float]]:
    """The primitives of the map (world mm, y up) and the page's world bounds."""
    L = codes.patch_size_mm
    items: list[Item] = []
    for piece in layout.pieces:
        items.append(Poly(tuple(map(tuple, piece.outer)), FILM, GRID, 0.02 * L))
        for hole in piece.holes:
            items.append(Poly(tuple(map(tuple, hole)), (255, 255, 255), GRID, 0.02 * L))
    for side, color in (("bottom", BOTTOM), ("top", TOP)):
        for region in layout.resin[side]:
            for poly in region.polygons:
                items.append(Poly(tuple(map(tuple, poly.outer)), color))
                for hole in poly.holes:
                    items.append(Poly(tuple(map(tuple, hole)), FILM))
    clamped = [p for p in codes.patches if p.pattern is not None and p.pattern.clamp_mm]
    film = film_section(codes) if clamped else None
    for p in clamped:
        for poly in polygons_of(patch_clamp(p, L, film)):
            items.append(Poly(tuple(map(tuple, poly.outer)), CLAMP))
    for p in codes.patches:
        cx, cy = p.center_mm
        h = L / 2
        square = ((cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h))
        items.append(Poly(square, None, GRID, 0.015 * L))
        items += _symbol(p, L)
    x0, y0, x1, y1 = _drawn_bounds(codes, layout)
    x0, y0, x1, y1 = (
        x0 - MARGIN_MM,
        y0 - MARGIN_MM - LEGEND_MM,
        x1 + MARGIN_MM,
        y1 + MARGIN_MM + 2.0,
    )
    items.append(Text((x0 + 1.0, y1 - 4.0), title, 3.0, INK))
    ly = y0 + 3.0
    items += _arrow((x0 + 2, ly - 1.5), (x0 + 2, ly + 1.5), UP, 0.3)
    items.append(Text((x0 + 3.5, ly - 0.75), "up (resin on bottom)", 2.2, INK))
    items += _arrow((x0 + 32, ly + 1.5), (x0 + 32, ly - 1.5), DOWN, 0.3)
    items.append(Text((x0 + 33.5, ly - 0.75), "down (resin on top)", 2.2, INK))
    items += _arrow((x0 + 60, ly), (x0 + 64, ly), FLAT, 0.3, True)
    items.append(Text((x0 + 65.5, ly - 0.75), "flat", 2.2, INK))
    swatches = [(BOTTOM, "bottom resin"), (TOP, "top resin")]
    if clamped:
        swatches.append((CLAMP, "clamp (resin on both sides)"))
    cy = ly + 4.0
    for k, (color, label) in enumerate(swatches):
        left = x0 + 1 + 25 * k
        box = ((left, cy - 1), (left + 2, cy - 1), (left + 2, cy + 1), (left, cy + 1))
        items.append(Poly(box, color))
        items.append(Text((left + 2.5, cy - 0.75), label, 2.2, INK))  # baseline: centred
    return items, (x0, y0, max(x1, x0 + 25.0 * len(swatches) + 10.0, x0 + 75.0), y1)


def _drawn_bounds(codes: Codes, layout: Layout) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) mm holding the film and every patch square: a clipped patch's square
    reaches past the film's outline."""
    x0, y0, x1, y1 = layout.bounds()
    h = codes.patch_size_mm / 2
    for p in codes.patches:
        cx, cy = p.center_mm
        x0, y0, x1, y1 = min(x0, cx - h), min(y0, cy - h), max(x1, cx + h), max(y1, cy + h)
    return x0, y0, x1, y1


def render_svg(items: list[Item], bounds: tuple[float, float, float, float]) -> str:
    """SVG in mm units (1 user unit = 1 mm), y flipped so +y is up on the page."""
    x0, y0, x1, y1 = bounds
    w, h = x1 - x0, y1 - y0

    def pt(p: Pt) -> str:
        return f"{p[0] - x0:.3f},{y1 - p[1]:.3f}"

    def rgb(c: Color | None) -> str:
        return "none" if c is None else f"rgb({c[0]},{c[1]},{c[2]})"

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.2f}mm" height="{h:.2f}mm" '
        f'viewBox="0 0 {w:.3f} {h:.3f}">',
        f'<rect width="{w:.3f}" height="{h:.3f}" fill="white"/>',
    ]
    for it in items:
        if isinstance(it, Poly):
            out.append(
                f'<polygon points="{" ".join(pt(p) for p in it.points)}" fill="{rgb(it.fill)}" '
                f'stroke="{rgb(it.stroke)}" stroke-width="{it.width:.3f}"/>'
            )
        elif isinstance(it, Line):
            a, b = pt(it.a).split(","), pt(it.b).split(",")
            out.append(
                f'<line x1="{a[0]}" y1="{a[1]}" x2="{b[0]}" y2="{b[1]}" stroke="{rgb(it.color)}" '
                f'stroke-width="{it.width:.3f}" stroke-linecap="round"/>'
            )
        else:
            x, y = pt(it.at).split(",")
            out.append(
                f'<text x="{x}" y="{y}" font-family="sans-serif" font-size="{it.size:.3f}" '
                f'fill="{rgb(it.color)}">{escape(it.text)}</text>'
            )
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _font(size_px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size_px)
        except OSError:
            continue
    return ImageFont.load_default(size_px)


def render_png(
    items: list[Item], bounds: tuple[float, float, float, float], px_per_mm: float = 12.0
) -> bytes:
    """PNG of the same primitives at ``px_per_mm`` (capped so the image stays under 4000 px)."""
    x0, y0, x1, y1 = bounds
    px_per_mm = min(px_per_mm, 4000.0 / max(x1 - x0, y1 - y0))
    size = (max(1, round((x1 - x0) * px_per_mm)), max(1, round((y1 - y0) * px_per_mm)))
    img = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(img)

    def pt(p: Pt) -> tuple[float, float]:
        return ((p[0] - x0) * px_per_mm, (y1 - p[1]) * px_per_mm)

    for it in items:
        if isinstance(it, Poly):
            draw.polygon(
                [pt(p) for p in it.points],
                fill=it.fill,
                outline=it.stroke,
                width=max(1, round(it.width * px_per_mm)) if it.stroke else 0,
            )
        elif isinstance(it, Line):
            draw.line(
                [pt(it.a), pt(it.b)], fill=it.color, width=max(1, round(it.width * px_per_mm))
            )
        else:
            font = _font(max(6, round(it.size * px_per_mm)))
            draw.text(pt(it.at), it.text, fill=it.color, font=font, anchor="ls")
    buf = BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def write_codes_map(codes: Codes, layout: Layout, folder: Path, title: str) -> list[Path]:
    """Write ``codes.svg`` and ``codes.png`` into ``folder``."""
    items, bounds = scene(codes, layout, title)
    svg, png = Path(folder) / "codes.svg", Path(folder) / "codes.png"
    atomic_write_text(svg, render_svg(items, bounds))
    atomic_write_bytes(png, render_png(items, bounds))
    return [svg, png]

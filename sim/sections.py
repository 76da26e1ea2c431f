"""``sections.png``: the fold against the target in two cross-sections through the target's
centre, along its two principal directions, the fold aligned as for the Hausdorff distance.

Where the error map says how far, the sections say which way: a fold too shallow or too deep,
a rim that lifts, a side that curls past the target. Both panels share one scale (mm).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw
from shrinkfold.sim.output import CAPTION_PX, caption_font, png_bytes, round_125

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Colours: the target, the fold, the axes and text.
TARGET_RGB = (150, 150, 160)
FOLD_RGB = (30, 90, 200)
INK = (20, 20, 30)
GRID_RGB = (228, 228, 234)
#: One panel's plotting area (px) and the margins around it.
PANEL_PX = (560, 260)
MARGIN_PX = (56, 30, 16, 40)  # left, top, right, bottom


def principal_frame(vertices: Array) -> tuple[Array, Array]:
    """The centre (3,) and the principal directions (3, 3), rows longest first, of the points
    (n, 3); the third row is the normal of the best-fit plane, turned to point along +z."""
    centre = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - centre, full_matrices=False)
    frame = vt.copy()
    if frame[2, 2] < 0:
        frame[2] *= -1.0
    if np.linalg.det(frame) < 0:  # right-handed: the sections are not seen mirrored
        frame[1] *= -1.0
    return centre, frame


def section_segments(vertices: Array, faces: IntArray, origin: Array, normal: Array) -> Array:
    """(k, 2, 3) the segments where the plane (origin, normal) cuts the triangles (q, 3)."""
    d = (vertices - origin) @ normal
    tri = faces
    side = d[tri] > 0
    crossing = side.any(axis=1) & ~side.all(axis=1)
    segments = []
    for f in tri[crossing]:
        points = []
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            if (d[a] > 0) != (d[b] > 0):
                t = d[a] / (d[a] - d[b])
                points.append(vertices[a] + t * (vertices[b] - vertices[a]))
        if len(points) == 2:
            segments.append(points)
    return np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)


def _nice_step(span: float, ticks: int) -> float:
    """A 1-2-5 tick step (mm) giving at most ``ticks`` steps over ``span`` mm (> 0)."""
    return round_125(span / ticks, up=True)


def sections_png(
    fold_vertices: Array,
    fold_faces: IntArray,
    target_vertices: Array,
    target_faces: IntArray,
    title: str,
) -> bytes:
    """The picture (PNG bytes): one panel per principal direction of the target, each with the
    target's and the fold's section, abscissa along the direction and ordinate along the
    target's normal, both in mm about the target's centre."""
    centre, frame = principal_frame(target_vertices)
    panels = []
    for along, across in ((0, 1), (1, 0)):
        cuts = []
        for V, F in ((target_vertices, target_faces), (fold_vertices, fold_faces)):
            seg = section_segments(V, F, centre, frame[across]) - centre
            cuts.append(np.stack([seg @ frame[along], seg @ frame[2]], axis=-1))  # (k, 2, 2)
        panels.append((along, cuts))
    everything = np.concatenate([c.reshape(-1, 2) for _, cuts in panels for c in cuts])
    if not len(everything):
        everything = np.zeros((1, 2))
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = np.maximum(hi - lo, 1.0)
    lo, hi = lo - 0.05 * span, hi + 0.05 * span
    # one scale for both axes and both panels: a section's shape is not stretched
    scale = min(PANEL_PX[0] / (hi[0] - lo[0]), PANEL_PX[1] / (hi[1] - lo[1]))
    width = int((hi[0] - lo[0]) * scale) + MARGIN_PX[0] + MARGIN_PX[2]
    height = int((hi[1] - lo[1]) * scale) + MARGIN_PX[1] + MARGIN_PX[3]
    header = CAPTION_PX + 34
    image = Image.new("RGB", (max(width, 520), header + 2 * height), (255, 255, 255))
    draw = ImageDraw.Draw(image)
    font = caption_font()
    draw.text((8, 6), f"{title}: sections through the target's centre", fill=INK, font=font)
    legend_y = 8 + CAPTION_PX + 4
    for k, (rgb, label) in enumerate(((TARGET_RGB, "target"), (FOLD_RGB, "predicted fold"))):
        x = 8 + 150 * k
        draw.line([(x, legend_y + 8), (x + 28, legend_y + 8)], fill=rgb, width=3)
        draw.text((x + 34, legend_y), label, fill=INK, font=font)
    steps = (_nice_step(float(hi[0] - lo[0]), 8), _nice_step(float(hi[1] - lo[1]), 3))
    for p, (along, cuts) in enumerate(panels):
        corner = (float(MARGIN_PX[0]), float(header + p * height + MARGIN_PX[1]))
        _draw_panel(draw, cuts, along, corner, (lo, hi), scale, steps)
    return png_bytes(image)


def _draw_panel(
    draw: ImageDraw.ImageDraw,
    cuts: list[Array],
    along: int,
    corner: tuple[float, float],
    bounds: tuple[Array, Array],
    scale: float,
    steps: tuple[float, float],
) -> None:
    """One section's panel: grid and ticks every ``steps`` mm (along, up), frame, the target's
    and the fold's segments (``cuts``: (k, 2, 2) each, mm), its caption; ``corner`` is its top
    left (px), ``scale`` px per mm."""
    font = caption_font()
    (lo, hi), (left, top) = bounds, corner
    right, bottom = left + (hi[0] - lo[0]) * scale, top + (hi[1] - lo[1]) * scale

    def px(points: Array) -> list[tuple[float, float]]:
        return [(left + (u - lo[0]) * scale, top + (hi[1] - v) * scale) for u, v in points]

    for axis, step in enumerate(steps):
        first = math.ceil(lo[axis] / step) * step
        for k in range(int((hi[axis] - first) / step) + 1):
            value = first + k * step
            if axis == 0:
                x = left + (value - lo[0]) * scale
                draw.line([(x, top), (x, bottom)], fill=GRID_RGB)
                draw.text((x, bottom + 3), f"{value:g}", fill=INK, font=font, anchor="ma")
            else:
                y = top + (hi[1] - value) * scale
                draw.line([(left, y), (right, y)], fill=GRID_RGB)
                draw.text((left - 4, y), f"{value:g}", fill=INK, font=font, anchor="rm")
    draw.rectangle([left, top, right, bottom], outline=(90, 90, 100))
    for rgb, segments, width_px in ((TARGET_RGB, cuts[0], 5), (FOLD_RGB, cuts[1], 2)):
        for segment in segments:
            draw.line(px(segment), fill=rgb, width=width_px)
    name = "first" if along == 0 else "second"
    draw.text(
        (left, top - CAPTION_PX - 4),
        f"along the target's {name} principal direction (mm); up: its normal (mm)",
        fill=INK,
        font=font,
    )

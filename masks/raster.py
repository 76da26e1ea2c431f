"""Polygons -> exact-coverage greyscale masks, in numpy.

Pixel (row r, column c) is the unit square [c, c + 1] x [r, r + 1] of pixel coordinates (u right,
v down). Its value is the exact area of the polygons inside it, so the mask's pixel area equals the
polygon area up to the 8-bit rounding of the grey levels (CONTRACT: area = sum(grey) / 255 x
pitch^2). Pillow's and OpenCV's polygon fills decide whole pixels by their centres and over-fill
by about a pixel per edge (FACTS); this rasteriser does not.

Method (signed-area accumulation, as in font rasterisers): every edge is cut at the integer grid
lines into pieces that each lie in one pixel. A piece with vertical extent dy and mean offset xm
into its pixel adds dy * (1 - xm) to that pixel and dy * xm to its right neighbour of an
accumulation buffer; a running sum along each row then gives the signed area of the polygons in
every pixel. Pieces left of the image add their whole dy to column 0 (exact clipping on the left);
pieces right of it or above/below it add nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Rings = Sequence[NDArray[np.float64]]


def ring_signed_area(ring: NDArray[np.float64]) -> float:
    """Shoelace area of an (n, 2) ring in its own coordinates (positive = counter-clockwise when
    the second axis points up)."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _edges(rings: Rings) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All closed-ring edges: start points (m, 2) and end points (m, 2), float64."""
    starts, ends = [], []
    for ring in rings:
        r = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
        if len(r) < 3:
            continue
        starts.append(r)
        ends.append(np.roll(r, -1, axis=0))
    if not starts:
        empty = np.zeros((0, 2))
        return empty, empty
    return np.concatenate(starts), np.concatenate(ends)


def _crossings(
    a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Edge parameters t in (0, 1) where coordinate a -> b crosses an integer.

    Args:
        a, b: (m,) start and end coordinate of each edge.

    Returns:
        (k,) edge index and (k,) parameter of every crossing.
    """
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    first = np.floor(lo) + 1.0
    last = np.ceil(hi) - 1.0
    count = np.maximum(last - first + 1.0, 0.0).astype(np.int64)
    edge = np.repeat(np.arange(len(a), dtype=np.int64), count)
    if len(edge) == 0:
        return edge, np.zeros(0)
    offset = np.arange(len(edge), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    value = first[edge] + offset
    t = (value - a[edge]) / (b[edge] - a[edge])
    return edge, t


def coverage(rings: Rings, shape: tuple[int, int]) -> NDArray[np.float64]:
    """Exact area coverage of polygons on a pixel grid.

    Args:
        rings: closed rings in pixel coordinates (u = column, v = row, both in pixels), each an
            (n, 2) array; outer rings and holes of opposite orientation (either handedness).
        shape: (rows, columns) of the image.

    Returns:
        (rows, columns) float64 in [0, 1]: the fraction of every pixel inside the polygons.
    """
    h, w = shape
    p0, p1 = _edges(rings)
    if len(p0) == 0:
        return np.zeros((h, w))
    ex, tx = _crossings(p0[:, 0], p1[:, 0])
    ey, ty = _crossings(p0[:, 1], p1[:, 1])
    m = len(p0)
    ends = np.arange(m, dtype=np.int64)
    edge = np.concatenate([ends, ends, ex, ey])
    t = np.concatenate([np.zeros(m), np.ones(m), tx, ty])
    order = np.lexsort((t, edge))
    edge, t = edge[order], t[order]
    d = p1 - p0
    pts = p0[edge] + t[:, None] * d[edge]
    same = edge[1:] == edge[:-1]
    s, e = pts[:-1][same], pts[1:][same]
    mid = 0.5 * (s + e)
    col = np.floor(mid[:, 0]).astype(np.int64)
    row = np.floor(mid[:, 1]).astype(np.int64)
    dy = e[:, 1] - s[:, 1]
    xm = np.clip(0.5 * (s[:, 0] + e[:, 0]) - col, 0.0, 1.0)
    # Work in the box the polygons span (left of it and right of it the running sum is 0).
    allp = np.concatenate([p0, p1])
    r0, r1 = max(0, int(np.floor(allp[:, 1].min()))), min(h, int(np.ceil(allp[:, 1].max())))
    c0, c1 = max(0, int(np.floor(allp[:, 0].min()))), min(w, int(np.ceil(allp[:, 0].max())))
    if r1 <= r0 or c1 <= c0:
        return np.zeros((h, w))
    inside = (row >= r0) & (row < r1) & (col < c1) & (dy != 0.0)
    row, col, dy, xm = row[inside] - r0, col[inside] - c0, dy[inside], xm[inside]
    bw, bh = c1 - c0, r1 - r0
    left = col < 0
    stride = bw + 1
    base = row * stride
    idx = np.concatenate([base + np.maximum(col, 0), base[~left] + col[~left] + 1])
    weight = np.concatenate([np.where(left, dy, dy * (1.0 - xm)), (dy * xm)[~left]])
    acc = np.bincount(idx, weights=weight, minlength=bh * stride).reshape(bh, stride)
    box = np.cumsum(acc[:, :bw], axis=1)
    total = sum(ring_signed_area(np.asarray(r, dtype=np.float64)) for r in rings)
    # A ring of positive shoelace area accumulates negative area (dy > 0 on its right side):
    # the sign of the total fixes either handedness.
    if total > 0:
        box = -box
    area = np.zeros((h, w))
    area[r0:r1, c0:c1] = np.clip(box, 0.0, 1.0)
    return area


def to_grey(cov: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Coverage (rows, columns) in [0, 1] -> 8-bit grey, 255 = cure (nearest level)."""
    return np.rint(cov * 255.0).astype(np.uint8)


def rasterize(rings: Rings, shape: tuple[int, int]) -> NDArray[np.uint8]:
    """Rings in pixel coordinates -> the (rows, columns) uint8 mask (exact coverage)."""
    return to_grey(coverage(rings, shape))


def pixel_area(mask: NDArray[np.uint8], pitch_mm: float) -> float:
    """The cured area a mask stands for, mm^2: sum(grey) / 255 x pitch^2 (CONTRACT)."""
    return float(mask.sum(dtype=np.int64)) / 255.0 * pitch_mm * pitch_mm

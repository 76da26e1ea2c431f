"""What the simulator writes: the folded solid's boundary, the film's mid-surface, PLY files and
a shaded picture of a fold (frames of ``fold.gif``)."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont
from shrinkfold.sim.mesh import FILM, HexMesh

from shrinkfold.errors import atomic_write_bytes

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The 6 quad faces of a hex (outward normals with the CORNERS ordering of sim.mesh).
HEX_FACES = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]],
    dtype=np.int64,
)


def boundary_quads(mesh: HexMesh) -> tuple[IntArray, NDArray[np.int8]]:
    """Quads (k, 4) on the boundary of the hex mesh (faces used by one hex) and their kind."""
    quads = mesh.hexes[:, HEX_FACES].reshape(-1, 4)
    kinds = np.repeat(mesh.kind, 6)
    key = np.sort(quads, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.reshape(-1)] == 1
    return quads[once], kinds[once]


def quads_to_triangles(quads: IntArray) -> IntArray:
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def mid_surface(mesh: HexMesh) -> tuple[IntArray, IntArray]:
    """The film's mid-surface: (vertex indices (p,), triangles (q, 3) into that list).

    Uses the mesh level at half the film thickness (the mesh has an even number of film layers).
    """
    t = mesh.film_thickness_mm
    rest = mesh.vertices
    film = mesh.hexes[mesh.kind == FILM]
    # the bottom faces of the film hexes that start at t/2
    starts = np.isclose(rest[film[:, 0], 2], t / 2, atol=1e-9)
    quads = film[starts][:, [0, 1, 2, 3]]
    used, inverse = np.unique(quads.reshape(-1), return_inverse=True)
    return used.astype(np.int64), quads_to_triangles(inverse.reshape(-1, 4).astype(np.int64))


def mid_surface_areas(mesh: HexMesh, positions: Array) -> tuple[Array, Array, Array]:
    """The film mid-surface's triangles: rest centroids (q, 2) in-plane mm, flat areas (q,)
    and folded areas (q,) at ``positions`` (n, 3), mm^2. sqrt(folded / flat) over a set of them
    is that set's linear in-plane shrink."""
    from shrinkfold.surface.mesh import face_areas

    used, tris = mid_surface(mesh)
    rest = mesh.vertices[used]
    centroids = rest[tris].mean(axis=1)[:, :2]
    return centroids, face_areas(rest, tris), face_areas(positions[used], tris)


def ply_bytes(vertices: Array, faces: IntArray, colors: NDArray[np.uint8] | None = None) -> bytes:
    """Binary little-endian PLY of a triangle mesh (vertices mm, optional per-vertex RGB)."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment shrinkfold, units mm",
        f"element vertex {len(v)}",
        "property float x",
        "property float y",
        "property float z",
    ]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    if colors is not None:
        vdtype = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
        vert = np.empty(len(v), dtype=vdtype)
        vert["p"], vert["c"] = v, colors
        vbytes = vert.tobytes()
    else:
        vbytes = v.tobytes()
    fdtype = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    face = np.empty(len(faces), dtype=fdtype)
    face["n"], face["i"] = 3, faces
    return ("\n".join(header) + "\n").encode() + vbytes + face.tobytes()


def write_ply(
    path: Path, vertices: Array, faces: IntArray, colors: NDArray[np.uint8] | None = None
) -> None:
    atomic_write_bytes(path, ply_bytes(vertices, faces, colors))


def read_ply(path: Path) -> tuple[Array, IntArray]:
    """Read a PLY written by :func:`ply_bytes` (positions and triangles; colours ignored)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    nf = int(next(h for h in header if h.startswith("element face")).split()[-1])
    colored = any("red" in h for h in header)
    vdtype = np.dtype([("p", "<f4", 3), ("c", "u1", 3)]) if colored else np.dtype([("p", "<f4", 3)])
    verts = np.frombuffer(data, dtype=vdtype, count=nv, offset=end)
    fdtype = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    faces = np.frombuffer(data, dtype=fdtype, count=nf, offset=end + nv * vdtype.itemsize)
    return verts["p"].astype(np.float64), faces["i"].astype(np.int64)


# -- pictures ------------------------------------------------------------------------------------

FILM_RGB = np.array([205, 208, 215], dtype=np.float64)
RESIN_RGB = np.array([235, 160, 40], dtype=np.float64)


def _view(azimuth_deg: float = -55.0, elevation_deg: float = 35.0) -> Array:
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    right = np.array([math.cos(a), math.sin(a), 0.0])
    forward = np.array([-math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), -math.sin(e)])
    up = np.cross(right, forward)
    return np.stack([right, up, forward])


#: Caption text height on the pictures (px): Pillow's built-in bitmap font is about 8 px.
CAPTION_PX = 15


@cache
def caption_font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    """Pillow's bundled scalable font at CAPTION_PX (the bitmap one where FreeType is missing)."""
    try:
        return ImageFont.load_default(size=CAPTION_PX)
    except (TypeError, OSError, ImportError):  # Pillow < 10.1, or built without FreeType
        return ImageFont.load_default()


def distance_rgb(level: Array) -> Array:
    """(k, 3) RGB of distances as shares of the largest, (k,) in [0, 1]: blue 0 - red 1."""
    level = np.clip(level, 0.0, 1.0)
    return np.stack([255 * level, 80 + 60 * (1 - np.abs(2 * level - 1)), 255 * (1 - level)], axis=1)


def draw_colour_bar(image: Image.Image, top_mm: float, label: str = "distance to target") -> None:
    """A horizontal bar of :func:`distance_rgb` from 0 to ``top_mm`` at the image's bottom left,
    with its ends labelled in mm."""
    draw = ImageDraw.Draw(image)
    font = caption_font()
    x0, width, height = 12, 200, 10
    y0 = image.size[1] - height - CAPTION_PX - 10
    colours = distance_rgb(np.linspace(0.0, 1.0, width)).astype(np.uint8)
    for k, rgb in enumerate(colours):
        draw.line([(x0 + k, y0), (x0 + k, y0 + height)], fill=tuple(int(c) for c in rgb))
    draw.rectangle([x0, y0, x0 + width, y0 + height], outline=(60, 60, 70))
    below = y0 + height + 3
    draw.text((x0, below), "0 mm", fill=(20, 20, 30), font=font)
    end = f"{top_mm:.2f} mm"
    draw.text((x0 + width, below), end, fill=(20, 20, 30), font=font, anchor="ra")
    draw.text((x0, y0 - CAPTION_PX - 3), label, fill=(20, 20, 30), font=font)


def render(
    positions: Array,
    triangles: IntArray,
    tri_rgb: Array,
    size: tuple[int, int] = (640, 420),
    bounds: tuple[Array, Array] | None = None,
    title: str = "",
) -> Image.Image:
    """A shaded view (painter's algorithm) of triangles (q, 3) coloured (q, 3) RGB."""
    view = _view()
    p = positions @ view.T  # x right, y up, z depth (into the screen)
    lo, hi = bounds if bounds is not None else (p.min(axis=0), p.max(axis=0))
    scale = 0.9 * min(size[0] / max(hi[0] - lo[0], 1e-9), size[1] / max(hi[1] - lo[1], 1e-9))
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    sx = size[0] / 2 + (p[:, 0] - cx) * scale
    sy = size[1] / 2 - (p[:, 1] - cy) * scale
    tri = p[triangles]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
    light = np.array([0.3, 0.5, -0.8])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.abs(normal @ light)
    rgb = np.clip(tri_rgb * shade[:, None], 0, 255).astype(np.uint8)
    order = np.argsort(-tri[:, :, 2].mean(axis=1))
    img = Image.new("RGB", size, (255, 255, 255))
    draw = ImageDraw.Draw(img)
    for k in order:
        i, j, m = triangles[k]
        draw.polygon([(sx[i], sy[i]), (sx[j], sy[j]), (sx[m], sy[m])], fill=tuple(rgb[k]))
    if title:
        draw.text((8, 6), title, fill=(20, 20, 30), font=caption_font())
    draw_scale_bar(draw, size, scale)
    return img


def round_125(value: float, up: bool) -> float:
    """The nearest 1, 2 or 5 times a power of ten at or above (``up``) or below ``value`` > 0:
    the lengths of scale bars and the steps of axis ticks."""
    power = 10.0 ** math.floor(math.log10(value))
    steps = [m * power for m in (1.0, 2.0, 5.0, 10.0)]
    if up:
        return min(step for step in steps if step >= value)
    return max(step for step in steps if step <= value)


def scale_bar_mm(px_per_mm: float, width_px: int) -> float:
    """The longest 1-2-5 length (mm) whose bar is at most a fifth of the picture's width."""
    return round_125(width_px / 5 / px_per_mm, up=False)


def draw_scale_bar(draw: ImageDraw.ImageDraw, size: tuple[int, int], px_per_mm: float) -> None:
    """A scale bar at the bottom right (the view is orthographic: it holds for every length
    parallel to the picture)."""
    length = scale_bar_mm(px_per_mm, size[0])
    right, y = size[0] - 14, size[1] - 14
    left = right - length * px_per_mm
    ink = (20, 20, 30)
    draw.line([(left, y), (right, y)], fill=ink, width=2)
    for x in (left, right):
        draw.line([(x, y - 4), (x, y + 4)], fill=ink, width=2)
    draw.text(
        ((left + right) / 2, y - 6), f"{length:g} mm", fill=ink, font=caption_font(), anchor="md"
    )


def screen_bounds(frames: Sequence[Array]) -> tuple[Array, Array]:
    """Common screen-space bounds of several frames so a GIF does not jump."""
    view = _view()
    pts = np.concatenate([f @ view.T for f in frames])
    return pts.min(axis=0), pts.max(axis=0)


def gif_bytes(images: Sequence[Image.Image], ms_per_frame: int = 350) -> bytes:
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=list(images[1:]),
        duration=ms_per_frame,
        loop=0,
    )
    return buf.getvalue()


def png_bytes(image: Image.Image) -> bytes:
    buf = io.BytesIO()
    image.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def boundary_colors(kinds: NDArray[np.int8]) -> Array:
    """Per-quad RGB: film grey, resin orange."""
    return np.where((kinds == FILM)[:, None], FILM_RGB, RESIN_RGB)

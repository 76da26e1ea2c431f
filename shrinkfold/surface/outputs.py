"""What a surface mapping adds to the build folder: ``target.ply``, ``distortion.png`` and its
entries of ``check.json`` (flattening figures, repairs, the metric control's reach and the cuts
it abandoned, one warning per saddle patch)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from shrinkfold.checks import Check
from shrinkfold.errors import atomic_write_bytes
from shrinkfold.surface.flatten import Flattening
from shrinkfold.surface.mapper import SurfaceMap, current
from shrinkfold.surface.mesh import TriSurface
from shrinkfold.surface.metric import MetricPlan, curvature_share

#: Pixels per mm of ``distortion.png``, and its smallest width.
PX_PER_MM: Final = 12.0
MIN_WIDTH_PX: Final = 640


def ply_bytes(surface: TriSurface) -> bytes:
    """Binary little-endian PLY of the surface (double vertices in mm, int32 faces)."""
    V = np.ascontiguousarray(surface.vertices, dtype="<f8")
    F = np.ascontiguousarray(surface.faces, dtype="<i4")
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment shrinkfold target surface, mm, frame of the flat layout (CONTRACT)\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    rows = np.empty(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    rows["n"], rows["v"] = 3, F
    return head + V.tobytes() + rows.tobytes()


def _color(t: NDArray[np.float64]) -> NDArray[np.uint8]:
    """(k,) values in [0, 1] -> (k, 3) RGB: white -> yellow -> red."""
    t = np.clip(t, 0.0, 1.0)[:, None]
    white, yellow, red = (
        np.array([255, 255, 255]),
        np.array([250, 200, 40]),
        np.array([200, 30, 30]),
    )
    lo = white + (yellow - white) * np.minimum(t * 2, 1.0)
    hi = yellow + (red - yellow) * np.maximum(t * 2 - 1, 0.0)
    return np.asarray(np.where(t < 0.5, lo, hi), dtype=np.uint8)


#: What the colour of ``distortion.png`` measures (the flattening's ``stretch``).
STRETCH_LABEL = "stretch: each triangle's largest length change, flat against target"


def distortion_png(m: SurfaceMap, title: str) -> bytes:
    """The cut film with every triangle coloured by its flattening stretch, the patch grid and a
    colour scale (0 to the larger of the worst stretch and 2 %)."""
    from PIL import Image, ImageDraw

    from shrinkfold.report.codes_map import _font

    uv, F = m.cut_uv, m.surface.faces
    stretch = m.flat.distortion.stretch
    top = max(float(stretch.max()), 0.02)
    lo, hi = uv.min(axis=0) - 3.0, uv.max(axis=0) + 3.0
    scale = max(PX_PER_MM, MIN_WIDTH_PX / float(hi[0] - lo[0]))
    legend = 88
    W, H = int((hi[0] - lo[0]) * scale), int((hi[1] - lo[1]) * scale) + legend

    def px(p: NDArray[np.float64]) -> list[tuple[float, float]]:
        return [(float((x - lo[0]) * scale), float((hi[1] - y) * scale)) for x, y in p]

    img = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    colors = _color(stretch / top)
    for f, col in zip(F, colors, strict=True):
        draw.polygon(px(uv[f]), fill=tuple(int(c) for c in col))
    L = m.codes.patch_size_mm
    for p in m.codes.patches:
        cx, cy = p.center_mm
        sq = np.array(
            [
                [cx - L / 2, cy - L / 2],
                [cx + L / 2, cy - L / 2],
                [cx + L / 2, cy + L / 2],
                [cx - L / 2, cy + L / 2],
            ]
        )
        draw.polygon(px(sq), outline=(120, 120, 120))
    for piece in m.codes.outline or ():
        ring = px(np.asarray(piece.outer))
        draw.line([*ring, ring[0]], fill=(0, 0, 0), width=2)
    font = _font(14)
    y0 = H - legend + 4
    draw.text((20, y0), STRETCH_LABEL, fill=(0, 0, 0), font=_font(12))
    y0 += 18
    bar_w = min(W - 40, 400)
    ramp = _color(np.linspace(0.0, 1.0, bar_w))
    for i, col in enumerate(ramp):
        draw.line([(20 + i, y0), (20 + i, y0 + 14)], fill=tuple(int(c) for c in col))
    draw.text((20, y0 + 18), "0 %", fill=(0, 0, 0), font=font)
    draw.text((20 + bar_w, y0 + 18), f"{100 * top:.1f} %", fill=(0, 0, 0), font=font, anchor="ra")
    draw.text((20, 6), title, fill=(0, 0, 0), font=font)
    draw.text((20, y0 + 36), m.flat.distortion.describe(), fill=(0, 0, 0), font=_font(11))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def surface_checks(m: SurfaceMap | None = None) -> list[Check]:
    """Entries of ``check.json`` for the current mapping (none for a codes-only source)."""
    m = m or current()
    if m is None:
        return []
    d = m.flat.distortion.summary()
    stretched = (
        ""
        if m.cut_stretch is None
        else f", then stretched {m.cut_stretch[0]:.4f} x along {m.cut_stretch[1]:.1f} deg"
    )
    out = [
        Check(
            "flattening",
            True,
            f"{_flattening_kind(m.flat)}{m.flat.distortion.describe()}; rigid fit to the xy "
            f"projection RMS "
            f"{m.flat.rms_to_projection_mm:.2f} mm; cut film = flat / (R g){stretched}, "
            f"R {m.shrink_ratio:.4f}, g {m.gain:.4f} ({len(m.clamps)} clamped patches)"
            f" (stretch within max {100 * _max_stretch():g} %: {100 * d['stretch_max']:.2f} %)",
        )
    ]
    if m.surface.notes:
        out.append(Check("surface_repairs", True, "; ".join(m.surface.notes)))
    if m.fallbacks:
        out.append(cut_fallback_check(m))
    if m.metric is not None:
        out.append(metric_range_check(m.metric))
        out.append(curvature_reach_check(m.flat.conformal_range, m.metric.gain_max))
    need = 1.0 if m.unclamped is None else m.unclamped.patch_need or m.unclamped.need
    if need - 1 > METRIC_SHORTFALL_WARNING:
        # the bare film reaches none of the range: all of it is short, as metric_range_check
        # counts a shortfall
        out.append(
            Check(
                "metric_range",
                False,
                f"metric control is off (--no-clamps) on a doubly curved target: its patches "
                f"need in-plane shrink ratios {100 * (need - 1):.1f} % apart, which the bare "
                f"film does not give, so the fold will be flatter than the target "
                f"(docs/patterns.md, metric control)",
                severity="warning",
            )
        )
    for s in m.saddles:
        out.append(
            Check(
                "saddle",
                False,
                f"negative Gaussian curvature: coded as its dominant one-axis fold (phi "
                f"{s.phi:.3f}); the other direction's {s.error_mm:.2f} mm depth is not folded "
                f"(expected error about {s.error_mm:.2f} mm)",
                s.patch,
                severity="warning",
            )
        )
    return out


#: A shortfall of the metric control's range below this (a share of the ratio) is not warned.
METRIC_SHORTFALL_WARNING = 0.001


def metric_range_check(plan: MetricPlan) -> Check:
    """Whether the clamps reach the range of shrink the target needs (docs/patterns.md). Where
    they do not, no clamp edges give the patches their shrink, so a dome comes out shallower
    than the target whatever the patterns (the bowl's centre clamp is the largest one)."""
    if plan.patch_shortfall <= METRIC_SHORTFALL_WARNING:
        return Check("metric_range", True, f"{plan.describe()}: within reach")
    return Check(
        "metric_range",
        False,
        f"{plan.describe()}: {100 * plan.patch_shortfall:.1f} % is out of reach, so the fold "
        f"will be flatter than the target (a film that shrinks more reaches further)",
        severity="warning",
    )


def curvature_reach_check(conformal_range: float, gain_max: float) -> Check:
    """Whether the clamps reach the range of shrink a fold true to the dome in every direction
    needs (its conformal flattening's, :func:`.flatten.conformal_range`), and where not, the
    share of its Gaussian curvature they can give (:func:`.metric.curvature_share`). The
    ``metric_range`` check counts only the range the cut's flattening leaves as area change."""
    need = (
        f"a fold true to the target's lengths in every direction needs in-plane shrink ratios "
        f"{100 * (conformal_range - 1):.1f} % apart (its conformal flattening: a clamp changes "
        f"the shrink equally in every direction)"
    )
    if conformal_range <= gain_max * (1 + METRIC_SHORTFALL_WARNING):
        return Check(
            "curvature_reach", True, f"{need}; the clamps reach {100 * (gain_max - 1):.1f} %"
        )
    share = curvature_share(conformal_range, gain_max)
    return Check(
        "curvature_reach",
        False,
        f"{need}; the clamps reach {100 * (gain_max - 1):.1f} %, so the fold can carry about "
        f"{100 * share:.0f} % of the target's Gaussian curvature and will be flatter "
        f"(docs/patterns.md, the reach)",
        severity="warning",
    )


def cut_fallback_check(m: SurfaceMap) -> Check:
    """The warning that metric control abandoned the cut(s) it tried first
    (:attr:`.SurfaceMap.fallbacks`), naming the one kept: that one gives less of the target's
    metric (the within-reach cut was made for the clamps, the plain one has none)."""
    return Check(
        "cut_fallback",
        False,
        f"metric control fell back: {'; '.join(m.fallbacks)}; kept {m.kept_cut}",
        severity="warning",
    )


def _flattening_kind(flat: Flattening) -> str:
    if flat.scale_band <= 1.0:
        return ""
    band = 100 * (flat.scale_band - 1)
    return f"each triangle's scale aimed within {band:.1f} % (the clamps' reach): "


def _max_stretch() -> float:
    from shrinkfold.surface.flatten import MAX_STRETCH

    return MAX_STRETCH


def write_surface_outputs(folder: Path, title: str | None = None) -> list[Path]:
    """Write ``target.ply`` and ``distortion.png`` of the current mapping into ``folder``."""
    m = current()
    if m is None:
        return []
    ply, png = Path(folder) / "target.ply", Path(folder) / "distortion.png"
    atomic_write_bytes(ply, ply_bytes(m.surface))
    atomic_write_bytes(png, distortion_png(m, title or f"{m.name}: flattening distortion"))
    return [ply, png]

"""The masks stage of a build: slices -> exact masks -> ``masks/<side>/``, ``<side>.sl1``,
``<side>.job.json``, and the cut outline (``outline.svg``, ``outline.dxf``).

A side without resin gets no masks folder and no job (CONTRACT).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from shrinkfold.masks.frame import SIDES, Frame, PrintSide, side_frame
from shrinkfold.masks.outline import write_outline
from shrinkfold.masks.profile import PrinterProfile, recorded_source
from shrinkfold.masks.raster import pixel_area, rasterize
from shrinkfold.masks.sl1 import JOB_VERSION, encode_png, write_sl1
from shrinkfold.masks.slicing import LayerSlice, slice_side

from shrinkfold.checks import Check
from shrinkfold.errors import ShrinkfoldError, atomic_write_bytes, atomic_write_text
from shrinkfold.layout import Layout

#: Largest allowed |pixel area - polygon area| / polygon area of a mask (CONTRACT, issue 5).
AREA_RTOL: Final = 1e-3
Progress = Callable[[str], None]


@dataclass(frozen=True)
class SideMasks:
    """The masks of one side: slices, images, encoded PNGs, the frame."""

    side: PrintSide
    frame: Frame
    slices: tuple[LayerSlice, ...]
    masks: tuple[NDArray[np.uint8], ...]
    pngs: tuple[bytes, ...]

    def area_errors(self, pitch_mm: float) -> list[float]:
        """Relative |pixel area - polygon area| / polygon area per layer."""
        return [
            abs(pixel_area(m, pitch_mm) - s.area_mm2) / s.area_mm2 if s.area_mm2 > 0 else 0.0
            for s, m in zip(self.slices, self.masks, strict=True)
        ]


def render_side(
    layout: Layout, profile: PrinterProfile, side: PrintSide, body: object
) -> SideMasks:
    """Slice ``body`` (the side's build123d resin compound) and rasterise every layer."""
    frame = side_frame(layout, profile, side)
    slices = tuple(slice_side(body, layout, side, profile))
    masks = tuple(rasterize([frame.to_pixels(r) for r in s.rings], frame.shape) for s in slices)
    return SideMasks(side, frame, slices, masks, tuple(encode_png(m) for m in masks))


def job_settings(
    layout: Layout, profile: PrinterProfile, sm: SideMasks, design: str = ""
) -> dict[str, Any]:
    """Our settings of one side's job (``<side>.job.json``, also ``shrinkfold.json`` inside)."""
    import hashlib

    x0, y0, x1, y1 = layout.bounds()
    pitch = profile.pitch_mm
    holes = []
    for h in layout.registration:
        pt = np.array([[h.x, h.y]])
        field = sm.frame.to_field_mm(pt)[0]
        px = sm.frame.to_pixels(pt)[0]
        holes.append(
            {
                "x": h.x,
                "y": h.y,
                "diameter_mm": h.diameter_mm,
                "field_mm": [round(float(field[0]), 4), round(float(field[1]), 4)],
                "pixel": [round(float(px[0]), 2), round(float(px[1]), 2)],
            }
        )
    layer_h = profile.layer_height_mm
    layers = [
        {
            "layer": s.index,
            "file": f"{s.index:05d}.png",
            "z_mm": round(s.z_mm, 6),
            "cover_z_mm": round((s.index + 1) * layer_h, 6),
            "exposure_s": profile.exposure_for(s.index),
            "area_mm2": round(s.area_mm2, 6),
            "pixel_area_mm2": round(pixel_area(m, pitch), 6),
            "sha256": hashlib.sha256(png).hexdigest(),
        }
        for s, m, png in zip(sm.slices, sm.masks, sm.pngs, strict=True)
    ]
    volume_mm3 = sum(s.area_mm2 for s in sm.slices) * layer_h
    return {
        "version": JOB_VERSION,
        "design": design,
        "side": sm.side,
        "printer": {
            "name": profile.name,
            "source": recorded_source(profile.source),
            "display_pixels": [profile.display_pixels_x, profile.display_pixels_y],
            "pixel_pitch_um": profile.pixel_pitch_um,
            "layer_height_mm": layer_h,
            "exposure_s": profile.exposure_s,
            "first_exposure_s": profile.first_exposure_s,
            "fade_layers": profile.fade_layers,
            "baud": profile.baud,
            "material": profile.material,
            "lift_mm": profile.lift_mm,
            "peel_s": profile.peel_s,
            "settle_s": profile.settle_s,
        },
        "gcode": {
            "start": list(profile.start_gcode),
            "layers": [profile.motion_cycle(s.index) for s in sm.slices],
            "end": list(profile.end_gcode),
        },
        "frame": {
            "center_mm": [round(sm.frame.center_mm[0], 6), round(sm.frame.center_mm[1], 6)],
            "mirror_x": sm.frame.mirror_x,
            "part_mm": [round(x1 - x0, 4), round(y1 - y0, 4)],
            "field_mm": list(profile.field_mm),
            "note": "row 0 = +y edge, column 0 = -x edge as seen looking down on this side; "
            "the bottom side is printed with the film turned over about y (mirrored in x)",
        },
        "registration": holes,
        "resin_volume_ml": round(volume_mm3 / 1000, 6),
        "layers": layers,
    }


def _write_side(
    folder: Path, layout: Layout, profile: PrinterProfile, sm: SideMasks, design: str
) -> None:
    side_dir = folder / "masks" / sm.side
    side_dir.mkdir(parents=True, exist_ok=True)
    for i, png in enumerate(sm.pngs):
        atomic_write_bytes(side_dir / f"{i:05d}.png", png)
    settings = job_settings(layout, profile, sm, design)
    write_sl1(folder / f"{sm.side}.sl1", sm.side, profile, list(sm.pngs), sm.masks[0], settings)
    atomic_write_text(folder / f"{sm.side}.job.json", json.dumps(settings, indent=1) + "\n")


def write_masks(
    out_dir: Path,
    layout: Layout,
    profile: PrinterProfile,
    progress: Progress,
    bodies: Any = None,
    design: str = "",
) -> list[Check]:
    """Write masks, jobs and the outline of ``layout`` into the build folder ``out_dir``.

    Args:
        out_dir: a fresh (temporary) build folder.
        layout: the layout (with its registration holes, if any).
        profile: the printer.
        progress: one-line progress messages.
        bodies: the :class:`shrinkfold.cad.sheet.SheetBodies` already built (else built here).
        design: the design name recorded in the jobs.

    Returns:
        ``printer_field`` (when the part does not fit: no masks are written) and ``mask_area``
        checks per side.

    Raises:
        ShrinkfoldError: the layer height does not divide a side's resin thickness.
    """
    out_dir = Path(out_dir)
    write_outline(layout, out_dir)
    sides = [s for s in SIDES if layout.resin[s]]
    if not sides:
        return [Check("mask_area", True, "no resin on either side: no masks and no jobs")]
    try:
        side_frame(layout, profile, sides[0])
    except ShrinkfoldError as exc:
        return [Check("printer_field", False, f"no masks written: {exc}")]
    for side in sides:  # refuse a layer height that does not divide before any work
        profile.layer_count(layout.thickness(side), f"the {side} resin")
    if bodies is None:
        from shrinkfold.cad.sheet import build_sheet

        bodies = build_sheet(layout)
    checks = []
    for side in sides:
        progress(f"masks: slicing and rasterising the {side} resin ({profile.name})")
        sm = render_side(layout, profile, side, getattr(bodies, f"resin_{side}"))
        errors = sm.area_errors(profile.pitch_mm)
        worst = int(np.argmax(errors))
        checks.append(
            Check(
                "mask_area",
                errors[worst] <= AREA_RTOL,
                f"{side}: {len(sm.masks)} masks, largest pixel-vs-polygon area error "
                f"{100 * errors[worst]:.4f} % (layer {worst}, limit {100 * AREA_RTOL:g} %)",
            )
        )
        _write_side(out_dir, layout, profile, sm, design)
    return checks


def rewrite_masks(
    out: Path, layout: Layout, profile: PrinterProfile, progress: Progress, design: str = ""
) -> list[Check]:
    """``shrinkfold masks OUT``: redo the masks stage of an existing build folder.

    Everything is written into a temporary folder first; only then are ``masks/``, the jobs and
    the outline of ``out`` replaced (stale jobs of a side that lost its resin are removed).

    Raises:
        ShrinkfoldError: the part does not fit, or the layer height does not divide.
    """
    out = Path(out)
    tmp = Path(tempfile.mkdtemp(prefix=".masks-tmp-", dir=out))
    try:
        checks = write_masks(tmp, layout, profile, progress, design=design)
        failed = [c for c in checks if c.failed]
        if failed:
            raise ShrinkfoldError(failed[0].detail)
        names = ["masks", "outline.svg", "outline.dxf"]
        names += [f"{s}{ext}" for s in SIDES for ext in (".sl1", ".job.json")]
        for name in names:
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
            if (tmp / name).exists():
                (tmp / name).rename(target)
        return checks
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

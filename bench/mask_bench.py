"""Mask benchmark (CONTRACT): rasterise the masks of the default designs at 1920 x 1080.

For every design in ``designs/`` and every side with resin, the side's layer polygons (the
layout's resin, which every slice of the prism resin bodies equals) are framed as the masks stage
frames them and rasterised by shrinkfold's exact-coverage rasteriser and, for comparison, by
Pillow's ``ImageDraw.polygon`` in the same run. Area error = |pixel area - polygon area| /
polygon area. With ``--json`` the last stdout line is one JSON object:
``{"ms_per_mask", "area_error_max", "pillow_ms_per_mask", "pillow_area_error_max"}``.

    python bench/mask_bench.py [--json] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from shrinkfold.masks.frame import SIDES, side_frame
from shrinkfold.masks.profile import load_profile
from shrinkfold.masks.raster import rasterize

from shrinkfold.build import BuildOptions, load_source, resolve_calibration
from shrinkfold.calibration import assign_patterns
from shrinkfold.layout import Layout, layout_from_codes
from shrinkfold.paths import designs_dir


def design_layout(script: Path) -> Layout:
    _, codes = load_source(script, BuildOptions())
    calibration, _ = resolve_calibration(codes, None)
    return layout_from_codes(assign_patterns(codes, calibration, str(script)))


def pillow_mask(
    polys: list[list[NDArray[np.float64]]], shape: tuple[int, int]
) -> NDArray[np.uint8]:
    """Pillow's fill: each polygon's outer ring (first) in 255, then its holes in 0."""
    from PIL import Image, ImageDraw

    img = Image.new("L", (shape[1], shape[0]), 0)
    draw = ImageDraw.Draw(img)
    for rings in polys:
        for k, ring in enumerate(rings):
            draw.polygon([(float(u), float(v)) for u, v in ring], fill=255 if k == 0 else 0)
    return np.asarray(img, dtype=np.uint8)


def ours_mask(polys: list[list[NDArray[np.float64]]], shape: tuple[int, int]) -> NDArray[np.uint8]:
    return rasterize([r for rings in polys for r in rings], shape)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    parser.add_argument("--repeat", type=int, default=10, help="rasterisations per mask")
    args = parser.parse_args(argv)
    profile = load_profile("mipsl_1080p")
    cases = []
    for script in sorted(designs_dir().glob("*.py")):
        layout = design_layout(script)
        for side in SIDES:
            if not layout.resin[side]:
                continue
            frame = side_frame(layout, profile, side)
            rings = [
                [frame.to_pixels(r) for r in poly.rings()]
                for region in layout.resin[side]
                for poly in region.polygons
            ]
            cases.append((f"{script.stem}/{side}", rings, frame.shape, layout.resin_area(side)))
    pitch2 = profile.pitch_mm**2
    ours_ms, pil_ms, ours_err, pil_err = [], [], [], []
    for name, rings, shape, area in cases:
        for fn, times, errors in (
            (ours_mask, ours_ms, ours_err),
            (pillow_mask, pil_ms, pil_err),
        ):
            mask = fn(rings, shape)
            start = time.perf_counter()
            for _ in range(args.repeat):
                fn(rings, shape)
            times.append((time.perf_counter() - start) / args.repeat * 1000)
            errors.append(abs(float(mask.sum(dtype=np.int64)) / 255 * pitch2 - area) / area)
        print(
            f"{name}: {sum(map(len, rings))} rings, ours {ours_ms[-1]:.1f} ms error "
            f"{ours_err[-1]:.2e}; "
            f"Pillow {pil_ms[-1]:.1f} ms error {pil_err[-1]:.2e}",
            file=sys.stderr if args.json else sys.stdout,
        )
    result = {
        "ms_per_mask": round(float(np.mean(ours_ms)), 3),
        "area_error_max": float(max(ours_err)),
        "pillow_ms_per_mask": round(float(np.mean(pil_ms)), 3),
        "pillow_area_error_max": float(max(pil_err)),
    }
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

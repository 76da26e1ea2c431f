"""The paper's calibration coupon sheet: the 12 coupons of Table 2, one per 10 x 10 mm patch.

    +----+    +----+    +----+    +----+        one_axis i..iv   (3 bars, l1 = 0 .. 1.5 mm)
    |    |    ||||||    ||||||    ||||||
    +----+    +----+    +----+    +----+
    +----+    +----+    +----+    +----+        one_axis v, vi, dual_axis i, ii
    ||||||    ||||||    |    |    | -|-|
    +----+    +----+    +----+    +----+
    +----+    +----+    +----+    +----+        dual_axis iii..vi (cross, l2 = 2 .. 5 mm)
    | -+-|    | -+-|    | -+-|    | -+-|
    +----+    +----+    +----+    +----+

Each coupon is its own piece of film, labelled with its Table 2 row and bar width; coupons are one
patch apart (``gap_cells``). By default the bars are printed on the bottom (the coupons fold up)
and the crosses on top (they fold down), so the sheet makes both print jobs. Printing and folding
this sheet, then measuring depth and width with a caliper, is how a user calibrates their own film
(``shrinkfold calibrate``). At another patch size the bar widths follow the calibration's scaling
rule (docs/calibration.md).
"""

from __future__ import annotations

from typing import Literal

from shrinkfold import Design, FilmSettings, Pattern, load_calibration, patch


def build(
    samples: Literal["all", "one_axis", "dual_axis"] = "all",
    per_row: int = 4,
    gap_cells: int = 1,
    patch_size_mm: float = 10.0,
    orientation: Literal["up", "down", "mixed"] = "mixed",
    axis_deg: float = 0.0,
    calibration: str = "default",
) -> Design:
    """The coupon sheet.

    Args:
        samples: which Table 2 rows: both types or one of them.
        per_row: coupons per row of the sheet.
        gap_cells: empty patches between neighbouring coupons.
        patch_size_mm: coupon edge L (mm); Table 2 used 10 mm.
        orientation: ``up`` puts the resin on the bottom, ``down`` on top; ``mixed`` (the
            default) prints the one-axis coupons up and the dual-axis coupons down, so one sheet
            exercises both sides of the printer (the film turned over between the two jobs).
        axis_deg: folding axis of every coupon (deg from +x; dual-axis uses it modulo 90).
        calibration: calibration whose rows the coupons reproduce.
    """
    if per_row < 1 or gap_cells < 0:
        raise ValueError("per_row must be >= 1 and gap_cells >= 0")
    cal = load_calibration(calibration).for_patch_size(patch_size_mm)
    rows = []
    for ptype in ("one_axis", "dual_axis"):
        if samples in ("all", ptype):
            curve = cal.curve(ptype)
            rows += [
                (ptype, s, w, phi)
                for s, w, phi in zip(curve.samples, curve.widths_mm, curve.phis, strict=True)
            ]
    pitch = 1 + gap_cells
    n_rows = (len(rows) + per_row - 1) // per_row
    patches = []
    for k, (ptype, sample, width, phi) in enumerate(rows):
        r, c = divmod(k, per_row)
        kind = "bars" if ptype == "one_axis" else "cross"
        facing = orientation if orientation != "mixed" else "up" if ptype == "one_axis" else "down"
        side = "bottom" if facing == "up" else "top"
        pattern = Pattern(kind, side, round(width, 3)) if width > 0 else Pattern()
        axis = axis_deg % 180.0 if ptype == "one_axis" else axis_deg % 90.0
        patches.append(
            patch(
                (n_rows - 1 - r) * pitch,
                c * pitch,
                ptype,
                axis_deg=axis,
                phi=round(phi, 4),
                orientation=facing,
                pattern=pattern,
                label=f"{'1' if ptype == 'one_axis' else '2'}-{sample} {width:g} mm",
            )
        )
    return Design(
        name="coupons",
        patches=patches,
        patch_size_mm=patch_size_mm,
        film=FilmSettings(cal.film_thickness_mm, cal.resin_thickness_mm),
        notes=f"Table 2 coupons ({samples}) at {patch_size_mm:g} mm",
    )

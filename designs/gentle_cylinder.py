"""A gentle cylinder, radius 12 mm with its axis at 30 deg: between bare film and Table 2.

A 10 mm patch rolled to 12 mm reads a one-axis caliper phi of about 0.145: the paper's three
bars would be 0.27 mm wide, under the 0.5 mm MIP-SL minimum. The pattern lookup
(docs/patterns.md) prints it with fewer, shorter or dashed bars of 0.5 mm and more. The axis at
30 deg makes the grid clip the rim patches of the rotated strip.

Same geometry as ``cylinder.py``, only the defaults differ.

``shrinkfold build designs/gentle_cylinder.py --optimize --tolerance-mm 0.48`` folds it within
issue 7's targets (max 0.459, mean 0.075 mm against 0.48 and 0.12: 2 % and 0.5 % of the
diameter); the closed loop does it from a cut stretched along the axis by the ratio of the
calibration's R to the simulator's (docs/inverse-design.md, session 17).
"""

from __future__ import annotations

from pathlib import Path

from shrinkfold import Design
from shrinkfold.design import script_build_function


def build(
    radius_mm: float = 12.0,
    axis_deg: float = 30.0,
    length_mm: float = 39.9,
    width_mm: float = 29.9,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 0.5,
) -> Design:
    """The gentle cylinder.

    Args:
        radius_mm: radius r of the folded cylinder (target, mm).
        axis_deg: direction of the cylinder's axis in the xy-plane (deg from +x).
        length_mm: extent along the axis on the cut film (mm).
        width_mm: extent across the axis on the cut film (mm).
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    cylinder = script_build_function(Path(__file__).with_name("cylinder.py"))
    design: Design = cylinder(
        radius_mm=radius_mm,
        axis_deg=axis_deg,
        length_mm=length_mm,
        width_mm=width_mm,
        patch_size_mm=patch_size_mm,
        spacing_mm=spacing_mm,
    )
    return Design(
        name="gentle_cylinder",
        patch_size_mm=design.patch_size_mm,
        film=design.film,
        target=design.target,
        notes=f"gentle {design.notes}",
    )

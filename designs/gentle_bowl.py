"""A gentle bowl, diameter 50 mm and depth 8 mm: the curvature Table 2 cannot print (issue 7).

The sphere's radius is (25^2 + 8^2) / 16 = 43.1 mm, so a 10 mm patch reads a dual-axis caliper
phi of about 0.062: below the 0.5 mm cross of Table 2 (0.077), above the bare film (0.044). The
pattern lookup (docs/patterns.md) prints it with short-armed crosses or island arrays whose
every feature is >= 0.5 mm. The cut film is about 51.5 mm across (a 6 x 6 grid of 10 mm
patches, the rim ones clipped by the circle), inside the default printer's 96 x 54 mm field;
a larger bowl needs ``--printer mipsl_4k``.

Same geometry as ``bowl.py`` (a spherical cap over a disk), only the defaults differ.
"""

from __future__ import annotations

from pathlib import Path

from shrinkfold import Design
from shrinkfold.design import script_build_function


def build(
    diameter_mm: float = 50.0,
    depth_mm: float = 8.0,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 1.0,
) -> Design:
    """The gentle bowl.

    Args:
        diameter_mm: rim diameter D of the cap, seen from above (mm).
        depth_mm: depth h from the rim to the bottom (mm), less than D / 2.
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    bowl = script_build_function(Path(__file__).with_name("bowl.py"))
    design: Design = bowl(
        diameter_mm=diameter_mm,
        depth_mm=depth_mm,
        patch_size_mm=patch_size_mm,
        spacing_mm=spacing_mm,
    )
    return Design(
        name="gentle_bowl",
        patch_size_mm=design.patch_size_mm,
        film=design.film,
        target=design.target,
        notes=f"gentle {design.notes}",
    )

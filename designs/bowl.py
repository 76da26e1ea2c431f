"""A bowl: a spherical cap folded from one piece of film (the paper's Fig. 18 kind).

         . - ~ ~ ~ - .                 top view: a disk of diameter D (the cut film is D / R
     .'                 '.             across, R the film's shrink), covered by 10 mm patches,
    /   +---+---+---+     \\            every one dual-axis "up" (resin crosses on the bottom)
   |    | + | + | + |      |
   |    +---+---+---+      |           side view:   \\_________/   depth h
    \\   | + | + | + |     /                          sphere radius (D^2/4 + h^2) / (2 h)
     '. +---+---+---+   .'
         ' - ~ ~ ~ - '

Defaults: D = 27 mm, h = 5 mm, so the sphere's radius is 20.73 mm and every 10 mm patch reads a
dual-axis caliper phi of about 0.115 (Table 2 rows ii-iii: crosses about 2 mm wide), inside the
calibrated and printable range (0.077-0.192 at 10 mm patches). The cut film is then 29.6 mm
across: a 3 x 3 grid whose rim patches keep a good share of film (a rim that just crosses into
a fourth row leaves resin slivers that fail the 0.5 mm rule). Flattening stretch: max 7.0 %,
mean 3.2 %. A much flatter bowl falls under the printable cross width at 10 mm patches; a much
deeper one stretches the flattening beyond its tolerance (docs/surface.md).
"""

from __future__ import annotations

import numpy as np

from shrinkfold import Design, FilmSettings
from shrinkfold.surface.analytic import HeightField, disk


def build(
    diameter_mm: float = 27.0,
    depth_mm: float = 5.0,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 0.8,
) -> Design:
    """The bowl.

    Args:
        diameter_mm: rim diameter D of the cap, seen from above (mm).
        depth_mm: depth h from the rim to the bottom (mm), less than D / 2.
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    a = diameter_mm / 2.0
    if not 0.0 < depth_mm < a:
        raise ValueError(f"depth_mm must be in (0, diameter_mm / 2 = {a:g})")
    rho = (a * a + depth_mm * depth_mm) / (2.0 * depth_mm)

    def z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return rho - np.sqrt(np.maximum(rho * rho - x * x - y * y, 0.0))

    return Design(
        name="bowl",
        patch_size_mm=patch_size_mm,
        film=FilmSettings(),
        target=HeightField(z, disk(a), spacing_mm),
        notes=f"spherical cap D {diameter_mm:g} mm, depth {depth_mm:g} mm, radius {rho:.2f} mm",
    )

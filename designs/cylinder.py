"""A cylinder strip: one piece of film rolled about one axis (the paper's one-axis fold, Table 1).

    top view (cut film, axis at axis_deg from +x)       side view across the axis:
    +-------+-------+-------+
    |  | | |  | | |  | | |  |   bars across the axis     \\           /
    +-------+-------+-------+   on the bottom side        \\_________/   radius r, centre of
    |  | | |  | | |  | | |  |   (every patch one-axis                   curvature above: "up"
    +-------+-------+-------+    "up", axis = axis_deg)
    <------ length_mm ------>   width_mm across

Defaults: radius r = 6 mm, axis along +x (0 deg), a 30 x 20 mm cut film (3 x 2 patches of
10 mm). A 10 mm coupon rolled to 6 mm reads a caliper phi of about 0.26 (thickness included),
the middle of the printable one-axis range at 10 mm patches (0.226-0.313, bars >= 0.5 mm: radii
of about 5-7 mm); r = 12 mm (phi about 0.145) is described by ``shrinkfold codes`` but its bars
would be under 0.5 mm, so ``build`` fails its min_feature check. The extents are whole patches
on the cut film, so no patch is clipped into a sliver; a cylinder is developable, so the
flattening is isometric (distortion well under 1 %). The 20 mm width rolls to an arc of
20 R / r = 3.2 rad, a half tube. At another axis angle the outline is a rotated rectangle and
the grid clips its rim patches; whether their slivers print is for the checks to say.
"""

from __future__ import annotations

import math

import numpy as np

from shrinkfold import Design, FilmSettings, load_calibration
from shrinkfold.surface.analytic import ParametricSurface


def build(
    radius_mm: float = 6.0,
    axis_deg: float = 0.0,
    length_mm: float = 29.9,
    width_mm: float = 19.9,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 0.5,
) -> Design:
    """The cylinder strip.

    Args:
        radius_mm: radius r of the folded cylinder (target, mm).
        axis_deg: direction of the cylinder's axis in the xy-plane (deg from +x).
        length_mm: extent along the axis on the cut film (mm; the target is R times it).
        width_mm: extent across the axis on the cut film (mm; the arc on the target is R times
            it, at most 2 pi r).
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    R = load_calibration().shrink_ratio
    half = R * width_mm / (2.0 * radius_mm)
    if not radius_mm > 0 or not 0 < half < math.pi:
        raise ValueError("radius_mm must be > 0 and width_mm less than 2 pi radius_mm / R")
    a = math.radians(axis_deg)
    ax = np.array([math.cos(a), math.sin(a), 0.0])
    across = np.array([-math.sin(a), math.cos(a), 0.0])
    up = np.array([0.0, 0.0, 1.0])

    def f(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = (
            u[:, None] * ax
            + (radius_mm * np.sin(v))[:, None] * across
            + (radius_mm * (1.0 - np.cos(v)))[:, None] * up
        )
        return p[:, 0], p[:, 1], p[:, 2]

    if not spacing_mm > 0:
        raise ValueError(f"spacing_mm is {spacing_mm:g}, must be > 0")
    n_u = max(2, math.ceil(R * length_mm / spacing_mm) + 1)
    n_v = max(2, math.ceil(R * width_mm / spacing_mm) + 1)
    return Design(
        name="cylinder",
        patch_size_mm=patch_size_mm,
        film=FilmSettings(),
        target=ParametricSurface(
            f, (-R * length_mm / 2, R * length_mm / 2), (-half, half), n_u, n_v
        ),
        notes=f"cylinder r {radius_mm:g} mm, axis {axis_deg:g} deg, film {length_mm:g} x "
        f"{width_mm:g} mm",
    )

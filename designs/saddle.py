"""A saddle strip: rolled strongly one way, bent gently the other (negative Gaussian curvature).

    top view (cut film)                    across x (the fold):      along x (ignored bend):
    +-------+-------+-------+
    | | | | | | | | | | | | |  bars on      \\           /             ___________
    +-------+-------+-------+  the bottom     \\_________/             /           \\
    | | | | | | | | | | | | |  (one-axis      radius r_fold, up        radius r_opposite, down
    +-------+-------+-------+   "up", axis 0)
    <------ length_mm ------>

No code bends a patch both ways (paper Table 1), so every patch gets the dominant one-axis code
and ``check.json`` carries a ``saddle`` warning per patch with the depth of the ignored bend as
its expected error (a warning, not a failed check).

Defaults: r_fold = 6 mm across the strip (caliper phi about 0.26, the middle of the printable
one-axis range 0.226-0.313 at 10 mm patches) and r_opposite = 60 mm along it (over a 10 mm
coupon a 0.2 mm bend the other way: above the 0.044 flat threshold, so it is reported), on a
29.0 x 19.9 mm cut film (3 x 2 patches of 10 mm: the doubly curved strip flattens about 3 %
longer than its parameter length, to 29.8 mm, so a 29.9 mm length would open a fourth column of
slivers). The middle patches get the ``saddle`` warning (about 0.2 mm); the end patches read
the opposite bend below the flat threshold. A symmetric saddle (the same radius both ways) at a
printable radius of about 6 mm cannot be flattened within the 12 % stretch tolerance beyond
about one patch, and its ignored bend would be as large as the code; the gentle opposite bend
keeps the Gaussian curvature at -1/360 mm^-2 (the default bowl's is +1/430) and the flattening
well inside its tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from shrinkfold import Design, FilmSettings, load_calibration
from shrinkfold.surface.analytic import ParametricSurface


def build(
    fold_radius_mm: float = 6.0,
    opposite_radius_mm: float = 60.0,
    length_mm: float = 29.0,
    width_mm: float = 19.9,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 0.5,
) -> Design:
    """The saddle strip (fold axis along +x).

    Args:
        fold_radius_mm: radius of the strong bend across the strip (target, mm; centre above).
        opposite_radius_mm: radius of the gentle opposite bend along the strip (mm; centre below).
        length_mm: extent along x on the cut film (mm; the target is about R times it).
        width_mm: extent across on the cut film (mm; the arc on the target is R times it).
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    R = load_calibration().shrink_ratio
    half = R * width_mm / (2.0 * fold_radius_mm)
    if not fold_radius_mm > 0 or not opposite_radius_mm > 0 or not 0 < half < math.pi:
        raise ValueError("radii must be > 0 and width_mm less than 2 pi fold_radius_mm / R")
    r1, r2 = fold_radius_mm, opposite_radius_mm

    def f(u: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return u, r1 * np.sin(t), r1 * (1.0 - np.cos(t)) - u * u / (2.0 * r2)

    if not spacing_mm > 0:
        raise ValueError(f"spacing_mm is {spacing_mm:g}, must be > 0")
    n_u = max(2, math.ceil(R * length_mm / spacing_mm) + 1)
    n_v = max(2, math.ceil(R * width_mm / spacing_mm) + 1)
    return Design(
        name="saddle",
        patch_size_mm=patch_size_mm,
        film=FilmSettings(),
        target=ParametricSurface(
            f, (-R * length_mm / 2, R * length_mm / 2), (-half, half), n_u, n_v
        ),
        notes=f"saddle strip: r {r1:g} mm up across, {r2:g} mm down along, film "
        f"{length_mm:g} x {width_mm:g} mm",
    )

"""Registration holes: small round holes cut in the film to align it on the printer, and again
after it is turned over for the second side.

They are holes in the film, never resin (resin would change the fold). Three holes, near three
corners of the film's bounding box (lower-left, lower-right, upper-left): an L that is not
symmetric under the turn-over, so a film laid the wrong way round shows it. Each hole keeps the
0.5 mm MIP-SL clearance from the film's edge and from the resin of both sides.
"""

from __future__ import annotations

import dataclasses
from typing import Final

import manifold3d as mf
import numpy as np
from numpy.typing import NDArray

from shrinkfold.layout import Layout, RegistrationHole, cross_section
from shrinkfold.rules import MIN_FEATURE_MM

#: Hole diameter, mm, and the smaller ones tried where the film has no room for it.
HOLE_DIAMETER_MM: Final = 1.0
FALLBACK_DIAMETERS_MM: Final = (1.0, 0.8, 0.6)
#: Clearance from the film's edge and from resin, mm.
CLEARANCE_MM: Final = MIN_FEATURE_MM
#: Minimum centre distance between two holes, in diameters.
MIN_SPACING: Final = 3.0


def _inside(point: NDArray[np.float64], rings: list[NDArray[np.float64]]) -> bool:
    """Even-odd test of one (2,) point against closed (n, 2) rings."""
    x, y = point
    crossings = 0
    for r in rings:
        a, b = r, np.roll(r, -1, axis=0)
        straddle = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        crossings += int(np.count_nonzero(straddle & (xs > x)))
    return crossings % 2 == 1


def _closest(point: NDArray[np.float64], rings: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """The point of the region bounded by ``rings`` closest to ``point`` (mm)."""
    if _inside(point, rings):
        return point
    a = np.concatenate(rings)
    b = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    d = b - a
    t = np.clip(((point - a) * d).sum(1) / np.maximum((d * d).sum(1), 1e-300), 0.0, 1.0)
    q = a + t[:, None] * d
    return np.asarray(q[int(np.argmin(((q - point) ** 2).sum(1)))], dtype=np.float64)


def allowed_centres(layout: Layout, diameter_mm: float = HOLE_DIAMETER_MM) -> mf.CrossSection:
    """Where a hole centre may lie: inside the film by radius + clearance, as far from resin."""
    reach = 0.5 * diameter_mm + CLEARANCE_MM
    film = cross_section(layout.pieces).offset(-reach, mf.JoinType.Round)
    resin = cross_section(p for side in layout.resin.values() for r in side for p in r.polygons)
    if not resin.is_empty():
        film = film - resin.offset(reach, mf.JoinType.Round)
    return film


def registration_holes(
    layout: Layout, diameter_mm: float = HOLE_DIAMETER_MM
) -> tuple[RegistrationHole, ...]:
    """Up to three holes near the lower-left, lower-right and upper-left corners (mm).

    A corner whose nearest allowed point is closer than ``MIN_SPACING`` diameters to a hole
    already placed gets none; a film with no room for a hole gets none.
    """
    region = allowed_centres(layout, diameter_mm)
    if region.is_empty():
        return ()
    rings = [np.asarray(r, dtype=np.float64) for r in region.to_polygons()]
    x0, y0, x1, y1 = layout.bounds()
    holes: list[RegistrationHole] = []
    for corner in ((x0, y0), (x1, y0), (x0, y1)):
        c = _closest(np.asarray(corner, dtype=np.float64), rings)
        if any(np.hypot(c[0] - h.x, c[1] - h.y) < MIN_SPACING * diameter_mm for h in holes):
            continue
        holes.append(RegistrationHole(round(float(c[0]), 4), round(float(c[1]), 4), diameter_mm))
    return tuple(holes)


def best_registration(layout: Layout) -> tuple[RegistrationHole, ...]:
    """Three holes of the largest diameter of :data:`FALLBACK_DIAMETERS_MM` that fits them (or
    the most holes any of them allows; none on a film without room)."""
    best: tuple[RegistrationHole, ...] = ()
    for d in FALLBACK_DIAMETERS_MM:
        holes = registration_holes(layout, d)
        if len(holes) == 3:
            return holes
        if len(holes) > len(best):
            best = holes
    return best


def with_registration(layout: Layout) -> Layout:
    """``layout`` with its registration holes (``Layout.registration``) filled in.

    The film pieces are left as they are: the holes are listed separately, as circles, and
    drawn into ``outline.svg`` / ``outline.dxf`` for the cutter.
    """
    return dataclasses.replace(layout, registration=best_registration(layout))

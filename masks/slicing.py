"""Slice the CAD resin solids of one side at the mid-height of every printed layer.

The resin bodies built by :func:`shrinkfold.cad.sheet.build_sheet` are meshed (vertices merged,
FACTS) and cut by manifold3d at z levels ordered from the film outward: layer 0 touches the film
(top resin grows up from z = t, bottom resin down from z = 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import manifold3d as mf
import numpy as np
from numpy.typing import NDArray
from shrinkfold.masks.frame import PrintSide
from shrinkfold.masks.profile import PrinterProfile

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import Layout


@dataclass(frozen=True)
class LayerSlice:
    """One printed layer of a side.

    Attributes:
        index: 0 = the layer touching the film.
        z_mm: the cutting height in the layout frame (the layer's mid-height), mm.
        rings: closed rings in layout mm, (n, 2) float64 each; outer rings counter-clockwise,
            holes clockwise (manifold3d's convention).
        area_mm2: the polygon area of the slice, mm^2.
    """

    index: int
    z_mm: float
    rings: tuple[NDArray[np.float64], ...]
    area_mm2: float


def layer_levels(layout: Layout, side: PrintSide, profile: PrinterProfile) -> NDArray[np.float64]:
    """(n,) mid-heights of a side's printed layers in the layout frame, from the film outward, mm.

    Raises:
        ShrinkfoldError: the layer height does not divide the side's resin thickness.
    """
    lo, hi = layout.z[side]
    n = profile.layer_count(hi - lo, f"the {side} resin")
    h = (hi - lo) / n
    offsets = (np.arange(n, dtype=np.float64) + 0.5) * h
    return lo + offsets if side == "top" else hi - offsets


def body_manifold(body: object) -> mf.Manifold:
    """A build123d body -> manifold3d solid (tessellated, vertices merged).

    Raises:
        ShrinkfoldError: the body is not a closed manifold.
    """
    from shrinkfold.cad.manifold_check import merged_mesh, to_manifold

    V, F = merged_mesh(body)
    solid = to_manifold(V, F)
    if solid.status() != mf.Error.NoError:
        raise ShrinkfoldError(f"resin body: not a closed manifold ({solid.status().name})")
    return solid


def slice_solid(
    solid: mf.Manifold, levels: Sequence[float] | NDArray[np.float64]
) -> list[LayerSlice]:
    """Cut ``solid`` at each z of ``levels`` (mm) -> one :class:`LayerSlice` each."""
    out = []
    for i, z in enumerate(levels):
        cs = solid.slice(float(z))
        rings = tuple(np.asarray(r, dtype=np.float64) for r in cs.to_polygons())
        out.append(LayerSlice(i, float(z), rings, float(cs.area())))
    return out


def slice_side(
    body: object, layout: Layout, side: PrintSide, profile: PrinterProfile
) -> list[LayerSlice]:
    """The layers of one side's resin body (a build123d compound), layer 0 at the film."""
    return slice_solid(body_manifold(body), layer_levels(layout, side, profile))

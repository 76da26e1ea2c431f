"""Parametric build123d parts of a self-folding sheet: the film and each pattern family of a patch
(solid or dashed bars, a cross, an island array; docs/patterns.md).

Each part is built from the same polygon functions the 2D layout uses
(:func:`shrinkfold.layout.pattern_local`), so a feature placed at a patch and the layout's resin
region of that patch are the same shape. Parts lie in their own frame: the film in the CONTRACT
frame, a pattern centred on the origin with its folding axis at ``axis_deg`` from +x; ``z`` from 0
to the thickness. ``rotation``/``align``/``mode`` behave as for any build123d part.
"""

from __future__ import annotations

from collections.abc import Sequence

import build123d as bd
import numpy as np

from shrinkfold.codes import Patch, Pattern, validate_pattern
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import Polygon, patch_pattern, polygons_of


def _wire(ring: np.ndarray, z: float) -> bd.Wire:
    return bd.Wire.make_polygon([bd.Vector(float(x), float(y), z) for x, y in ring], close=True)


def prism(polygons: Sequence[Polygon], z0: float, thickness: float) -> list[bd.Solid]:
    """Extrude polygons with holes from ``z0`` by ``thickness`` (mm): one solid per polygon."""
    if thickness <= 0:
        raise ShrinkfoldError(f"CAD: thickness {thickness:g} mm must be > 0")
    solids = []
    for poly in polygons:
        face = bd.Face(_wire(poly.outer, z0), [_wire(h, z0) for h in poly.holes])
        solids.append(bd.Solid.extrude(face, (0, 0, thickness)))
    return solids


def _pattern_part(
    pattern: Pattern, patch_size: float, axis_deg: float, thickness: float
) -> bd.Part:
    # the layout's own function, on a patch at the origin: the same shape, tips dropped alike
    patch = Patch(0, 0, (0.0, 0.0), "one_axis", axis_deg, 0.0, "up", pattern=pattern)
    cs = patch_pattern(patch, patch_size)
    return bd.Part(bd.Compound(prism(polygons_of(cs), 0.0, thickness)).wrapped)


class FilmSheet(bd.BasePartObject):
    """The polystyrene film: outline pieces extruded by the film thickness.

    Args:
        pieces: film pieces, outer ring counter-clockwise, holes clockwise (mm).
        thickness: film thickness in mm. Defaults to 0.3.
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None (CONTRACT frame).
        mode: combine mode. Defaults to Mode.ADD.
    """

    def __init__(
        self,
        pieces: Sequence[Polygon],
        thickness: float = 0.3,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        self.thickness = thickness
        part = bd.Part(bd.Compound(prism(pieces, 0.0, thickness)).wrapped)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


class ParallelBars(bd.BasePartObject):
    """A one-axis patch's constraint: ``count`` parallel bars perpendicular to the folding axis.

    The bars are centred at u = (i + 0.5)/count * L - L/2 along the axis and run through the
    patch (or ``length`` long), clipped to the L x L square centred on the origin (CONTRACT).

    Args:
        patch_size: patch edge L in mm.
        bar_width: bar width l1 in mm.
        axis_deg: folding axis, degrees from +x. Defaults to 0.
        count: number of bars. Defaults to 3 (the paper's choice, Sec. 3.3).
        thickness: resin layer thickness in mm. Defaults to 0.1.
        length: bar length in mm. Defaults to None (through the whole patch).
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None.
        mode: combine mode. Defaults to Mode.ADD.
    """

    def __init__(
        self,
        patch_size: float,
        bar_width: float,
        axis_deg: float = 0.0,
        count: int = 3,
        thickness: float = 0.1,
        length: float | None = None,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        pattern = Pattern("bars", "top", bar_width, count=count, length_mm=length)
        part = _pattern_part(pattern, patch_size, axis_deg, thickness)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


class Cross(bd.BasePartObject):
    """A dual-axis patch's constraint: a cross with arms along the axis and its perpendicular.

    Args:
        patch_size: patch edge L in mm.
        bar_width: arm width l2 in mm.
        axis_deg: first folding axis, degrees from +x. Defaults to 0.
        thickness: resin layer thickness in mm. Defaults to 0.1.
        arm_length: arm length in mm. Defaults to None (L - 1 mm, CONTRACT).
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None.
        mode: combine mode. Defaults to Mode.ADD.
    """

    def __init__(
        self,
        patch_size: float,
        bar_width: float,
        axis_deg: float = 0.0,
        thickness: float = 0.1,
        arm_length: float | None = None,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        pattern = Pattern("cross", "top", bar_width, arm_length_mm=arm_length)
        part = _pattern_part(pattern, patch_size, axis_deg, thickness)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


class DashedBars(bd.BasePartObject):
    """A one-axis patch's dashed bars: ``count`` bars perpendicular to the axis, each cut into
    dashes of ``dash`` separated by ``gap``, a dash at the patch centre.

    Only whole dashes are kept: those within ``length`` (at most L - 1 mm) and wholly inside the
    L x L square (docs/patterns.md), so no dash is cut into a sliver.

    Args:
        patch_size: patch edge L in mm.
        bar_width: bar width in mm.
        dash: dash length along the bar in mm (>= 0.5).
        gap: gap between dashes in mm (>= 0.5).
        axis_deg: folding axis, degrees from +x. Defaults to 0.
        count: number of bars, 1-3. Defaults to 3.
        thickness: resin layer thickness in mm. Defaults to 0.1.
        length: the bars' length in mm. Defaults to None (L - 1 mm).
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None.
        mode: combine mode. Defaults to Mode.ADD.

    Raises:
        ShrinkfoldError: parameters outside the family's rules (the reader's message).
    """

    def __init__(
        self,
        patch_size: float,
        bar_width: float,
        dash: float,
        gap: float,
        axis_deg: float = 0.0,
        count: int = 3,
        thickness: float = 0.1,
        length: float | None = None,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        pattern = Pattern(
            "bars",
            "top",
            bar_width,
            count=count,
            length_mm=length,
            params={"dash_mm": dash, "gap_mm": gap},
        )
        part = _validated_part(pattern, patch_size, axis_deg, thickness)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


class IslandArray(bd.BasePartObject):
    """A dual-axis patch's island array: square islands of edge ``edge`` on a square grid of
    ``pitch``, one at the patch centre, the grid square to the patch (it does not turn with the
    axis: the array is isotropic).

    Args:
        patch_size: patch edge L in mm.
        edge: island edge in mm.
        pitch: grid pitch (centre to centre) in mm; at least ``edge`` + 0.5.
        count: islands per row, odd. Defaults to None (as many as fit within L - 1 mm).
        thickness: resin layer thickness in mm. Defaults to 0.1.
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None.
        mode: combine mode. Defaults to Mode.ADD.

    Raises:
        ShrinkfoldError: parameters outside the family's rules (the reader's message).
    """

    def __init__(
        self,
        patch_size: float,
        edge: float,
        pitch: float,
        count: int | None = None,
        thickness: float = 0.1,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        params: dict[str, float | int] = {"pitch_mm": pitch}
        if count is not None:
            params["count"] = count
        pattern = Pattern("dots", "top", edge, params=params)
        part = _validated_part(pattern, patch_size, 0.0, thickness)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


class Lines(bd.BasePartObject):
    """A one-axis patch's lines: bars of ``bar_width`` every ``pitch`` across the axis, through
    the patch and stopping 0.3 mm inside it, shifted by ``phase`` along the axis (the shift that
    makes neighbouring patches' lines run on: :func:`shrinkfold.layout.patch_line_phase`).

    Args:
        patch_size: patch edge L in mm.
        bar_width: line width in mm.
        pitch: line spacing in mm (>= bar_width + 0.5).
        phase: shift along the axis in mm. Defaults to 0 (a line through the patch centre).
        axis_deg: folding axis, degrees from +x. Defaults to 0.
        thickness: resin layer thickness in mm. Defaults to 0.1.
        rotation: angles to rotate about the axes. Defaults to (0, 0, 0).
        align: align min, center, or max of the part. Defaults to None.
        mode: combine mode. Defaults to Mode.ADD.

    Raises:
        ShrinkfoldError: parameters outside the family's rules (the reader's message).
    """

    def __init__(
        self,
        patch_size: float,
        bar_width: float,
        pitch: float,
        phase: float = 0.0,
        axis_deg: float = 0.0,
        thickness: float = 0.1,
        rotation: bd.RotationLike = (0, 0, 0),
        align: bd.Align | tuple[bd.Align, bd.Align, bd.Align] | None = None,
        mode: bd.Mode = bd.Mode.ADD,
    ):
        params = {"line_pitch_mm": pitch, "offset_mm": [phase, 0.0]}
        pattern = Pattern("bars", "top", bar_width, count=1, params=params)
        part = _validated_part(pattern, patch_size, axis_deg, thickness)
        super().__init__(part=part, rotation=rotation, align=align, mode=mode)


def _validated_part(
    pattern: Pattern, patch_size: float, axis_deg: float, thickness: float
) -> bd.Part:
    """:func:`_pattern_part` of ``pattern`` once it keeps the family rules of
    :func:`shrinkfold.codes.validate_pattern` (else a one-line error)."""
    try:
        validate_pattern(pattern, patch_size)
    except ValueError as exc:
        raise ShrinkfoldError(f"CAD {pattern.kind}: {exc}") from None
    return _pattern_part(pattern, patch_size, axis_deg, thickness)

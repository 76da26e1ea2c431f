"""The projector frame: layout millimetres -> mask pixel coordinates of one printed side.

CONTRACT: the part (the film's bounding box) is centred in the field; image row 0 is the +y edge
and column 0 the -x edge as seen looking down on the side being printed. The bottom side is
printed after the film is turned over about its y axis, so its images are mirrored in x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from shrinkfold.masks.profile import PrinterProfile, larger_field_hint

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import Layout, field_overshoot

PrintSide = Literal["top", "bottom"]
SIDES: tuple[PrintSide, ...] = ("top", "bottom")


@dataclass(frozen=True)
class Frame:
    """Where a side's layout lands on the display.

    Attributes:
        center_mm: (x, y) layout point shown at the centre of the field, mm.
        pitch_mm: pixel size on the film, mm.
        pixels: (columns, rows) of the display.
        mirror_x: True for the bottom side (the film turned over about y).
    """

    center_mm: tuple[float, float]
    pitch_mm: float
    pixels: tuple[int, int]
    mirror_x: bool

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of a mask image."""
        return (self.pixels[1], self.pixels[0])

    def to_pixels(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 2) layout points, mm -> (n, 2) pixel coordinates (u = column, v = row), px."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        sx = -1.0 if self.mirror_x else 1.0
        u = 0.5 * self.pixels[0] + sx * (xy[:, 0] - self.center_mm[0]) / self.pitch_mm
        v = 0.5 * self.pixels[1] - (xy[:, 1] - self.center_mm[1]) / self.pitch_mm
        return np.column_stack([u, v])

    def to_field_mm(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 2) layout points -> (n, 2) mm from the field centre, x right, y up, as seen
        looking down on the side being printed."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        sx = -1.0 if self.mirror_x else 1.0
        return np.column_stack([sx * (xy[:, 0] - self.center_mm[0]), xy[:, 1] - self.center_mm[1]])


def side_frame(layout: Layout, profile: PrinterProfile, side: PrintSide) -> Frame:
    """The frame of ``side``: the film's bounding box centred in ``profile``'s field.

    Raises:
        ShrinkfoldError: the part does not fit the field (the overshoot in mm).
    """
    x0, y0, x1, y1 = layout.bounds()
    w, h = x1 - x0, y1 - y0
    fw, fh = profile.field_mm
    overshoot = field_overshoot((w, h), profile.field_mm)
    if overshoot is not None:
        hint = larger_field_hint((w, h), profile.name)
        raise ShrinkfoldError(
            f"printer {profile.name}: the part is {w:.2f} x {h:.2f} mm, the field {fw:g} x "
            f"{fh:g} mm: {overshoot}{hint}"
        )
    return Frame(
        center_mm=(0.5 * (x0 + x1), 0.5 * (y0 + y1)),
        pitch_mm=profile.pitch_mm,
        pixels=(profile.display_pixels_x, profile.display_pixels_y),
        mirror_x=side == "bottom",
    )

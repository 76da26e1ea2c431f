"""{{name}}: a rectangular sheet of patches with one folding code (edit me).

    +---+---+---+
    | | | | | | |   rows x cols one-axis patches, bars perpendicular to the axis
    +---+---+---+

Build it with ``shrinkfold build {{name}}.py``; change a parameter with ``--set phi=0.25``.
"""

from __future__ import annotations

from typing import Literal

from shrinkfold import Design, patch


def build(
    rows: int = 2,
    cols: int = 3,
    patch_size_mm: float = 10.0,
    phi: float = 0.25,
    axis_deg: float = 90.0,
    orientation: Literal["up", "down"] = "up",
) -> Design:
    """A rows x cols grid of one-axis patches, all with the same code."""
    patches = [
        patch(r, c, "one_axis", axis_deg=axis_deg, phi=phi, orientation=orientation)
        for r in range(rows)
        for c in range(cols)
    ]
    return Design(name="{{name}}", patches=patches, patch_size_mm=patch_size_mm)

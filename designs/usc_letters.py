"""The paper's "USC" letters (Fig. 19): each letter a chain of one-axis strips that curl along
their length.

    ###   ###   ###  ###   ###
    # #   #     #         <- 3 x 5 patch font, strokes one patch wide
    # #   ###   #
    # #     #   #
    ###   ###   ###

Vertical strokes fold about x (bars along y, axis 0 deg), horizontal strokes about y (axis 90 deg);
bars of a stroke run on from patch to patch. 8 mm patches keep the three letters inside the
1080p projector's 96 x 54 mm field.
"""

from __future__ import annotations

from typing import Literal

from shrinkfold import Design, patch

#: Each letter: rows from the top, "|" vertical stroke, "-" horizontal stroke, "." no film.
FONT = {
    "U": ["|.|", "|.|", "|.|", "|.|", "|-|"],
    "S": ["---", "|..", "---", "..|", "---"],
    "C": ["|--", "|..", "|..", "|..", "|--"],
}


def build(
    text: str = "USC",
    patch_size_mm: float = 8.0,
    phi: float = 0.21,
    orientation: Literal["up", "down"] = "up",
    gap_cells: int = 1,
) -> Design:
    """The letters as one-axis strips.

    Args:
        text: letters to draw (from U, S, C).
        patch_size_mm: stroke width = patch edge L (mm).
        phi: caliper curvature of every strip patch.
        orientation: curl toward +z (``up``) or -z.
        gap_cells: empty patches between letters.
    """
    unknown = sorted(set(text) - set(FONT))
    if unknown or not text:
        raise ValueError(f"letters {unknown or text!r} not in the font ({''.join(FONT)})")
    patches = []
    col0 = 0
    for letter in text:
        glyph = FONT[letter]
        for r, line in enumerate(glyph):
            for c, mark in enumerate(line):
                if mark == ".":
                    continue
                patches.append(
                    patch(
                        len(glyph) - 1 - r,
                        col0 + c,
                        "one_axis",
                        axis_deg=0.0 if mark == "|" else 90.0,
                        phi=phi,
                        orientation=orientation,
                    )
                )
        col0 += len(glyph[0]) + gap_cells
    return Design(name="usc_letters", patches=patches, patch_size_mm=patch_size_mm)

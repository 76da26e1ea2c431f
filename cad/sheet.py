"""The sheet assembly: layout -> three named bodies (film, resin_top, resin_bottom), STEP and STL.

Each side's resin is the union of its patches' regions, so bars that run on from one patch into
the next become one solid (two solids sharing a face would not be a manifold).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import build123d as bd
from shrinkfold.cad.features import prism

from shrinkfold.layout import Layout, cross_section, polygons_of

#: Body colours in the STEP (the paper's figures: grey film, yellow resin).
COLORS = {
    "film": (0.75, 0.75, 0.78),
    "resin_top": (0.95, 0.78, 0.15),
    "resin_bottom": (0.9, 0.55, 0.1),
}
BODY_Z = {"film": "film", "resin_top": "top", "resin_bottom": "bottom"}
#: STL tessellation tolerance, mm (the bodies are prisms: exact at any tolerance).
STL_TOLERANCE_MM = 1e-3


@dataclass(frozen=True)
class SheetBodies:
    """The named bodies of a flat sheet; a side without resin has no body (None)."""

    film: bd.Compound
    resin_top: bd.Compound | None
    resin_bottom: bd.Compound | None

    def items(self) -> list[tuple[str, bd.Compound]]:
        named = [
            ("film", self.film),
            ("resin_top", self.resin_top),
            ("resin_bottom", self.resin_bottom),
        ]
        return [(n, b) for n, b in named if b is not None]


def _body(name: str, solids: list[bd.Solid]) -> bd.Compound:
    body = bd.Compound(solids, label=name, color=bd.Color(*COLORS[name]))
    return body


def build_sheet(layout: Layout) -> SheetBodies:
    """The CAD bodies of a layout, in the CONTRACT frame (film z in [0, t])."""
    z0, z1 = layout.z["film"]
    film = _body("film", prism(layout.film_polygons(), z0, z1 - z0))
    sides: dict[str, bd.Compound | None] = {}
    for side in ("top", "bottom"):
        regions = layout.resin[side]
        if not regions:
            sides[side] = None
            continue
        merged = polygons_of(cross_section(p for r in regions for p in r.polygons))
        lo, hi = layout.z[side]
        sides[side] = _body(f"resin_{side}", prism(merged, lo, hi - lo))
    return SheetBodies(film=film, resin_top=sides["top"], resin_bottom=sides["bottom"])


def export_sheet(bodies: SheetBodies, folder: Path, name: str = "sheet") -> list[Path]:
    """Write ``flat.step`` (assembly of the named bodies) and one STL per body into ``folder``."""
    folder = Path(folder)
    assembly = bd.Compound(label=name, children=[b for _, b in bodies.items()])
    written = [folder / "flat.step"]
    if not bd.export_step(assembly, folder / "flat.step", timestamp="2000-01-01T00:00:00"):
        raise OSError(f"{folder / 'flat.step'}: STEP export failed")
    for body_name, body in bodies.items():
        path = folder / f"{body_name}.stl"
        if not bd.export_stl(body, path, tolerance=STL_TOLERANCE_MM):
            raise OSError(f"{path}: STL export failed")
        written.append(path)
    return written

"""shrinkfold.cad: build123d features (film, bars, dashed bars, lines, cross, islands), the sheet
assembly, STEP/STL export and the manifold3d checks. Importing this package imports OCP (about
2 s): keep it off fast paths."""

from shrinkfold.cad.assembly import sheet_assembly
from shrinkfold.cad.features import (
    Cross,
    DashedBars,
    FilmSheet,
    IslandArray,
    Lines,
    ParallelBars,
    prism,
)
from shrinkfold.cad.sheet import SheetBodies, build_sheet, export_sheet

__all__ = [
    "Cross",
    "DashedBars",
    "FilmSheet",
    "IslandArray",
    "Lines",
    "ParallelBars",
    "SheetBodies",
    "build_sheet",
    "export_sheet",
    "prism",
    "sheet_assembly",
]

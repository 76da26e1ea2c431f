"""OpenCASCADE BREP faces through build123d. A BREP file carries no units: ``--units`` applies."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.surface.loaders.cad import load_cad_file
from shrinkfold.surface.mesh import TriSurface, mm_per_unit


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read the faces of a BREP file in ``units`` into mm.

    Raises:
        ShrinkfoldError: missing, empty or unreadable file, or no faces in it.
    """
    from build123d import import_brep

    return load_cad_file(path, "BREP", import_brep, scale=mm_per_unit(units))

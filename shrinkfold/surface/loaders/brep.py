"""OpenCASCADE BREP faces through build123d. A BREP file carries no units: ``--units`` applies."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.loaders.cad import tessellate_shape
from shrinkfold.surface.mesh import TriSurface, mm_per_unit


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read the faces of a BREP file in ``units`` into mm.

    Raises:
        ShrinkfoldError: missing, empty or unreadable file, or no faces in it.
    """
    if not path.is_file():
        raise ShrinkfoldError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ShrinkfoldError(f"{path}: empty file")
    from build123d import import_brep

    try:
        shape = import_brep(str(path))
    except Exception as exc:  # OCCT reports failures as several exception types
        raise ShrinkfoldError(f"{path}: cannot read as BREP: {type(exc).__name__}: {exc}") from None
    return tessellate_shape(shape, str(path), scale=mm_per_unit(units))

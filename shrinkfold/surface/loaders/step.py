"""STEP faces through build123d (OCCT's reader converts the file's own units to mm, so a STEP
file's units win over ``--units``), tessellated at :data:`~.cad.TESSELLATION_TOL_MM`."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.loaders.cad import tessellate_shape
from shrinkfold.surface.mesh import TriSurface


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read the faces of a STEP file (mm; ``units`` is ignored: the file's own units win).

    Raises:
        ShrinkfoldError: missing, empty or unreadable file, or no faces in it.
    """
    if not path.is_file():
        raise ShrinkfoldError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ShrinkfoldError(f"{path}: empty file")
    from build123d import import_step

    try:
        shape = import_step(str(path))
    except Exception as exc:  # OCCT reports failures as several exception types
        raise ShrinkfoldError(f"{path}: cannot read as STEP: {type(exc).__name__}: {exc}") from None
    return tessellate_shape(shape, str(path))

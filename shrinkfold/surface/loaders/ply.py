"""PLY (binary or ASCII) through trimesh."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.surface.loaders._trimesh import read_with_trimesh
from shrinkfold.surface.mesh import TriSurface


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read a PLY file in ``units`` into mm (raw, not validated).

    Raises:
        ShrinkfoldError: missing, empty or malformed file.
    """
    return read_with_trimesh(path, "ply", units)

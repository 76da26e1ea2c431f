"""Shared reading through trimesh for the mesh formats (STL, OBJ, PLY)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import TriSurface, mm_per_unit


def read_with_trimesh(path: Path, file_type: str, units: str) -> TriSurface:
    """Read ``path`` as ``file_type`` without any processing (no merging, no repair), in mm.

    Raises:
        ShrinkfoldError: unreadable, empty or malformed file.
    """
    import trimesh

    if not path.is_file():
        raise ShrinkfoldError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ShrinkfoldError(f"{path}: empty file")
    try:
        mesh = trimesh.load(str(path), file_type=file_type, process=False, force="mesh")
    except KeyError as exc:  # trimesh's PLY reader on a header without x, y, z or the faces
        raise ShrinkfoldError(
            f"{path}: cannot read as {file_type.upper()}: the header has no property {exc}"
        ) from None
    except Exception as exc:  # trimesh raises many kinds on malformed input
        raise ShrinkfoldError(
            f"{path}: cannot read as {file_type.upper()}: {type(exc).__name__}: {exc}"
        ) from None
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0:
        raise ShrinkfoldError(f"{path}: no triangles: an empty or truncated file")
    return TriSurface(vertices.reshape(-1, 3) * mm_per_unit(units), faces.reshape(-1, 3), str(path))

"""build123d faces and shells -> triangles, with a stated tessellation tolerance."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import numpy as np

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import TriSurface

#: Chordal deviation of the tessellation from the exact CAD surface (mm).
TESSELLATION_TOL_MM: Final = 0.01
#: Angular deflection between neighbouring facets (degrees).
TESSELLATION_ANGLE_DEG: Final = 5.0


def tessellate_shape(shape: Any, source: str, scale: float = 1.0) -> TriSurface:
    """Triangulate every face of a build123d shape (Face, Shell, Solid, Compound).

    Args:
        shape: the build123d shape, lengths in its own unit.
        source: name for messages.
        scale: mm per unit of the shape's coordinates.

    Returns:
        A raw TriSurface (vertices repeated per face; validation merges them).

    Raises:
        ShrinkfoldError: the shape has no faces.
    """
    faces = list(shape.faces()) if hasattr(shape, "faces") else []
    if not faces:
        raise ShrinkfoldError(
            f"{source}: no faces to map (a STEP/BREP file or shape without faces)"
        )
    verts, tris, offset = [], [], 0
    for face in faces:
        points, triangles = face.tessellate(TESSELLATION_TOL_MM / scale, TESSELLATION_ANGLE_DEG)
        p = np.array([[v.X, v.Y, v.Z] for v in points], dtype=np.float64).reshape(-1, 3)
        t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        verts.append(p * scale)
        tris.append(t + offset)
        offset += len(p)
    return TriSurface(np.concatenate(verts), np.concatenate(tris), source)


def load_cad_file(
    path: Path, kind: str, reader: Callable[[str], Any], scale: float = 1.0
) -> TriSurface:
    """Read a CAD exchange file with ``reader`` (a build123d importer) and tessellate its faces.

    Raises:
        ShrinkfoldError: missing, empty or unreadable file, or no faces in it.
    """
    if not path.is_file():
        raise ShrinkfoldError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ShrinkfoldError(f"{path}: empty file")
    try:
        shape = reader(str(path))
    except Exception as exc:  # OCCT reports failures as several exception types
        raise ShrinkfoldError(
            f"{path}: cannot read as {kind}: {type(exc).__name__}: {exc}"
        ) from None
    return tessellate_shape(shape, str(path), scale=scale)

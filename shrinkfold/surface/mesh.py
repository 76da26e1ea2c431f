"""The triangle surface every loader returns, and the length units of input files."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from shrinkfold.errors import ShrinkfoldError

Units = Literal["mm", "cm", "m", "in"]

#: Millimetres per unit of each ``--units`` choice.
MM_PER_UNIT: Final[dict[str, float]] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}


def mm_per_unit(units: str) -> float:
    """Millimetres per ``units``.

    Raises:
        ShrinkfoldError: an unknown unit name (names the allowed ones).
    """
    try:
        return MM_PER_UNIT[units]
    except KeyError:
        raise ShrinkfoldError(
            f"--units {units}: unknown unit; allowed: {', '.join(MM_PER_UNIT)}"
        ) from None


@dataclass(frozen=True)
class TriSurface:
    """A triangulated surface in millimetres.

    Attributes:
        vertices: (n, 3) float64, mm.
        faces: (m, 3) int64 vertex indices (counter-clockwise seen from the film's +z side once
            validated).
        source: where it came from (file name or design), for messages.
        notes: repairs and choices made on the way (e.g. "removed 2 degenerate triangles").
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    source: str
    notes: tuple[str, ...] = ()

    def scaled(self, factor: float) -> TriSurface:
        """The same surface with every coordinate multiplied by ``factor``."""
        return TriSurface(self.vertices * factor, self.faces, self.source, self.notes)


def face_areas(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """(m,) float64 triangle areas (mm^2) of (n, 3) ``vertices`` and (m, 3) ``faces``."""
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return np.asarray(0.5 * np.linalg.norm(cross, axis=1), dtype=np.float64)


def vertex_areas(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """(n,) float64 barycentric vertex areas: a third of each adjacent triangle's area (mm^2)."""
    out = np.zeros(len(vertices))
    np.add.at(out, faces.ravel(), np.repeat(face_areas(vertices, faces) / 3.0, 3))
    return out


def vertex_normals(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """(n, 3) float64 unit vertex normals, area-weighted from the faces' winding."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(norm > 0, norm, 1.0)

"""One loader per input format, registered in one table (:data:`LOADERS`).

A loader turns a file into a raw :class:`~shrinkfold.surface.mesh.TriSurface` in millimetres;
:func:`~shrinkfold.surface.validate.validate_surface` then checks and repairs it. Loader modules
are imported only when their format is read (trimesh and build123d are heavy).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Final

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.mesh import TriSurface

#: suffix -> (module, what the format is). Each module defines ``load(path, units) -> TriSurface``.
LOADERS: Final[dict[str, tuple[str, str]]] = {
    ".stl": ("shrinkfold.surface.loaders.stl", "STL mesh"),
    ".obj": ("shrinkfold.surface.loaders.obj", "Wavefront OBJ mesh"),
    ".ply": ("shrinkfold.surface.loaders.ply", "PLY mesh"),
    ".step": ("shrinkfold.surface.loaders.step", "STEP faces"),
    ".stp": ("shrinkfold.surface.loaders.step", "STEP faces"),
    ".brep": ("shrinkfold.surface.loaders.brep", "OpenCASCADE BREP faces"),
}


def load_file(path: Path, units: str = "mm") -> TriSurface:
    """Read a surface file by its suffix (raw, not yet validated), in mm.

    Raises:
        ShrinkfoldError: unknown suffix, unreadable or malformed file.
    """
    suffix = path.suffix.lower()
    if suffix not in LOADERS:
        raise ShrinkfoldError(
            f"{path}: unknown surface format {suffix or '(no suffix)'!r}; "
            f"readable: {', '.join(LOADERS)}"
        )
    module = importlib.import_module(LOADERS[suffix][0])
    surface: TriSurface = module.load(path, units)
    return surface


def load_object(obj: Any, source: str) -> TriSurface:
    """A design's ``target``: a TriSurface, an analytic surface, a build123d Face/Shell/Compound,
    a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair (mm).

    Raises:
        ShrinkfoldError: an object of another kind.
    """
    import numpy as np

    from shrinkfold.surface.analytic import AnalyticSurface

    if isinstance(obj, TriSurface):
        return obj
    if isinstance(obj, AnalyticSurface):
        return obj.triangulate(source)
    if isinstance(obj, tuple) and len(obj) == 2:
        return TriSurface(
            np.asarray(obj[0], dtype=np.float64), np.asarray(obj[1], dtype=np.int64), source
        )
    kind = type(obj)
    if kind.__module__.startswith("trimesh"):
        return TriSurface(
            np.asarray(obj.vertices, dtype=np.float64),
            np.asarray(obj.faces, dtype=np.int64),
            source,
        )
    if kind.__module__.startswith("build123d"):
        from shrinkfold.surface.loaders.cad import tessellate_shape

        return tessellate_shape(obj, source)
    raise ShrinkfoldError(
        f"{source}: target of type {kind.__name__} is not a surface (give a mesh file's "
        f"TriSurface, a HeightField, a ParametricSurface or a build123d Face/Shell)"
    )

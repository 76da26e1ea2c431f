"""Wavefront OBJ through trimesh, after a scan that names faces referencing missing vertices
(trimesh would drop them silently)."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.loaders._trimesh import read_with_trimesh
from shrinkfold.surface.mesh import TriSurface


def _check_references(path: Path) -> None:
    """Every ``f`` index refers to a vertex defined so far (1-based, or negative = relative)."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise ShrinkfoldError(f"{path}: cannot read: {exc.strerror}") from None
    n_vertices = 0
    for lineno, line in enumerate(lines, start=1):
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            n_vertices += 1
        elif parts[0] == "f":
            if len(parts) < 4:
                raise ShrinkfoldError(f"{path} line {lineno}: a face needs at least 3 vertices")
            for token in parts[1:]:
                head = token.split("/")[0]
                try:
                    index = int(head)
                except ValueError:
                    raise ShrinkfoldError(
                        f"{path} line {lineno}: face vertex {token!r} is not an index"
                    ) from None
                resolved = index if index > 0 else n_vertices + 1 + index
                if index == 0 or not 1 <= resolved <= n_vertices:
                    raise ShrinkfoldError(
                        f"{path} line {lineno}: face references vertex {index}, but only "
                        f"{n_vertices} vertices are defined before it"
                    )


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read an OBJ file in ``units`` into mm (raw, not validated).

    Raises:
        ShrinkfoldError: missing, empty or malformed file, faces referencing missing vertices.
    """
    if path.is_file() and path.stat().st_size > 0:
        _check_references(path)
    return read_with_trimesh(path, "obj", units)

"""PLY (binary or ASCII) through trimesh, its header checked first so that a broken one gets a
line saying what is wrong with it rather than the reader's exception."""

from __future__ import annotations

from pathlib import Path

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.loaders._trimesh import read_with_trimesh
from shrinkfold.surface.mesh import TriSurface

#: How far into the file the header's ``end_header`` must come (headers are a few hundred bytes).
MAX_HEADER_BYTES = 64 * 1024


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read a PLY file in ``units`` into mm (raw, not validated).

    Raises:
        ShrinkfoldError: missing, empty or malformed file.
    """
    if path.is_file() and path.stat().st_size > 0:
        check_header(path)
    return read_with_trimesh(path, "ply", units)


def check_header(path: Path) -> None:
    """Refuse a PLY whose header is not one: no ``ply`` magic, no ``end_header``, no vertex or
    face element.

    Raises:
        ShrinkfoldError: naming the file and what its header lacks.
    """
    with path.open("rb") as fh:
        head = fh.read(MAX_HEADER_BYTES)
    lines = head.split(b"\n")
    if lines[0].strip() != b"ply":
        raise ShrinkfoldError(f"{path}: not a PLY file (its first line is not 'ply')")
    end = next((i for i, ln in enumerate(lines) if ln.strip() == b"end_header"), None)
    if end is None:
        raise ShrinkfoldError(f"{path}: PLY header without 'end_header' (a truncated file?)")
    elements = {
        ln.split()[1] for ln in lines[1:end] if ln.startswith(b"element") and len(ln.split()) > 1
    }
    for name in (b"vertex", b"face"):
        if name not in elements:
            raise ShrinkfoldError(f"{path}: PLY header has no '{name.decode()}' element")

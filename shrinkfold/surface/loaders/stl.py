"""STL (binary or ASCII) through trimesh. A binary file shorter than its triangle count says is
refused as truncated."""

from __future__ import annotations

import struct
from pathlib import Path

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.loaders._trimesh import read_with_trimesh
from shrinkfold.surface.mesh import TriSurface


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read an STL file in ``units`` into mm (raw, not validated).

    Raises:
        ShrinkfoldError: missing, empty, truncated or malformed file.
    """
    if path.is_file():
        size = path.stat().st_size
        with path.open("rb") as fh:
            head = fh.read(84)
        if size > 0 and not head.lstrip().lower().startswith(b"solid"):
            if size < 84:
                raise ShrinkfoldError(f"{path}: truncated binary STL ({size} bytes, header is 84)")
            (count,) = struct.unpack("<I", head[80:84])
            expected = 84 + 50 * count
            if size < expected:
                raise ShrinkfoldError(
                    f"{path}: truncated binary STL: {count} triangles need {expected} bytes, "
                    f"the file has {size}"
                )
    return read_with_trimesh(path, "stl", units)

"""STL (binary or ASCII) through trimesh. A binary file shorter than its triangle count says, or
an ASCII file without its closing 'endsolid', is refused as truncated."""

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
            fh.seek(max(0, size - 1024))
            tail = fh.read()
        if size > 0 and _is_ascii(head, size):
            if b"endsolid" not in tail.lower():
                raise ShrinkfoldError(
                    f"{path}: truncated ASCII STL: it ends without an 'endsolid' line"
                )
        elif size > 0:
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


def _is_ascii(head: bytes, size: int) -> bool:
    """Whether an STL whose first 84 bytes are ``head`` is ASCII. Some binary writers start the
    header with "solid" too: a file exactly as long as its binary triangle count is binary."""
    if not head.lstrip().lower().startswith(b"solid"):
        return False
    if any(byte < 32 and byte not in b"\t\n\r" for byte in head):
        return False  # control bytes: a binary header (a solid's name may be UTF-8, so >= 127 is)
    if len(head) < 84:
        return True
    count = int.from_bytes(head[80:84], "little")
    return size != 84 + 50 * count

"""build123d faces and shells -> triangles, with a stated tessellation tolerance."""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterator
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


#: Longest reader message quoted in an error (characters).
READER_MESSAGE_CHARS: Final = 200


@contextlib.contextmanager
def reader_messages() -> Iterator[list[str]]:
    """Collect what OCCT's readers print on the process's stdout (C++ writes to fd 1, past
    Python's sys.stdout and --quiet) into the yielded list, one cleaned line each, so that a
    broken file gets one error line that quotes the reader rather than junk on the console.
    Where fd 1 cannot be redirected (closed), the list stays empty and nothing is captured."""
    said: list[str] = []
    if sys.stdout is not None:
        sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield said
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        try:
            yield said
        finally:
            _flush_c_stdout()  # what C++ buffered goes to the sink, not to the restored fd 1
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            text = re.sub(r"\x1b\[[0-9;]*m", "", sink.read().decode("utf-8", "replace"))
            for line in text.splitlines():
                line = " ".join(line.replace("*", " ").split())
                if line:
                    said.append(line[:READER_MESSAGE_CHARS])


def _flush_c_stdout() -> None:
    """fflush(NULL): the C library's stdout buffers (unbuffered Python does not flush them)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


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
    failure: Exception | None = None
    with reader_messages() as said:
        try:
            shape = reader(str(path))
        except Exception as exc:  # OCCT reports failures as several exception types
            failure = exc
    quoted = f"; the {kind} reader said: {said[0]}" if said else ""
    if failure is not None:
        raise ShrinkfoldError(
            f"{path}: cannot read as {kind}: {type(failure).__name__}: {failure}{quoted}"
        ) from None
    try:
        return tessellate_shape(shape, str(path), scale=scale)
    except ShrinkfoldError as exc:
        if not said:
            raise
        raise ShrinkfoldError(f"{exc}{quoted}") from None

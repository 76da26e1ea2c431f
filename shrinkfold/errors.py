"""The one kind of error a user sees, and atomic output folders.

Every user-facing failure is a :class:`ShrinkfoldError` whose message is one line naming what and
where (file, patch, line, check). The CLI prints it as ``shrinkfold: error: <message>`` and exits 1.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


class ShrinkfoldError(Exception):
    """A user error: bad input, a failed check, an impossible request. One line, no traceback."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.split()))


def where_patch(row: int, col: int) -> str:
    """The one spelling of a patch position in messages: ``patch (row, col)``."""
    return f"patch ({row}, {col})"


@contextlib.contextmanager
def atomic_directory(out: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``out``, on failure it vanishes.

    ``out`` is never seen half-written: the previous build (or nothing) stays until the new one is
    complete, then one rename swaps it in.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old: Path | None = None
    if out.exists():
        if not out.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
            raise ShrinkfoldError(f"{out}: exists and is not a folder")
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))

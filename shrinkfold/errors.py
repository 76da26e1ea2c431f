"""The one kind of error a user sees, and atomic output folders.

Every user-facing failure is a :class:`ShrinkfoldError` whose message is one line naming what and
where (file, patch, line, check). The CLI prints it as ``shrinkfold: error: <message>`` and exits 1.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path


class ShrinkfoldWarning(UserWarning):
    """Something in the input was ignored or assumed; the CLI prints it as one warning line."""


class ShrinkfoldError(Exception):
    """A user error: bad input, a failed check, an impossible request. One line, no traceback."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.split()))


def warn_unknown(
    where: str, names: Sequence[str], what: str = "fields", hint: str = "misspelt?"
) -> None:
    """One warning naming the ``names`` a reader read past (up to 5, then how many more): the
    formats let readers ignore what they do not know, but a misspelt optional name would
    otherwise keep its default unseen."""
    if not names:
        return
    shown = ", ".join(names[:5])
    more = f" and {len(names) - 5} more" if len(names) > 5 else ""
    warnings.warn(
        f"{where}: unknown {what} ignored: {shown}{more} ({hint})", ShrinkfoldWarning, stacklevel=3
    )


def check_positive_mm(option: str, value: float) -> None:
    """Refuse an option's length unless it is a finite number > 0 (mm)."""
    if not math.isfinite(value) or value <= 0:
        raise ShrinkfoldError(f"{option} {value:g}: must be a finite number > 0 (mm)")


def where_patch(row: int, col: int) -> str:
    """The one spelling of a patch position in messages: ``patch (row, col)``."""
    return f"patch ({row}, {col})"


@contextlib.contextmanager
def _writing(target: Path) -> Iterator[None]:
    """Report an OSError while making ``target``'s folder or temporary as a user error that
    names ``target`` (not the temporary): a file where a folder should be, no permission."""
    try:
        yield
    except OSError as exc:
        # name the folder in the way (a file where it should be), never the temporary
        blocked = exc.filename is not None and Path(exc.filename) in target.parents
        where = f" ({exc.filename})" if blocked else ""
        raise ShrinkfoldError(f"{target}: cannot write here: {exc.strerror or exc}{where}") from exc


def _umask() -> int:
    """The process's umask: from /proc where Linux shows it (thread-safe: setting it, the
    fallback, changes it for every thread of a host such as FreeCAD for an instant)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def publish_mode(path: Path | str, folder: bool = False) -> None:
    """Give a temporary file or folder the mode a plain ``open``/``mkdir`` would have (under
    the umask): ``tempfile`` makes them private (0600 / 0700), and the rename would keep that."""
    os.chmod(path, (0o777 if folder else 0o666) & ~_umask())


@contextlib.contextmanager
def atomic_directory(out: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``out``, on failure it vanishes.

    ``out`` is never seen half-written: the previous build (or nothing) stays until the new one is
    complete, then one rename swaps it in.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ShrinkfoldError(f"{out}: exists and is not a folder")
    with _writing(out):
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        publish_mode(tmp, folder=True)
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


@contextlib.contextmanager
def staged_files(out: Path) -> Iterator[Path]:
    """Yield a temporary folder inside the folder ``out``. On success every file written into it
    replaces its namesake in ``out``, one rename each; on failure nothing in ``out`` has
    changed."""
    out = Path(out)
    with _writing(out):
        tmp = Path(tempfile.mkdtemp(prefix=".stage-tmp-", dir=out))
    try:
        yield tmp
        for path in sorted(tmp.iterdir()):
            if path.is_file():
                os.replace(path, out / path.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    if path.is_dir():
        raise ShrinkfoldError(f"{path}: is a folder; give a file name")
    with _writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        publish_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))

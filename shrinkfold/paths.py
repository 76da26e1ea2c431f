"""Where shipped data lives: the package's data and the project's ``templates/`` folder."""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def templates_dir() -> Path:
    """``templates/`` of the source tree (editable install) or the copy inside the package."""
    for candidate in (PACKAGE_DIR.parent / "templates", PACKAGE_DIR / "templates"):
        if (candidate / "printers").is_dir():
            return candidate
    raise FileNotFoundError("shrinkfold: the templates folder is missing from this installation")


def designs_dir() -> Path:
    """``designs/`` of the source tree."""
    return PACKAGE_DIR.parent / "designs"

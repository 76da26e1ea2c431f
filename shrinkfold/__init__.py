"""shrinkfold: design, simulate and print self-folding polystyrene shrink-film shells.

The names below are loaded lazily so ``shrinkfold --help`` stays fast and the numpy core never
pulls in OCP. Design scripts use ``from shrinkfold import Design, patch, Pattern``.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# The solver's kernels run on numba's OpenMP layer (sim/kernels.py), and CHOLMOD uses OpenMP too.
# GNU OpenMP's threads spin while they wait: on 2 busy cores that made the 20 mm benchmark 4x
# slower (6.2 s against 1.5 s). libgomp reads this once, when it loads, so it is set here,
# before anything can load it; a value the user set stays.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_LAZY = {
    "Design": "shrinkfold.design",
    "patch": "shrinkfold.design",
    "Pattern": "shrinkfold.codes",
    "FilmSettings": "shrinkfold.codes",
    "Piece": "shrinkfold.codes",
    "Codes": "shrinkfold.codes",
    "read_codes": "shrinkfold.codes",
    "write_codes": "shrinkfold.codes",
    "load_calibration": "shrinkfold.calibration",
    "ShrinkfoldError": "shrinkfold.errors",
}

__all__ = [
    "Codes",
    "Design",
    "FilmSettings",
    "Pattern",
    "Piece",
    "ShrinkfoldError",
    "load_calibration",
    "patch",
    "read_codes",
    "write_codes",
]

if TYPE_CHECKING:
    from shrinkfold.calibration import load_calibration
    from shrinkfold.codes import Codes, FilmSettings, Pattern, Piece, read_codes, write_codes
    from shrinkfold.design import Design, patch
    from shrinkfold.errors import ShrinkfoldError


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'shrinkfold' has no attribute {name!r}")

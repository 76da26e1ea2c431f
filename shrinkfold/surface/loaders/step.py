"""STEP faces through build123d (OCCT's reader converts the file's own units to mm, so a STEP
file's units win over ``--units``), tessellated at :data:`~.cad.TESSELLATION_TOL_MM`."""

from __future__ import annotations

import warnings
from pathlib import Path

from shrinkfold.errors import ShrinkfoldWarning
from shrinkfold.surface.loaders.cad import load_cad_file
from shrinkfold.surface.mesh import TriSurface


def load(path: Path, units: str = "mm") -> TriSurface:
    """Read the faces of a STEP file (mm; ``units`` is ignored: the file's own units win).

    Raises:
        ShrinkfoldError: missing, empty or unreadable file, or no faces in it.
    """
    from build123d import import_step

    if units != "mm":  # a user who passes --units expects it to act: say it does not
        warnings.warn(
            f"{path}: --units {units} ignored: a STEP file carries its own units, which OCCT's "
            f"reader converts to mm",
            ShrinkfoldWarning,
            stacklevel=2,
        )
    return load_cad_file(path, "STEP", import_step)

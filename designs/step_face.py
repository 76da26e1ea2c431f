"""A surface from CAD: the spherical face in ``designs/data/cap.step``, imported as it is.

    designs/data/cap.step           top view (cut film)         side view
    one SPHERE face (a cap),         +---+---+---+
    face, 3.8 kB, written once       | + | + | + |   every      \\_________/  depth 5 mm
    by build123d (see below)         +---+---+---+   patch      sphere radius 20.73 mm
                                     | + | + | + |   dual-axis
                                     +---+---+---+   "up"

The file holds the cap z = rho - sqrt(rho^2 - x^2 - y^2) over a 27 mm disk, 5 mm deep (rho =
20.73 mm): the default bowl's dimensions, whose 10 mm patches read a dual-axis caliper phi of
about 0.115 (printable 0.077-0.192) and whose flattening stays at about 7 % stretch (tolerance
12 %). What this design shows is the route: a build123d ``Face`` from ``import_step`` is the
design's ``target`` and is tessellated at the stated tolerance (``surface/loaders/cad.py``:
0.01 mm chordal, 5 degrees). It was written with::

    ball = Pos(0, 0, rho) * Sphere(rho)
    cap = ball & Cylinder(13.5, 5.0, align=(Align.CENTER, Align.CENTER, Align.MIN))
    export_step([f for f in cap.faces() if f.geom_type == GeomType.SPHERE][0], "cap.step")

``--set step=OTHER.step`` maps another face (a path relative to this file's folder or absolute;
the file's own units win).
"""

from __future__ import annotations

from pathlib import Path

from shrinkfold import Design, FilmSettings

HERE = Path(__file__).resolve().parent


def build(step: str = "data/cap.step", patch_size_mm: float = 10.0) -> Design:
    """The imported face.

    Args:
        step: the STEP file whose faces form the target (relative to ``designs/``).
        patch_size_mm: patch edge L on the cut film (mm).
    """
    from build123d import Shell, import_step

    path = Path(step) if Path(step).is_absolute() else HERE / step
    shape = import_step(str(path))
    faces = list(shape.faces())
    target = faces[0] if len(faces) == 1 else Shell(faces)
    return Design(
        name="step_face",
        patch_size_mm=patch_size_mm,
        film=FilmSettings(),
        target=target,
        notes=f"STEP face {path.name}",
    )

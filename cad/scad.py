"""The layout as an OpenSCAD file (``design.scad``): film and resin as extruded polygons.

The file is plain OpenSCAD 2021: the film pieces and each side's (merged) resin polygons become
``polygon(points, paths)`` calls, extruded with ``linear_extrude`` at their CONTRACT z ranges. The
thicknesses, the patch size and a ``body`` selector are OpenSCAD variables at the top, so a user can
render one body (``openscad -D 'body="film"' -o film.stl design.scad``) or change a thickness
without re-running shrinkfold. The polygons are those of ``flat.step`` (same merge of each side's
resin as :func:`shrinkfold.cad.sheet.build_sheet`, film with its registration holes cut), so the
volumes agree.

This module imports numpy and manifold3d only (no OCP).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from shrinkfold.errors import ShrinkfoldError, atomic_write_text
from shrinkfold.layout import Layout, Polygon, cross_section, polygons_of

#: The body names of the file's ``body`` selector, as in ``flat.step``.
BODIES: Final = ("film", "resin_top", "resin_bottom")
#: Colours of the preview (OpenSCAD ``color``), the STEP's (grey film, yellow resin).
SCAD_COLORS: Final = {
    "film": "[0.75, 0.75, 0.78]",
    "resin_top": "[0.95, 0.78, 0.15]",
    "resin_bottom": "[0.9, 0.55, 0.1]",
}
#: Debian's package that provides the ``openscad`` executable.
OPENSCAD_PACKAGE: Final = "openscad"


def _num(value: float) -> str:
    """A coordinate in mm with 1e-6 mm resolution, without trailing zeros."""
    text = f"{value:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _polygon(poly: Polygon, indent: str) -> str:
    """One ``polygon(points, paths)`` call: the outer ring and its holes (indices into points)."""
    points: list[str] = []
    paths: list[str] = []
    for ring in poly.rings():
        start = len(points)
        points.extend(f"[{_num(float(x))}, {_num(float(y))}]" for x, y in ring)
        paths.append("[" + ", ".join(str(i) for i in range(start, len(points))) + "]")
    return (
        f"{indent}polygon(points = [{', '.join(points)}],\n"
        f"{indent}        paths = [{', '.join(paths)}]);\n"
    )


def _module(name: str, polygons: Sequence[Polygon], z_expr: str, height_expr: str) -> str:
    body = "".join(_polygon(p, "      ") for p in polygons)
    return (
        f"module {name}() {{\n"
        f"  color({SCAD_COLORS[name]})\n"
        f"  translate([0, 0, {z_expr}])\n"
        f"    linear_extrude(height = {height_expr})\n"
        f"    union() {{\n{body}    }}\n"
        f"}}\n"
    )


def side_polygons(layout: Layout, side: str) -> tuple[Polygon, ...]:
    """One side's resin regions merged into disjoint polygons (bars that run across patches fuse),
    exactly as the STEP body is built."""
    regions = layout.resin[side]
    if not regions:
        return ()
    return polygons_of(cross_section(p for r in regions for p in r.polygons))


def scad_text(layout: Layout, name: str = "sheet") -> str:
    """The OpenSCAD source of ``layout`` (mm). Bodies without resin are left out of the file.

    Variables at the top: ``film_thickness``, ``resin_top_thickness``,
    ``resin_bottom_thickness`` (mm), ``patch_size`` (mm, informative: the polygons are already laid
    out on that grid) and ``body`` (``"all"`` or one of :data:`BODIES`).
    """
    f0, f1 = layout.z["film"]
    t0, t1 = layout.z["top"]
    b0, b1 = layout.z["bottom"]
    top = side_polygons(layout, "top")
    bottom = side_polygons(layout, "bottom")
    present = ["film"] + (["resin_top"] if top else []) + (["resin_bottom"] if bottom else [])
    choices = ", ".join(f'"{b}"' for b in present)
    head = (
        f"// {name}: flat shrink-film sheet written by shrinkfold (design.scad).\n"
        f"// Millimetres. Film z in [{_num(f0)}, {_num(f1)}]; top resin on the film, bottom\n"
        f"// resin below z = {_num(f0)}. Bodies: {', '.join(present)}.\n"
        f"// One body: openscad -D 'body=\"film\"' -o film.stl design.scad\n\n"
        f"film_thickness = {_num(f1 - f0)};  // mm\n"
        f"resin_top_thickness = {_num(t1 - t0)};  // mm\n"
        f"resin_bottom_thickness = {_num(b1 - b0)};  // mm\n"
        f"patch_size = {_num(layout.patch_size_mm)};  // mm, the grid the polygons lie on\n"
        f'body = "all";  // "all", {choices}\n\n'
    )
    parts = [
        head,
        _module("film", layout.film_polygons(), _num(f0), "film_thickness"),
    ]
    if top:
        parts.append(
            _module("resin_top", top, f"{_num(f0)} + film_thickness", "resin_top_thickness")
        )
    if bottom:
        parts.append(
            _module(
                "resin_bottom",
                bottom,
                f"{_num(f0)} - resin_bottom_thickness",
                "resin_bottom_thickness",
            )
        )
    parts.append("\n")
    parts.extend(f'if (body == "all" || body == "{b}") {b}();\n' for b in present)
    return "".join(parts)


def write_scad(layout: Layout, folder: Path, name: str = "sheet") -> Path:
    """Write ``design.scad`` into ``folder``; return its path."""
    path = Path(folder) / "design.scad"
    atomic_write_text(path, scad_text(layout, name))
    return path


def openscad_executable() -> str:
    """The ``openscad`` program on PATH.

    Raises:
        ShrinkfoldError: OpenSCAD is not installed, naming the Debian package to install.
    """
    exe = shutil.which("openscad")
    if exe is None:
        raise ShrinkfoldError(
            f"openscad: not found on PATH; install Debian's {OPENSCAD_PACKAGE!r} package "
            f"(apt-get install {OPENSCAD_PACKAGE}, or scripts/install.sh)"
        )
    return exe


def render_stl(scad: Path, out: Path, body: str = "all", timeout_s: float = 600) -> Path:
    """Render ``scad`` (a ``design.scad``) to an STL with Debian's ``openscad``; one body or all.

    Raises:
        ShrinkfoldError: OpenSCAD missing, an unknown body, or OpenSCAD failing (its last line).
    """
    import subprocess

    if body != "all" and body not in BODIES:
        raise ShrinkfoldError(f"{scad}: unknown body {body!r}; bodies: all, {', '.join(BODIES)}")
    proc = subprocess.run(
        [openscad_executable(), "-o", str(out), "-D", f'body="{body}"', str(scad)],
        capture_output=True,
        text=True,
        errors="replace",
        timeout=timeout_s,
    )
    if proc.returncode != 0 or not Path(out).exists():
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()] or ["no output"]
        raise ShrinkfoldError(f"{scad}: openscad failed (exit {proc.returncode}): {lines[-1]}")
    return Path(out)

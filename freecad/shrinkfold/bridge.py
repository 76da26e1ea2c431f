"""The workbench's side that runs in the *project's* Python (``.venv``), never inside FreeCAD.

FreeCAD 0.20 ships OCCT 7.6, shrinkfold runs OCP 7.9: the two cannot share shapes (FACTS), so the
workbench starts this script in a subprocess and exchanges JSON and BREP files with it.

    python bridge.py params DESIGN.py
        prints the design's build() parameters as JSON:
        [{"name", "type": "float|int|bool|str|choice", "default", "choices"?}, ...]
    python bridge.py build DESIGN.py OUT [shrinkfold build options...]
        runs ``shrinkfold build DESIGN.py -o OUT ...`` (its one-line error and exit code), then
        writes OUT/<body>.brep for film, resin_top, resin_bottom and OUT/bodies.json
        [{"name", "brep", "volume_mm3", "solids"}, ...].
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Literal, get_args, get_origin


def parameters_json(design: Path) -> list[dict[str, Any]]:
    """The ``build()`` parameters of ``design`` as JSON-able dicts (mm, degrees as declared)."""
    from shrinkfold.design import design_parameters, script_build_function

    out: list[dict[str, Any]] = []
    for p in design_parameters(script_build_function(design)):
        entry: dict[str, Any] = {"name": p.name, "default": p.default}
        if get_origin(p.annotation) is Literal:
            entry["type"] = "choice"
            entry["choices"] = [str(c) for c in get_args(p.annotation)]
        elif p.annotation in (bool, int, float, str):
            entry["type"] = p.annotation.__name__
        else:
            continue  # not settable from the command line, hence not from FreeCAD either
        out.append(entry)
    return out


def write_breps(out: Path) -> list[dict[str, Any]]:
    """Per-body BREP files from ``out/flat.step`` and their manifest ``out/bodies.json``."""
    import build123d as bd

    bodies = []
    for child in bd.import_step(out / "flat.step").children:
        path = out / f"{child.label}.brep"
        bd.export_brep(child, path)
        bodies.append(
            {
                "name": child.label,
                "brep": str(path),
                "volume_mm3": child.volume,
                "solids": len(child.solids()),
            }
        )
    (out / "bodies.json").write_text(json.dumps(bodies, indent=1))
    return bodies


def main(argv: list[str]) -> int:
    from shrinkfold.cli import main as shrinkfold_main
    from shrinkfold.errors import ShrinkfoldError

    if len(argv) == 2 and argv[0] == "params":
        try:
            print(json.dumps(parameters_json(Path(argv[1]))))
        except ShrinkfoldError as exc:
            print(f"shrinkfold: error: {exc}", file=sys.stderr)
            return 1
        return 0
    if len(argv) >= 3 and argv[0] == "build":
        code = shrinkfold_main(["build", argv[1], "-o", argv[2], "--quiet", *argv[3:]])
        if code == 0:
            write_breps(Path(argv[2]))
        return code
    print("usage: bridge.py params DESIGN | build DESIGN OUT [options]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

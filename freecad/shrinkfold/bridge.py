"""The workbench's side that runs in the *project's* Python (``.venv``), never inside FreeCAD.

FreeCAD 0.20 ships OCCT 7.6, shrinkfold runs OCP 7.9: the two cannot share shapes (FACTS), so the
workbench starts this script in a subprocess and exchanges JSON and BREP files with it.

    python bridge.py params DESIGN.py
        prints the design's build() parameters as JSON:
        [{"name", "type": "float|int|bool|str|choice", "default", "choices"?}, ...]
    python bridge.py build DESIGN.py OUT [--overrides FILE.json] [shrinkfold build options...]
        runs ``shrinkfold build DESIGN.py -o OUT ...`` (its one-line error and exit code), then
        writes OUT/<body>.brep for film, resin_top, resin_bottom and OUT/bodies.json
        [{"name", "brep", "volume_mm3", "solids"}, ...].
        With ``--overrides`` (the task panel's patch edits, a JSON list of
        {"row", "col", "type", "axis_deg", "phi", "orientation"}) the design is built once for its
        codes, those patches are replaced in OUT/../<design>.json (their patterns dropped, so the
        calibration picks new ones) and OUT is built from that codes file.
"""

from __future__ import annotations

import contextlib
import io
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


#: Options of ``shrinkfold build`` that take a value (the rest are flags).
VALUE_OPTIONS = ("--set", "--patch-size", "--calibration", "--printer", "--skip", "--element-mm")
#: Options that only apply to a design script, not to a codes file.
SCRIPT_ONLY = ("--set", "--patch-size")


def _split_options(options: list[str]) -> list[tuple[str, ...]]:
    """``["--set", "a=1", "--quiet"]`` -> ``[("--set", "a=1"), ("--quiet",)]``."""
    out: list[tuple[str, ...]] = []
    i = 0
    while i < len(options):
        if options[i] in VALUE_OPTIONS and i + 1 < len(options):
            out.append((options[i], options[i + 1]))
            i += 2
        else:
            out.append((options[i],))
            i += 1
    return out


def apply_overrides(codes_file: Path, overrides: list[dict[str, Any]], target: Path) -> None:
    """Write ``target``: ``codes_file`` with the overridden patches' codes replaced.

    Raises:
        ShrinkfoldError: an override names a patch the grid does not have.
    """
    from shrinkfold.errors import ShrinkfoldError

    data = json.loads(codes_file.read_text())
    by_cell = {(p["row"], p["col"]): p for p in data["patches"]}
    for edit in overrides:
        cell = (int(edit["row"]), int(edit["col"]))
        patch = by_cell.get(cell)
        if patch is None:
            raise ShrinkfoldError(
                f"patch override {cell}: the design has no patch at row {cell[0]}, col {cell[1]}"
            )
        for key in ("type", "axis_deg", "phi", "orientation"):
            if key in edit:
                patch[key] = edit[key]
        patch.pop("pattern", None)  # the calibration chooses the pattern for the new code
    target.write_text(json.dumps(data, indent=1))


def build_with_overrides(design: Path, out: Path, overrides: Path, options: list[str]) -> int:
    """Design -> codes, the overrides applied -> ``shrinkfold build`` of the edited codes."""
    from shrinkfold.cli import main as shrinkfold_main
    from shrinkfold.errors import ShrinkfoldError

    groups = _split_options(options)
    base = out.parent / "base"
    # the mapping options: the clamps are chosen when the design is mapped
    first = [g for g in groups if g[0] in (*SCRIPT_ONLY, "--calibration", "--no-clamps")]
    said = io.StringIO()
    with contextlib.redirect_stderr(said):  # the base's warnings are the edited build's to give
        code = shrinkfold_main(
            ["build", str(design), "-o", str(base), "--quiet", "--skip", "sim,masks,report"]
            + ["--allow-failed-checks"]
            + [item for g in first for item in g]
        )
    if code != 0:
        sys.stderr.write(said.getvalue())
        return code
    edited = out.parent / f"{design.stem}.json"
    try:
        apply_overrides(base / "codes.json", json.loads(overrides.read_text()), edited)
    except ShrinkfoldError as exc:
        print(f"shrinkfold: error: {exc}", file=sys.stderr)
        return 1
    rest = [item for g in groups if g[0] not in SCRIPT_ONLY for item in g]
    return shrinkfold_main(["build", str(edited), "-o", str(out), "--quiet", *rest])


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
    if len(argv) >= 5 and argv[0] == "build" and argv[3] == "--overrides":
        code = build_with_overrides(Path(argv[1]), Path(argv[2]), Path(argv[4]), argv[5:])
        if code == 0:
            write_breps(Path(argv[2]))  # the build printed its warnings (--quiet keeps them)
        return code
    if len(argv) >= 3 and argv[0] == "build":
        code = shrinkfold_main(["build", argv[1], "-o", argv[2], "--quiet", *argv[3:]])
        if code == 0:
            write_breps(Path(argv[2]))  # the build printed its warnings (--quiet keeps them)
        return code
    print("usage: bridge.py params DESIGN | build DESIGN OUT [options]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

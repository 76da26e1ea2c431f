"""``SelfFoldingSheet``: a FeaturePython whose properties are a design's ``build()`` parameters.

The proxy only converts FreeCAD properties into a ``shrinkfold build`` call (runner) and the BREP
bodies it writes back into the feature's shape; all geometry is shrinkfold's (three layers, as in
freecad.gears). The feature's shape is a compound of the bodies' solids in the order film,
resin_top, resin_bottom; ``BodyNames``/``BodySolids`` say which solids belong to which body, and
the view provider colours them (grey film, yellow top resin, orange bottom resin).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import FreeCAD as App
import Part

from . import runner

DESIGN_GROUP = "Design"
SHEET_GROUP = "Sheet"
#: Body colours (r, g, b in 0..1), the STEP's.
COLORS = {
    "film": (0.75, 0.75, 0.78),
    "resin_top": (0.95, 0.78, 0.15),
    "resin_bottom": (0.9, 0.55, 0.1),
}
PROPERTY_TYPES = {
    "float": "App::PropertyFloat",
    "int": "App::PropertyInteger",
    "bool": "App::PropertyBool",
    "str": "App::PropertyString",
    "choice": "App::PropertyEnumeration",
}


def _format(value: Any) -> str:
    """A property value as the CLI's ``--set`` text."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class SelfFoldingSheet:
    """The proxy of a ``Part::FeaturePython`` that builds a shrinkfold sheet."""

    def __init__(self, obj: Any, design: str) -> None:
        obj.Proxy = self
        obj.addProperty("App::PropertyFile", "DesignFile", SHEET_GROUP, "design script (.py)")
        obj.addProperty(
            "App::PropertyFloat", "PatchSize", SHEET_GROUP, "patch edge L, mm (0: the design's)"
        )
        obj.addProperty(
            "App::PropertyString", "Calibration", SHEET_GROUP, "calibration name or TOML file"
        )
        obj.addProperty(
            "App::PropertyString", "Printer", SHEET_GROUP, "printer profile name or TOML file"
        )
        obj.addProperty(
            "App::PropertyBool",
            "AllowFailedChecks",
            SHEET_GROUP,
            "build even when a design rule check fails (check.json says what)",
        )
        obj.addProperty("App::PropertyString", "Status", SHEET_GROUP, "last build's result")
        _add_warnings(obj)
        obj.addProperty("App::PropertyString", "BuildFolder", SHEET_GROUP, "last good build")
        obj.addProperty("App::PropertyStringList", "BodyNames", SHEET_GROUP, "bodies in Shape")
        obj.addProperty("App::PropertyIntegerList", "BodySolids", SHEET_GROUP, "solids per body")
        obj.addProperty("App::PropertyString", "ParameterSpec", SHEET_GROUP, "design parameters")
        obj.addProperty(
            "App::PropertyString",
            "CodeOverrides",
            SHEET_GROUP,
            "patch codes edited in the task panel (JSON list of row, col, type, axis_deg, phi, "
            "orientation)",
        )
        for name in ("Status", "BuildFolder", "BodyNames", "BodySolids", "ParameterSpec"):
            obj.setEditorMode(name, 1)  # read-only in the property editor
        obj.setEditorMode("ParameterSpec", 2)  # hidden
        obj.setEditorMode("CodeOverrides", 1)
        obj.DesignFile = design
        self.load_parameters(obj)

    # -- parameters --------------------------------------------------------------------------
    def load_parameters(self, obj: Any) -> None:
        """(Re)create the design properties from the script's ``build()`` signature.

        Raises:
            runner.PipelineError: the script cannot be introspected (its one-line error).
        """
        spec = runner.design_parameters(str(obj.DesignFile))
        old = {p["name"] for p in json.loads(obj.ParameterSpec or "[]")}
        for name in old - {p["name"] for p in spec}:
            obj.removeProperty(name)
        for p in spec:
            kind = PROPERTY_TYPES[p["type"]]
            if p["name"] not in obj.PropertiesList:
                obj.addProperty(kind, p["name"], DESIGN_GROUP, f"build() parameter ({p['type']})")
                if p["type"] == "choice":
                    setattr(obj, p["name"], list(p["choices"]))
                setattr(obj, p["name"], p["default"])
        obj.ParameterSpec = json.dumps(spec)

    def assignments(self, obj: Any) -> list[str]:
        """``NAME=VALUE`` for every design parameter (all, so the build is what the panel shows)."""
        return [
            f"{p['name']}={_format(getattr(obj, p['name']))}"
            for p in json.loads(obj.ParameterSpec or "[]")
        ]

    def overrides(self, obj: Any) -> list[dict[str, Any]]:
        """The task panel's patch edits (``[]`` for a sheet made before overrides existed)."""
        return list(json.loads(getattr(obj, "CodeOverrides", "") or "[]"))

    def options(self, obj: Any, skip: str = "sim,masks,report", printer: str = "") -> list[str]:
        opts = ["--skip", skip]
        if obj.PatchSize > 0:
            opts += ["--patch-size", repr(float(obj.PatchSize))]
        if obj.Calibration:
            opts += ["--calibration", obj.Calibration]
        if printer or obj.Printer:
            opts += ["--printer", printer or obj.Printer]
        if obj.AllowFailedChecks:
            opts.append("--allow-failed-checks")
        return opts

    # -- recompute ---------------------------------------------------------------------------
    def execute(self, obj: Any) -> None:
        """Build the sheet; on failure report the CLI's line and keep the last good shape."""
        try:
            built = runner.build(
                str(obj.DesignFile), self.assignments(obj), self.options(obj), self.overrides(obj)
            )
        except runner.PipelineError as exc:
            obj.Status = str(exc)
            App.Console.PrintError(f"{obj.Label}: {exc}\n")
            return
        folder, bodies = built.folder, built.bodies
        solids, names, counts = [], [], []
        for body in bodies:
            shape = Part.Shape()
            shape.read(body.brep)
            solids += shape.Solids
            names.append(body.name)
            counts.append(len(shape.Solids))
        previous = obj.BuildFolder
        obj.Shape = Part.makeCompound(solids)
        obj.BodyNames, obj.BodySolids = names, counts
        obj.BuildFolder = str(folder)
        obj.Status = "ok: " + ", ".join(
            f"{b.name} {b.volume_mm3:.3f} mm^3 ({b.solids} solids)" for b in bodies
        )
        obj.Warnings = built.warnings
        if built.warnings:
            obj.Status += f"; {_count(built.warnings)} (Warnings)"
        show_warnings(obj.Label, built.warnings)
        if previous and previous != str(folder) and Path(previous).name == "build":
            shutil.rmtree(Path(previous).parent, ignore_errors=True)

    def build_with(self, obj: Any, skip: str, printer: str = "") -> runner.Build:
        """A further build of the sheet as it stands (overrides included) with other stages,
        e.g. ``skip="masks,report"`` to simulate. The shape is not touched; its warnings go to
        the report view.

        Raises:
            runner.PipelineError: the CLI's one-line error.
        """
        built = runner.build(
            str(obj.DesignFile),
            self.assignments(obj),
            self.options(obj, skip, printer),
            self.overrides(obj),
        )
        show_warnings(obj.Label, built.warnings)
        return built

    def onDocumentRestored(self, obj: Any) -> None:
        obj.Proxy = self
        _add_warnings(obj)  # a sheet saved before the property existed

    def dumps(self) -> None:
        return None

    def loads(self, state: Any) -> None:
        return None


def _add_warnings(obj: Any) -> None:
    if "Warnings" not in obj.PropertiesList:
        obj.addProperty(
            "App::PropertyStringList",
            "Warnings",
            SHEET_GROUP,
            "last build's warnings, one line per kind (check.json has them all)",
        )
        obj.setEditorMode("Warnings", 1)


def _count(warnings: list[str]) -> str:
    return f"{len(warnings)} warning{'s' if len(warnings) != 1 else ''}"


def show_warnings(label: str, warnings: list[str]) -> None:
    """A build's warnings in the report view, one line each."""
    for line in warnings:
        App.Console.PrintWarning(f"{label}: {line}\n")


def body_shapes(obj: Any) -> dict[str, Any]:
    """``{body name: compound of its solids}`` of a built sheet."""
    out, start = {}, 0
    solids = obj.Shape.Solids
    for name, count in zip(obj.BodyNames, obj.BodySolids, strict=True):
        out[name] = Part.makeCompound(solids[start : start + count])
        start += count
    return out


class ViewProviderSheet:
    """Colours each body's faces (GUI only)."""

    def __init__(self, vobj: Any) -> None:
        vobj.Proxy = self

    def attach(self, vobj: Any) -> None:
        self.Object = vobj.Object

    def updateData(self, obj: Any, prop: str) -> None:
        if prop != "Shape" or obj.ViewObject is None:
            return
        colors = []
        solids = obj.Shape.Solids
        start = 0
        for name, count in zip(obj.BodyNames, obj.BodySolids, strict=False):
            for solid in solids[start : start + count]:
                colors += [COLORS.get(name, (0.8, 0.8, 0.8))] * len(solid.Faces)
            start += count
        if len(colors) == len(obj.Shape.Faces):
            obj.ViewObject.DiffuseColor = colors

    def setEdit(self, vobj: Any, mode: int = 0) -> bool:
        """Double-click (or Edit): the task panel."""
        if mode != 0:
            return False
        from .panel import open_panel

        open_panel(vobj.Object)
        return True

    def unsetEdit(self, vobj: Any, mode: int = 0) -> bool:
        import FreeCADGui as Gui

        Gui.Control.closeDialog()
        return True

    def getIcon(self) -> str:
        return str(Path(__file__).with_name("resources") / "icons" / "shrinkfold.svg")

    def dumps(self) -> None:
        return None

    def loads(self, state: Any) -> None:
        return None


def make_sheet(doc: Any, path: str, **params: Any) -> Any:
    """A ``SelfFoldingSheet`` for design script ``path`` in ``doc``; ``params`` set design
    parameters (e.g. ``diameter_mm=30.0``). Call ``doc.recompute()`` to build it.

    Raises:
        runner.PipelineError: the design cannot be introspected.
        AttributeError: a parameter the design does not have.
    """
    obj = doc.addObject("Part::FeaturePython", "SelfFoldingSheet")
    SelfFoldingSheet(obj, str(Path(path).resolve()))
    declared = {p["name"] for p in json.loads(obj.ParameterSpec)}
    for name, value in params.items():
        if name not in declared:
            raise AttributeError(
                f"{path}: no parameter {name!r}; parameters: {', '.join(sorted(declared))}"
            )
        setattr(obj, name, value)
    if App.GuiUp:
        ViewProviderSheet(obj.ViewObject)
    return obj

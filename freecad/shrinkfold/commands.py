"""GUI commands of the workbench (registered lazily by ``init_gui``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import FreeCAD as App
import FreeCADGui as Gui

from . import runner
from .feature import make_sheet

ICON = str(Path(__file__).with_name("resources") / "icons" / "shrinkfold.svg")


class NewSheetCommand:
    """Ask for a design script and add a ``SelfFoldingSheet`` built from it."""

    def GetResources(self) -> dict[str, str]:
        return {
            "Pixmap": ICON,
            "MenuText": "New self-folding sheet",
            "ToolTip": "A shrink-film sheet from a shrinkfold design script (designs/*.py)",
        }

    def IsActive(self) -> bool:
        return True

    def Activated(self) -> None:
        from PySide2 import QtWidgets

        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            Gui.getMainWindow(), "Design script", str(runner.REPO / "designs"), "Python (*.py)"
        )
        if not path:
            return
        doc: Any = App.ActiveDocument or App.newDocument("Sheet")
        try:
            make_sheet(doc, path)
        except runner.PipelineError as exc:
            App.Console.PrintError(f"{exc}\n")
            return
        doc.recompute()
        Gui.SendMsgToActiveView("ViewFit")


def selected_sheet() -> Any:
    """The selected ``SelfFoldingSheet`` (or the only one in the document), else None."""
    from .feature import SelfFoldingSheet

    def is_sheet(o: Any) -> bool:
        return isinstance(getattr(o, "Proxy", None), SelfFoldingSheet)

    chosen = [o for o in Gui.Selection.getSelection() if is_sheet(o)]
    if chosen:
        return chosen[0]
    doc = App.ActiveDocument
    sheets = [o for o in doc.Objects if is_sheet(o)] if doc else []
    return sheets[0] if len(sheets) == 1 else None


class SheetPanelCommand:
    """Open the task panel (codes map, patch edits, Simulate, Export, Print) of a sheet."""

    def GetResources(self) -> dict[str, str]:
        return {
            "Pixmap": ICON,
            "MenuText": "Edit sheet codes, simulate, export, print",
            "ToolTip": "The task panel of the selected self-folding sheet",
        }

    def IsActive(self) -> bool:
        return selected_sheet() is not None

    def Activated(self) -> None:
        from .panel import open_panel

        obj = selected_sheet()
        if obj is None:
            App.Console.PrintError("shrinkfold: error: select a self-folding sheet first\n")
            return
        open_panel(obj)


def register() -> list[str]:
    """Register the commands; return their names for the toolbar and menu."""
    Gui.addCommand("Shrinkfold_NewSheet", NewSheetCommand())
    Gui.addCommand("Shrinkfold_SheetPanel", SheetPanelCommand())
    return ["Shrinkfold_NewSheet", "Shrinkfold_SheetPanel"]

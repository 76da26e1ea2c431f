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


def register() -> list[str]:
    """Register the commands; return their names for the toolbar and menu."""
    Gui.addCommand("Shrinkfold_NewSheet", NewSheetCommand())
    return ["Shrinkfold_NewSheet"]

"""The shrinkfold workbench (FreeCAD imports ``freecad.shrinkfold.init_gui`` at GUI start-up)."""

from pathlib import Path

import FreeCADGui as Gui


class ShrinkfoldWorkbench(Gui.Workbench):
    """Self-folding shrink-film sheets: design scripts as parametric features."""

    MenuText = "Shrinkfold"
    ToolTip = "4D printing of self-folding polystyrene shrink-film shells"
    Icon = str(Path(__file__).with_name("resources") / "icons" / "shrinkfold.svg")

    def Initialize(self) -> None:
        # commands are imported here: names at module level are not visible in Initialize (FACTS)
        from freecad.shrinkfold import commands

        names = commands.register()
        self.appendToolbar("Shrinkfold", names)
        self.appendMenu("Shrinkfold", names)

    def GetClassName(self) -> str:
        return "Gui::PythonWorkbench"


Gui.addWorkbench(ShrinkfoldWorkbench())

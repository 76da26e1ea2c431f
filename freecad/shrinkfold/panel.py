"""The task panel of a ``SelfFoldingSheet`` (``resources/ui/sheet_panel.ui``, GUI only).

Shows the last build's ``codes.png``, edits one patch's code at a time (stored in the feature's
``CodeOverrides``, applied by the bridge to the design's codes before the build), and runs the
Simulate, Export and Print actions as further ``shrinkfold`` runs in the project's Python. Every
failure is the CLI's one-line message, in the report view and in the panel's status line.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import FreeCAD as App
import FreeCADGui as Gui

from . import runner
from .describe import pattern_text

UI_FILE = Path(__file__).with_name("resources") / "ui" / "sheet_panel.ui"
#: What Export copies from a build folder (names or glob patterns).
EXPORTED = ("flat.step", "masks", "*.sl1", "codes.json", "design.scad")


def _patches(folder: str) -> dict[tuple[int, int], dict[str, Any]]:
    codes = Path(folder) / "codes.json" if folder else None
    if codes is None or not codes.is_file():
        return {}
    return {(p["row"], p["col"]): p for p in json.loads(codes.read_text())["patches"]}


def sim_summary(metrics: dict[str, Any]) -> str:
    """The Hausdorff and phi figures of ``metrics.json`` as a few lines of text."""
    lines = []
    h = metrics.get("hausdorff_mm")
    if h:
        lines.append(
            f"Hausdorff to target: max {h['max']:.3f} mm, mean {h['mean']:.3f} mm, "
            f"rms {h['rms']:.3f} mm"
        )
    else:
        lines.append("Hausdorff: no target surface (a codes design)")
    errors = [
        abs(p["phi_predicted"] - p["phi_design"])
        for p in metrics.get("patches", [])
        if p.get("phi_predicted") is not None and p.get("phi_design") is not None
    ]
    if errors:
        lines.append(
            f"phi designed vs predicted: {len(errors)} patches, mean |error| "
            f"{sum(errors) / len(errors):.4f}, max {max(errors):.4f}"
        )
    state = "converged" if metrics.get("converged") else "did NOT converge"
    lines.append(f"{state} in {metrics.get('iterations')} iterations ({metrics.get('seconds')} s)")
    return "\n".join(lines)


class SheetTaskPanel:
    """``Gui.Control.showDialog(SheetTaskPanel(obj))``; ``form`` is the loaded ``.ui`` widget."""

    #: The panel opened last (for macros and the GUI test).
    current: SheetTaskPanel | None = None

    def __init__(self, obj: Any) -> None:
        SheetTaskPanel.current = self
        self.obj = obj
        self.form = Gui.PySideUic.loadUi(str(UI_FILE))
        self.sim_folder: Path | None = None
        self.masks_folder: Path | None = None
        self.masks_printer = ""
        self.print_proc: Any = None
        #: the warnings of the last further build (Simulate shows them; every further
        #: build's also go to the report view)
        self.further_warnings: list[str] = []
        f = self.form
        f.rowSpin.valueChanged.connect(self.show_patch)
        f.colSpin.valueChanged.connect(self.show_patch)
        f.applyButton.clicked.connect(self.apply_code)
        f.clearButton.clicked.connect(self.clear_overrides)
        f.simulateButton.clicked.connect(self.simulate)
        f.exportButton.clicked.connect(self.export)
        f.printButton.clicked.connect(self.print_job)
        f.profileEdit.setText(obj.Printer)
        self.refresh()

    # -- display -----------------------------------------------------------------------------
    def status(self, text: str, error: bool = False) -> None:
        self.form.statusLabel.setText(text)
        if error:
            App.Console.PrintError(f"{self.obj.Label}: {text}\n")
        else:
            App.Console.PrintMessage(f"{self.obj.Label}: {text}\n")

    def refresh(self) -> None:
        """Codes map and patch range from the feature's last good build."""
        from PySide2 import QtCore, QtGui

        folder = self.obj.BuildFolder
        png = Path(folder) / "codes.png" if folder else None
        if png is not None and png.is_file():
            pixmap = QtGui.QPixmap(str(png))
            width = max(300, self.form.codesScroll.viewport().width() - 4)
            smooth = QtCore.Qt.SmoothTransformation
            self.form.codesMap.setPixmap(pixmap.scaledToWidth(width, smooth))
        else:
            self.form.codesMap.setText("(no build yet: recompute the sheet)")
        cells = _patches(folder)
        if cells:
            self.form.rowSpin.setMaximum(max(r for r, _ in cells))
            self.form.colSpin.setMaximum(max(c for _, c in cells))
        edits = self.obj.Proxy.overrides(self.obj)
        self.form.clearButton.setEnabled(bool(edits))
        self.show_patch()
        if self.obj.Status and not self.obj.Status.startswith("ok"):
            self.form.statusLabel.setText(self.obj.Status)
        elif getattr(self.obj, "Warnings", None):
            self.form.statusLabel.setText("\n".join(self.obj.Warnings))

    def show_patch(self, *_: Any) -> None:
        """Fill the code editors from the selected patch of the last build."""
        cell = (self.form.rowSpin.value(), self.form.colSpin.value())
        patch = _patches(self.obj.BuildFolder).get(cell)
        self.form.applyButton.setEnabled(patch is not None)
        if patch is None:
            self.form.patchInfo.setText(f"no patch at row {cell[0]}, col {cell[1]}")
            return
        self.form.typeCombo.setCurrentText(patch["type"])
        self.form.axisSpin.setValue(float(patch.get("axis_deg", 0.0)))
        self.form.phiSpin.setValue(float(patch.get("phi", 0.0)))
        self.form.orientationCombo.setCurrentText(patch.get("orientation", "flat"))
        edited = any((e["row"], e["col"]) == cell for e in self.obj.Proxy.overrides(self.obj))
        self.form.patchInfo.setText(
            f"{patch.get('label') or ''} pattern {pattern_text(patch.get('pattern'))}"
            f"{' - edited here' if edited else ''}".strip()
        )

    # -- code edits --------------------------------------------------------------------------
    def set_override(self, row: int, col: int, code: dict[str, Any]) -> bool:
        """Store one patch's code and rebuild; False (and the error shown) when the build fails."""
        edits = [
            e for e in self.obj.Proxy.overrides(self.obj) if (e["row"], e["col"]) != (row, col)
        ]
        edits.append({"row": row, "col": col, **code})
        return self._rebuild(edits)

    def apply_code(self) -> bool:
        f = self.form
        code = {
            "type": f.typeCombo.currentText(),
            "axis_deg": round(f.axisSpin.value(), 3),
            "phi": round(f.phiSpin.value(), 6),
            "orientation": f.orientationCombo.currentText(),
        }
        return self.set_override(f.rowSpin.value(), f.colSpin.value(), code)

    def clear_overrides(self) -> bool:
        return self._rebuild([])

    def _rebuild(self, edits: list[dict[str, Any]]) -> bool:
        previous = self.obj.CodeOverrides
        self.obj.CodeOverrides = json.dumps(edits)
        self.status("building ...")
        self.obj.touch()
        self.obj.Document.recompute()
        if not self.obj.Status.startswith("ok"):
            self.obj.CodeOverrides = previous  # the edit is refused; the last good build stays
            self.form.statusLabel.setText(self.obj.Status)  # execute() reported it already
            self.refresh()
            return False
        self.sim_folder = self.masks_folder = None
        self.refresh()
        self.status(f"built with {len(edits)} edited patches")
        return True

    # -- actions -----------------------------------------------------------------------------
    def _further_build(self, skip: str, printer: str = "") -> Path | None:
        try:
            built = self.obj.Proxy.build_with(self.obj, skip, printer)
        except runner.PipelineError as exc:
            self.status(str(exc), error=True)
            return None
        self.further_warnings = built.warnings
        return Path(built.folder)

    def simulate(self) -> bool:
        """Build with the sim stage; show ``folded.ply`` as a mesh and the error figures."""
        import Mesh

        self.status("simulating the fold (this takes a while) ...")
        folder = self._further_build("masks,report")
        if folder is None:
            return False
        self.sim_folder = folder
        metrics = json.loads((folder / "metrics.json").read_text())
        doc = self.obj.Document
        name = f"{self.obj.Name}_Folded"
        mesh_obj = doc.getObject(name) or doc.addObject("Mesh::Feature", name)
        mesh_obj.Label = f"{self.obj.Label} folded"
        mesh_obj.Mesh = Mesh.Mesh(str(folder / "folded.ply"))
        doc.recompute()
        text = sim_summary(metrics)
        self.form.simResult.setText("\n".join([text, *self.further_warnings]))
        self.status(text.splitlines()[0])
        return True

    def _masks(self) -> Path | None:
        """A build folder with masks and SL1 jobs for the panel's printer profile."""
        printer = self.form.profileEdit.text().strip()
        if self.masks_folder is None or printer != self.masks_printer:
            self.status("building masks and SL1 jobs ...")
            self.masks_folder = self._further_build("sim,report", printer)
            self.masks_printer = printer
        return self.masks_folder

    def export(self, folder: str | None = None) -> Path | None:
        """Copy STEP, masks and SL1 jobs to ``folder`` (the panel's field, else ask)."""
        target = folder or self.form.exportFolder.text().strip()
        if not target:
            from PySide2 import QtWidgets

            target = QtWidgets.QFileDialog.getExistingDirectory(
                Gui.getMainWindow(), "Export the sheet to"
            )
            if not target:
                return None
        source = self._masks()
        if source is None:
            return None
        out = Path(target)
        out.mkdir(parents=True, exist_ok=True)
        copied = []
        for pattern in EXPORTED:
            for item in sorted(source.glob(pattern)):
                dest = out / item.name
                if item.is_dir():
                    shutil.copytree(item, dest, dirs_exist_ok=True)
                else:
                    shutil.copy2(item, dest)
                copied.append(item.name)
        self.status(f"exported {', '.join(copied)} to {out}")
        return out

    def print_job(self) -> bool:
        """``shrinkfold print <job>.sl1 --port PORT`` in the project's Python, in the background."""
        from PySide2 import QtCore

        port = self.form.portEdit.text().strip()
        if not port:
            self.status("shrinkfold: error: --port: give the printer's serial device", error=True)
            return False
        if self.print_proc is not None and self.print_proc.poll() is None:
            self.status("a print is running")
            return False
        folder = self._masks()
        if folder is None:
            return False
        job = folder / f"{self.form.jobCombo.currentText()}.sl1"
        try:
            self.print_proc = runner.popen(
                runner.shrinkfold_command("print", str(job), "--port", port)
            )
        except (OSError, runner.PipelineError) as exc:
            self.status(str(exc), error=True)
            return False
        self.status(f"printing {job.name} on {port} ...")
        self._timer = QtCore.QTimer()
        self._timer.timeout.connect(self._poll_print)
        self._timer.start(500)
        return True

    def _poll_print(self) -> None:
        proc = self.print_proc
        if proc is None or proc.poll() is None:
            return
        self._timer.stop()
        stderr = proc.stderr.read() if proc.stderr else ""
        if proc.returncode == 0:
            self.status("print finished")
        else:
            self.status(runner.one_line(stderr, proc.returncode), error=True)

    # -- task dialog -------------------------------------------------------------------------
    def getStandardButtons(self) -> int:
        from PySide2 import QtWidgets

        return int(QtWidgets.QDialogButtonBox.Close)

    def reject(self) -> None:
        Gui.Control.closeDialog()


def open_panel(obj: Any) -> SheetTaskPanel:
    """Show the task panel of sheet ``obj`` (closing any other task dialog)."""
    Gui.Control.closeDialog()
    panel = SheetTaskPanel(obj)
    Gui.Control.showDialog(panel)
    return panel

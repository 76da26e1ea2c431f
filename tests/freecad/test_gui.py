"""GUI smoke test: Debian's real FreeCAD under Xvfb opens the sheet's task panel.

FreeCAD runs a start-up script (a subprocess with a temporary HOME into which the test installs the
workbench): it makes a sheet from ``designs/coupons.py``, opens the panel through its command,
edits one patch's code, exports, simulates, takes a screenshot of the whole screen
(``test-artifacts/freecad_panel.png``), then opens the panel of a second sheet whose build warns
(``designs/bowl.py``: metric_range) and writes a RESULT file before quitting.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.freecad.test_workbench import install_workbench

pytestmark = [pytest.mark.freecad, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SHOT = ROOT / "test-artifacts" / "freecad_panel.png"

STARTUP = r"""
import json, os, subprocess, sys, traceback
import FreeCAD as App
import FreeCADGui as Gui
from PySide2 import QtCore, QtWidgets

result = {"steps": []}

def finish():
    with open(os.environ["SF_RESULT"], "w") as fh:
        json.dump(result, fh)
    os._exit(0)

def guarded(step):
    def run():
        try:
            step()
        except BaseException:
            result["error"] = traceback.format_exc()
            finish()
    return run

def start():
    import freecad.shrinkfold as sf
    mw = Gui.getMainWindow()
    mw.showMaximized()
    Gui.activateWorkbench("ShrinkfoldWorkbench")
    result["workbench"] = Gui.activeWorkbench().name()
    doc = App.newDocument("sheet")
    obj = sf.make_sheet(doc, os.environ["SF_DESIGN"])
    doc.recompute()
    result["status"] = obj.Status
    Gui.SendMsgToActiveView("ViewFit")
    Gui.Selection.addSelection(obj)
    Gui.runCommand("Shrinkfold_SheetPanel")
    form = mw.findChild(QtWidgets.QWidget, "SheetPanel")
    result["panel"] = form is not None
    result["codes_map"] = bool(form is not None and form.codesMap.pixmap() is not None
                               and not form.codesMap.pixmap().isNull())
    result["steps"].append("panel")
    from freecad.shrinkfold import panel as panel_mod
    panel = panel_mod.SheetTaskPanel.current
    result["panel_object"] = panel is not None
    # edit patch (0, 2): phi 0.134 -> 0.15, orientation down -> up
    form.rowSpin.setValue(0)
    form.colSpin.setValue(2)
    result["shown_phi"] = form.phiSpin.value()
    form.phiSpin.setValue(0.15)
    form.orientationCombo.setCurrentText("up")
    result["applied"] = panel.apply_code()
    codes = json.load(open(os.path.join(obj.BuildFolder, "codes.json")))
    edited = [p for p in codes["patches"] if (p["row"], p["col"]) == (0, 2)][0]
    result["edited"] = {k: edited[k] for k in ("phi", "orientation", "type")}
    result["overrides"] = json.loads(obj.CodeOverrides)
    # an impossible edit is refused with the CLI's line, the last good build stays
    form.phiSpin.setValue(0.9)
    folder = obj.BuildFolder
    result["refused"] = not panel.apply_code()
    result["refused_status"] = form.statusLabel.text()
    result["kept_folder"] = obj.BuildFolder == folder
    form.phiSpin.setValue(0.15)
    out = panel.export(os.environ["SF_EXPORT"])
    result["exported"] = sorted(os.listdir(out)) if out else None
    result["print_without_port"] = panel.print_job()
    result["print_status"] = form.statusLabel.text()
    result["simulated"] = panel.simulate()
    result["sim_text"] = form.simResult.text()
    result["folded_mesh"] = [o.Name for o in doc.Objects if o.TypeId == "Mesh::Feature"]
    Gui.activeDocument().activeView().viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    result["form"] = form
    QtCore.QTimer.singleShot(2000, guarded(shoot))

def shoot():
    form = result.pop("form")
    result["panel_visible"] = form.isVisible()
    shot = os.environ["SF_SHOT"]
    proc = subprocess.run(["import", "-window", "root", shot], capture_output=True, text=True)
    result["shot"] = proc.returncode == 0 and os.path.isfile(shot)
    result["shot_stderr"] = proc.stderr[-500:]
    warnings_step()

def warnings_step():
    # a design whose build warns: the sheet lists the warnings, the panel shows them
    import freecad.shrinkfold as sf
    from freecad.shrinkfold import panel as panel_mod
    Gui.Control.closeDialog()
    doc = App.ActiveDocument
    bowl = sf.make_sheet(doc, os.environ["SF_WARN_DESIGN"])
    doc.recompute()
    result["warn_status"] = bowl.Status
    result["warn_list"] = list(bowl.Warnings)
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(bowl)
    Gui.runCommand("Shrinkfold_SheetPanel")
    panel = panel_mod.SheetTaskPanel.current
    result["warn_panel_obj"] = panel is not None and panel.obj.Name == bowl.Name
    result["warn_label"] = panel.form.statusLabel.text() if panel is not None else None
    finish()

QtCore.QTimer.singleShot(500, guarded(start))
"""


def test_gui_opens_the_task_panel_and_screenshots_it(tmp_path: Path) -> None:
    for tool in ("xvfb-run", "freecad", "import"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is missing: scripts/install.sh installs freecad, xvfb and magick")
    home = tmp_path / "home"
    install_workbench(home)
    design = tmp_path / "coupons.py"
    design.write_text((ROOT / "designs" / "coupons.py").read_text())
    warn_design = tmp_path / "bowl.py"  # its clamps fall short of the dome's range: a warning
    warn_design.write_text((ROOT / "designs" / "bowl.py").read_text())
    script = tmp_path / "sf_gui_start.py"
    script.write_text(STARTUP)
    result_file = tmp_path / "result.json"
    SHOT.parent.mkdir(exist_ok=True)
    SHOT.unlink(missing_ok=True)
    env = {
        **os.environ,
        "HOME": str(home),
        "QTWEBENGINE_DISABLE_SANDBOX": "1",  # FACTS: the GUI as root
        "SF_DESIGN": str(design),
        "SF_WARN_DESIGN": str(warn_design),
        "SF_RESULT": str(result_file),
        "SF_SHOT": str(SHOT),
        "SF_EXPORT": str(tmp_path / "export"),
    }
    proc = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", "freecad", str(script)],
        env=env,
        capture_output=True,
        text=True,
        errors="replace",
        timeout=600,
    )
    assert result_file.is_file(), f"no result (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
    got = json.loads(result_file.read_text())
    assert "error" not in got, got["error"]
    assert got["workbench"] == "ShrinkfoldWorkbench"
    assert got["status"].startswith("ok"), got["status"]
    assert got["panel"] and got["panel_visible"] and got["panel_object"]
    assert got["codes_map"]  # codes.png of the build is shown
    assert got["shown_phi"] == pytest.approx(0.134)  # the patch's code from codes.json
    assert got["applied"]
    assert got["edited"] == {"phi": 0.15, "orientation": "up", "type": "dual_axis"}
    assert got["overrides"][0]["row"] == 0 and got["overrides"][0]["col"] == 2
    assert got["refused"] and got["kept_folder"]
    assert got["refused_status"].startswith("shrinkfold: error:"), got["refused_status"]
    assert {"flat.step", "masks", "top.sl1", "bottom.sl1"} <= set(got["exported"])
    assert got["print_without_port"] is False
    assert got["print_status"].startswith("shrinkfold: error: --port")
    assert got["simulated"], got.get("sim_text")
    assert "phi designed vs predicted" in got["sim_text"]
    assert got["folded_mesh"]
    assert got["shot"], got["shot_stderr"]
    # the warning design: built (ok), its warnings counted in Status, listed, and on the panel
    assert got["warn_status"].startswith("ok"), got["warn_status"]
    assert "warning" in got["warn_status"] and "(Warnings)" in got["warn_status"]
    assert any("metric_range" in line for line in got["warn_list"]), got["warn_list"]
    assert got["warn_panel_obj"]
    assert got["warn_label"] == "\n".join(got["warn_list"]), got["warn_label"]

    from PIL import Image, ImageStat

    with Image.open(SHOT) as image:
        gray = image.convert("L")
        assert image.size[0] >= 800
        assert ImageStat.Stat(gray).stddev[0] > 10  # not a blank screen
        assert len(gray.getcolors(maxcolors=1 << 16) or range(1 << 16)) > 20

"""The FreeCAD workbench in Debian's real freecadcmd, installed into a temporary HOME.

The feature runs ``shrinkfold build`` in the project's venv (a subprocess of FreeCAD) and shows the
bodies; a recompute after a parameter change rebuilds them; a broken design keeps the last shape.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests.freecad_run import run_freecad

pytestmark = [pytest.mark.freecad, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def install_workbench(home: Path) -> Path:
    """``scripts/install_workbench.sh`` with HOME=home; the linked Mod folder."""
    subprocess.run(
        [str(ROOT / "scripts" / "install_workbench.sh")],
        env={**os.environ, "HOME": str(home)},
        check=True,
        capture_output=True,
    )
    link = home / ".local" / "share" / "FreeCAD" / "Mod" / "shrinkfold"
    assert link.is_symlink() and (link / "package.xml").is_file()
    return link


SHEET = """
import os, shutil
import FreeCAD as App
import freecad.shrinkfold as sf

def bodies(obj):
    return {k: {"volume": v.Volume, "solids": len(v.Solids), "valid": v.isValid()}
            for k, v in sf.body_shapes(obj).items()}

design = os.environ["SF_DESIGN"]
doc = App.newDocument("sheet")
obj = sf.make_sheet(doc, design, samples="one_axis")
props = sorted(obj.PropertiesList)
doc.recompute()
first = {"status": obj.Status, "bodies": bodies(obj), "warnings": list(obj.Warnings)}
obj.samples = "all"              # a design parameter, as the property editor would set it
obj.per_row = 4
doc.recompute()
second = {"status": obj.Status, "bodies": bodies(obj)}
try:
    obj.per_row = "four"             # a wrong type is refused by FreeCAD with the reason
    refused = None
except Exception as exc:
    refused = str(exc)
os.rename(design, design + ".moved")  # the design file moves away: error, last shape kept
obj.touch()                           # a forced recompute (the file is not a property change)
doc.recompute()
third = {"status": obj.Status, "bodies": bodies(obj)}
emit({"module": sf.__file__, "props": props, "first": first, "second": second,
      "refused": refused, "third": third})
"""


def test_sheet_feature_builds_rebuilds_and_keeps_last_good_shape(tmp_path: Path) -> None:
    home = tmp_path / "home"
    link = install_workbench(home)
    design = tmp_path / "coupons.py"
    design.write_text((ROOT / "designs" / "coupons.py").read_text())
    got = run_freecad(SHEET, home, env={"SF_DESIGN": str(design)})
    assert Path(got["module"]).resolve().is_relative_to(ROOT / "freecad" / "shrinkfold")
    assert str(link) in got["module"]  # loaded through the installed Mod folder
    for name in ("samples", "per_row", "gap_cells", "patch_size_mm", "orientation", "axis_deg"):
        assert name in got["props"]  # every build() parameter is a property
    for name in ("DesignFile", "PatchSize", "Calibration", "Printer", "Status"):
        assert name in got["props"]

    first, second, third = got["first"], got["second"], got["third"]
    assert first["status"].startswith("ok"), first["status"]
    assert set(first["bodies"]) == {"film", "resin_bottom"}
    assert all(b["valid"] for b in first["bodies"].values())
    assert second["status"].startswith("ok"), second["status"]
    # the expected volumes are the CLI's own build of the same parameters (a separate process)
    for key, samples in (("first", "one_axis"), ("second", "all")):
        expected = cli_volumes(
            ROOT / "designs" / "coupons.py", tmp_path / key, f"samples={samples}", "per_row=4"
        )
        actual = {k: v["volume"] for k, v in got[key]["bodies"].items()}
        assert actual.keys() == expected.keys()
        for name, volume in expected.items():
            assert actual[name] == pytest.approx(volume, rel=1e-6), (key, name)
    assert second["bodies"]["film"]["volume"] > first["bodies"]["film"]["volume"] * 1.5
    assert got["refused"] and "int" in got["refused"].lower()
    assert third["status"].startswith("shrinkfold: error:") and "no such file" in third["status"]
    assert third["status"].count("\n") == 0
    assert third["bodies"] == second["bodies"]
    # a build's warnings are the CLI's lines, in the Warnings property and counted in the
    # status: the one-axis samples' bare coupon gets no pattern
    assert first["status"].endswith("; 1 warning (Warnings)"), first["status"]
    (line,) = first["warnings"]
    assert line.startswith("shrinkfold: warning: no_pattern at patch (2, 0): one_axis phi 0.062")


def cli_volumes(design: Path, out: Path, *assignments: str) -> dict[str, float]:
    """Body volumes (mm^3) of ``shrinkfold build`` with ``--set`` assignments (build123d)."""
    import sys

    import build123d as bd

    argv = [sys.executable, "-m", "shrinkfold", "build", str(design), "-o", str(out), "--quiet"]
    for item in assignments:
        argv += ["--set", item]
    subprocess.run([*argv, "--skip", "sim,masks,report"], check=True, cwd=ROOT)
    return {c.label: c.volume for c in bd.import_step(out / "flat.step").children}


def test_bad_design_is_reported_in_one_line(tmp_path: Path) -> None:
    home = tmp_path / "home"
    install_workbench(home)
    bad = tmp_path / "bad.py"
    bad.write_text("def build(width: float = 1.0):\n    return 1 / 0\n")
    got = run_freecad(
        """
import os
import FreeCAD as App
import freecad.shrinkfold as sf
doc = App.newDocument("bad")
obj = sf.make_sheet(doc, os.environ["SF_DESIGN"], width=2.5)
doc.recompute()
emit({"status": obj.Status, "width": obj.width, "null": obj.Shape.isNull()})
""",
        home,
        env={"SF_DESIGN": str(bad)},
    )
    assert got["width"] == 2.5 and got["null"]
    assert got["status"].startswith("shrinkfold: error:")
    assert "bad.py line 2: ZeroDivisionError" in got["status"], got["status"]


def test_failed_checks_allowed_reach_the_sheet_as_its_first_warning(tmp_path: Path) -> None:
    """A sheet built with AllowFailedChecks: the build is kept, and the CLI's failed-checks line
    (written because of --allow-failed-checks) comes through the bridge into Warnings."""
    home = tmp_path / "home"
    install_workbench(home)
    design = tmp_path / "coupons.py"
    design.write_text((ROOT / "designs" / "coupons.py").read_text())
    script = """
import os
import FreeCAD as App
import freecad.shrinkfold as sf
doc = App.newDocument("wide")
obj = sf.make_sheet(doc, os.environ["SF_DESIGN"], samples="all", per_row=12)
doc.recompute()
refused = obj.Status
obj.AllowFailedChecks = True
doc.recompute()
emit({"refused": refused, "status": obj.Status, "warnings": list(obj.Warnings),
      "null": obj.Shape.isNull()})
"""
    got = run_freecad(script, home, env={"SF_DESIGN": str(design)})
    # 12 coupons in a row: 230 mm against the default printer's 96 mm field
    assert got["refused"].startswith("shrinkfold: error: check printer_field failed")
    assert got["status"].startswith("ok"), got["status"]
    assert not got["null"]
    first = got["warnings"][0]
    assert first.startswith("shrinkfold: warning: 1 checks failed (written because of "), first
    assert "printer_field" in first and "230.0 x 10.0 mm" in first

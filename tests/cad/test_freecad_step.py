"""The coupon sheet's STEP opens in Debian's FreeCAD with the three named bodies."""

from __future__ import annotations

from pathlib import Path

import pytest

from shrinkfold.layout import read_layout
from tests.freecad_run import run_freecad

pytestmark = pytest.mark.freecad

IMPORT_STEP = """
import os
import FreeCAD
# FreeCAD 0.20.2's STEP importer crashes headless on an assembly unless link groups are off
FreeCAD.ParamGet("User parameter:BaseApp/Preferences/Mod/Import").SetBool("UseLinkGroup", False)
import Import
doc = FreeCAD.newDocument("sheet")
Import.insert(os.environ["SF_STEP"], doc.Name)
bodies = {}
for o in doc.Objects:
    if o.TypeId == "Part::Feature":
        bodies[o.Label] = {"volume": o.Shape.Volume, "solids": len(o.Shape.Solids),
                           "valid": o.Shape.isValid()}
emit(bodies)
"""


def test_step_opens_in_freecad_with_named_bodies(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root = Path(__file__).resolve().parents[2]
    code_doc = tmp_path / "two.json"
    code_doc.write_text(
        '{"version": 1, "patch_size_mm": 10, "patches": ['
        '{"row": 0, "col": 0, "center_mm": [5, 5], "type": "one_axis", "axis_deg": 0,'
        ' "phi": 0.24, "orientation": "up"},'
        '{"row": 0, "col": 1, "center_mm": [15, 5], "type": "dual_axis", "axis_deg": 0,'
        ' "phi": 0.15, "orientation": "down"}]}'
    )
    for source, expected in (
        (root / "designs" / "coupons.py", {"film", "resin_top", "resin_bottom"}),
        (code_doc, {"film", "resin_top", "resin_bottom"}),
    ):
        out = tmp_path / source.stem
        assert cli("build", source, "-o", out, "--quiet").returncode == 0
        bodies = run_freecad(
            IMPORT_STEP, tmp_path / "home", env={"SF_STEP": str(out / "flat.step")}
        )
        assert set(bodies) == expected
        assert all(b["valid"] for b in bodies.values())
    film = bodies["film"]
    cut = read_layout(tmp_path / "two" / "layout.json")
    assert len(cut.registration) == 3  # the film is cut with its registration holes
    assert film["volume"] == pytest.approx(cut.film_area * 0.3, rel=1e-6) and film["solids"] == 1
    assert film["volume"] < 200 * 0.3

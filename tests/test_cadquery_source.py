"""CadQuery scripts (CQ-editor's kind) as SOURCE through ``cadquery.cqgi``, and the sheet as a
``cadquery.Assembly``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shrinkfold.cli import main

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "designs" / "cq_cap.py"


@pytest.mark.slow
def test_cadquery_cap_builds_end_to_end_with_a_set_parameter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cap"
    argv = ["build", str(CAP), "--set", "radius=15", "-o", str(out), "--quiet"]
    assert main([*argv, "--skip", "sim,masks,report"]) == 0
    codes = json.loads((out / "codes.json").read_text())
    patches = codes["patches"]
    # a 30 mm rim instead of 27 mm: more than the default's 9 patches, the rim ones clipped
    assert len(patches) > 9 and codes["patch_size_mm"] == 10.0
    assert any(p["clipped"] for p in patches) and not all(p["clipped"] for p in patches)
    assert {(p["type"], p["orientation"]) for p in patches} == {("dual_axis", "up")}
    # a 30 mm rim 5 mm deep: sphere radius 25 mm, flatter than the bowl's 20.73 mm (phi ~0.112;
    # read on the target over L R g, g the clamps' gain, docs/surface.md)
    phis = [p["phi"] for p in patches]
    assert min(phis) > 0.07 and max(phis) < 0.11
    for body in ("film", "resin_bottom"):
        assert (out / f"{body}.stl").is_file()
    assert json.loads((out / "provenance.json").read_text())["source"] == str(CAP)


def _script(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cq_script.py"
    path.write_text(text)
    return path


def _error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main([*argv, "--quiet"]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_a_failing_cadquery_script_gives_its_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _script(tmp_path, "import cadquery as cq\nsize = 0.0\nscale = 1 / size\n")
    line = _error(["build", str(path), "-o", str(tmp_path / "o")], capsys)
    assert line == f"shrinkfold: error: {path} line 3: ZeroDivisionError: float division by zero"
    path.write_text("import cadquery as cq\nx = (\n")
    line = _error(["build", str(path), "-o", str(tmp_path / "o")], capsys)
    assert line.startswith(f"shrinkfold: error: {path} line ") and "SyntaxError" in line
    assert not (tmp_path / "o").exists()


def test_cadquery_parameters_are_checked_and_a_solid_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line = _error(["build", str(CAP), "--set", "radius=wide"], capsys)
    assert "--set radius=wide" in line and "radius: float = 13.5" in line
    line = _error(["build", str(CAP), "--set", "nosuch=1"], capsys)
    assert "has no parameter 'nosuch'" in line and "depth: float = 5.0" in line
    solid = _script(tmp_path, "import cadquery as cq\nshow_object(cq.Workplane().box(5, 5, 5))\n")
    line = _error(["build", str(solid)], capsys)
    assert "show_object(Solid)" in line and "not a solid" in line
    nothing = _script(tmp_path, "import cadquery as cq\nsize = 3\n")
    assert "showed nothing" in _error(["build", str(nothing)], capsys)


def test_sheet_assembly_has_coloured_bodies() -> None:
    import cadquery as cq
    from shrinkfold.cad import sheet_assembly

    from shrinkfold.calibration import assign_patterns, load_calibration
    from shrinkfold.design import run_design_script
    from shrinkfold.layout import layout_from_codes

    # built here, not read from outputs/ (which only `make regen` writes)
    codes = assign_patterns(
        run_design_script(ROOT / "designs" / "coupons.py").codes(), load_calibration()
    )
    assembly = sheet_assembly(layout_from_codes(codes), name="coupons")
    assert isinstance(assembly, cq.Assembly) and assembly.name == "coupons"
    children = {c.name: c for c in assembly.children}
    assert set(children) == {"film", "resin_top", "resin_bottom"}
    assert children["resin_top"].color.toTuple()[:3] == pytest.approx((0.95, 0.78, 0.15), 1e-3)
    assert all(c.obj.isValid() and c.obj.Volume() > 0 for c in children.values())

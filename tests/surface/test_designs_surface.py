"""The surface designs in ``designs/`` build with their defaults and the default printer, and
give the codes they are meant to; CAD faces load from STEP and BREP files and as design targets."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT, Run

DESIGNS = ROOT / "designs"


def _build(cli: Callable[..., Run], name: str, out: Path, *extra: str) -> dict[str, Any]:
    run = cli("build", DESIGNS / f"{name}.py", "-o", out, "--skip", "sim,masks,report", *extra)
    assert run.returncode == 0, run.stderr
    codes: dict[str, Any] = json.loads((out / "codes.json").read_text())
    return codes


def _checks(out: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((out / "check.json").read_text())
    return doc


@pytest.mark.parametrize("name", ["cylinder", "saddle", "flower", "step_face"])
def test_default_design_builds_and_passes(
    cli: Callable[..., Run], tmp_path: Path, name: str
) -> None:
    run = cli("build", DESIGNS / f"{name}.py", "-o", tmp_path / name)
    assert run.returncode == 0, run.stderr
    checks = _checks(tmp_path / name)
    assert checks["ok"], [c for c in checks["checks"] if not c["ok"]]
    assert any(c["name"] == "flattening" for c in checks["checks"])
    assert (tmp_path / name / "target.ply").is_file()


def test_cylinder_is_one_axis_up_along_its_axis(cli: Callable[..., Run], tmp_path: Path) -> None:
    codes = _build(cli, "cylinder", tmp_path / "c")
    assert {(p["type"], p["orientation"]) for p in codes["patches"]} == {("one_axis", "up")}
    assert all(abs(math.remainder(p["axis_deg"], 180.0)) < 1.5 for p in codes["patches"])
    assert all(0.226 <= p["phi"] <= 0.313 for p in codes["patches"])


def test_cylinder_axis_follows_the_angle(cli: Callable[..., Run], tmp_path: Path) -> None:
    # a rotated rectangle clips the grid's rim patches: the checks may fail, the codes may not
    codes = _build(cli, "cylinder", tmp_path / "c", "--set", "axis_deg=30", "--allow-failed-checks")
    assert {p["type"] for p in codes["patches"]} == {"one_axis"}
    for p in codes["patches"]:
        assert abs(math.remainder(p["axis_deg"] - 30.0, 180.0)) < 1.5, p


def test_flower_folds_both_ways_with_resin_on_both_sides(
    cli: Callable[..., Run], tmp_path: Path
) -> None:
    out = tmp_path / "f"
    codes = _build(cli, "flower", out)
    kinds = {(p["type"], p["orientation"], p["pattern"]["side"]) for p in codes["patches"]}
    assert ("dual_axis", "up", "bottom") in kinds
    assert ("one_axis", "down", "top") in kinds
    assert {p["orientation"] for p in codes["patches"]} == {"up", "down"}
    assert (out / "resin_top.stl").is_file()
    assert (out / "resin_bottom.stl").is_file()


def test_saddle_is_coded_one_axis_with_warnings(cli: Callable[..., Run], tmp_path: Path) -> None:
    out = tmp_path / "s"
    run = cli("build", DESIGNS / "saddle.py", "-o", out, "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    codes = json.loads((out / "codes.json").read_text())
    assert {p["type"] for p in codes["patches"]} == {"one_axis"}
    checks = _checks(out)
    saddles = [c for c in checks["checks"] if c["name"] == "saddle"]
    assert saddles and all(c.get("severity") == "warning" for c in saddles)
    assert checks["ok"]
    # the console names each kind of warning once, and how many more patches have it
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("shrinkfold: warning: saddle")]
    assert len(lines) == 1
    assert lines[0].endswith(f"(and {len(saddles) - 1} more like it) (check.json)")


def test_bowl_warns_that_its_metric_is_out_of_reach(
    cli: Callable[..., Run], tmp_path: Path
) -> None:
    out = tmp_path / "b"
    run = cli("build", DESIGNS / "bowl.py", "-o", out, "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    checks = _checks(out)["checks"]
    [check] = [c for c in checks if c["name"] == "metric_range"]
    assert not check["ok"] and check["severity"] == "warning"
    # the patches' range of the cut within the clamps' reach (surface/flatten.py)
    assert "5.8 % apart" in check["detail"] and "2.0 % is out of reach" in check["detail"]
    assert "the clamps reach 3.7 %" in check["detail"]
    assert f"shrinkfold: warning: metric_range: {check['detail']} (check.json)" in run.stderr
    # and what a fold true to the bowl would need: its conformal flattening's 13.1 %, of
    # which the clamps' 3.7 % give about ln(1.037) / ln(1.131) of its Gaussian curvature
    [reach] = [c for c in checks if c["name"] == "curvature_reach"]
    assert not reach["ok"] and reach["severity"] == "warning"
    assert "13.1 % apart" in reach["detail"] and "about 29 % of" in reach["detail"]
    assert f"shrinkfold: warning: curvature_reach: {reach['detail']} (check.json)" in run.stderr
    [flattening] = [c for c in checks if c["name"] == "flattening"]
    assert flattening["detail"].startswith("each triangle's scale aimed within 3.7 %")
    quiet = cli("build", DESIGNS / "bowl.py", "-o", tmp_path / "q", "--skip", "sim,masks,report",
                "--quiet")  # fmt: skip
    # --quiet silences the progress, not the warnings
    warned = [ln for ln in run.stderr.splitlines() if ln.startswith("shrinkfold: warning:")]
    assert quiet.returncode == 0 and quiet.stderr.splitlines() == warned, quiet.stderr


def test_a_dome_without_clamps_warns_what_it_needs(cli: Callable[..., Run], tmp_path: Path) -> None:
    # --no-clamps on the bowl: no clamp is printed, and the build says what the patches needed;
    # a developable target (the cylinder) gets no such warning
    out = tmp_path / "b"
    run = cli("build", DESIGNS / "bowl.py", "-o", out, "--no-clamps", "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    codes = json.loads((out / "codes.json").read_text())
    assert not any((p.get("pattern") or {}).get("params", {}).get("clamp_mm")
                   for p in codes["patches"])  # fmt: skip
    [check] = [c for c in _checks(out)["checks"] if c["name"] == "metric_range"]
    assert not check["ok"] and check["severity"] == "warning"
    assert check["detail"].startswith("metric control is off (--no-clamps)")
    assert "4.1 % apart" in check["detail"]  # the ARAP cut's (no cut within a clamp's reach)
    assert "shrinkfold: warning: metric_range: metric control is off" in run.stderr
    cyl = tmp_path / "c"
    run = cli(
        "build", DESIGNS / "cylinder.py", "-o", cyl, "--no-clamps", "--skip", "sim,masks,report"
    )
    assert run.returncode == 0, run.stderr
    assert not [c for c in _checks(cyl)["checks"] if c["name"] == "metric_range"]


def _cap_face(a: float = 13.5, h: float = 5.0) -> Any:
    """A spherical cap face (cup opening toward +z) over a disk of radius ``a``, ``h`` deep."""
    from build123d import Align, Cylinder, GeomType, Pos, Sphere

    rho = (a * a + h * h) / (2 * h)
    solid = (Pos(0, 0, rho) * Sphere(rho)) & Cylinder(
        a, h, align=(Align.CENTER, Align.CENTER, Align.MIN)
    )
    return next(f for f in solid.faces() if f.geom_type == GeomType.SPHERE)


def _codes_of(cli: Callable[..., Run], src: Path, tmp_path: Path) -> dict[str, Any]:
    run = cli("codes", src, "-o", tmp_path / "codes.json")
    assert run.returncode == 0, run.stderr
    doc: dict[str, Any] = json.loads((tmp_path / "codes.json").read_text())
    return doc


def test_step_face_loads(cli: Callable[..., Run], tmp_path: Path) -> None:
    from build123d import export_step

    src = tmp_path / "cap.step"
    export_step(_cap_face(), str(src))
    doc = _codes_of(cli, src, tmp_path)
    assert {(p["type"], p["orientation"]) for p in doc["patches"]} == {("dual_axis", "up")}
    assert len(doc["patches"]) == 9


def test_brep_face_loads(cli: Callable[..., Run], tmp_path: Path) -> None:
    from build123d import export_brep

    src = tmp_path / "cap.brep"
    export_brep(_cap_face(), str(src))
    doc = _codes_of(cli, src, tmp_path)
    assert {(p["type"], p["orientation"]) for p in doc["patches"]} == {("dual_axis", "up")}


def test_step_without_faces_is_one_line_error(cli: Callable[..., Run], tmp_path: Path) -> None:
    from build123d import Edge, export_step

    src = tmp_path / "edge.step"
    export_step(Edge.make_line((0, 0, 0), (10, 0, 0)), str(src))
    run = cli("codes", src, "-o", tmp_path / "codes.json")
    assert run.returncode == 1
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("shrinkfold: error:"), run.stderr
    assert "no faces" in lines[0] and "edge.step" in lines[0]
    assert not (tmp_path / "codes.json").exists()


@pytest.mark.parametrize("kind", ["Face", "Shell"])
def test_build123d_target_maps(kind: str) -> None:
    from build123d import Shell

    from shrinkfold import Design

    face = _cap_face()
    target = face if kind == "Face" else Shell([face])
    codes = Design(name=f"cap_{kind}", target=target).codes()
    assert {(p.type, p.orientation) for p in codes.patches} == {("dual_axis", "up")}
    assert codes.outline

"""design.scad renders in Debian's OpenSCAD to the bodies of flat.step (volume within 0.5 %)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from shrinkfold.errors import ShrinkfoldError

REL = 5e-3  # the tolerance on each body's volume


def step_volumes(step: Path) -> dict[str, float]:
    """Volume (mm^3) of each named body of a shrinkfold STEP assembly (build123d import)."""
    import build123d as bd

    assembly = bd.import_step(step)
    return {child.label: child.volume for child in assembly.children}


def stl_volume(stl: Path) -> float:
    """Volume (mm^3) of a closed STL mesh (trimesh; checked watertight)."""
    import trimesh

    mesh = trimesh.load(stl, force="mesh")
    assert mesh.is_watertight, f"{stl} is not closed"
    return float(mesh.volume)


@pytest.mark.parametrize("design", ["coupons", "two_sided", "families"])
def test_scad_bodies_match_step(
    cli: Callable[..., Any], root: Path, tmp_path: Path, design: str
) -> None:
    from shrinkfold.cad.scad import render_stl

    from tests.conftest import codes_doc, families_doc, write_json

    source = {
        "coupons": lambda: root / "designs" / "coupons.py",
        "two_sided": lambda: write_json(tmp_path / "two.json", codes_doc()),
        "families": lambda: write_json(tmp_path / "families.json", families_doc()),
    }[design]()
    out = tmp_path / "out"
    run = cli("build", source, "-o", out, "--quiet", "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    text = (out / "design.scad").read_text()
    for variable in ("film_thickness", "resin_top_thickness", "resin_bottom_thickness"):
        assert f"\n{variable} = " in text
    assert "linear_extrude" in text and "polygon(points" in text
    expected = step_volumes(out / "flat.step")
    wanted = {"film", "resin_bottom", "resin_top"}  # all three print on both sides
    assert set(expected) == wanted
    for body, volume in expected.items():
        stl = render_stl(out / "design.scad", tmp_path / f"{body}.stl", body)
        assert stl_volume(stl) == pytest.approx(volume, rel=REL), body
    # "all" renders the bodies together (they touch at z = 0 and z = t, never overlap)
    together = stl_volume(render_stl(out / "design.scad", tmp_path / "all.stl"))
    assert together == pytest.approx(sum(expected.values()), rel=REL)


def test_scad_thickness_variable_overrides(
    cli: Callable[..., Any], root: Path, tmp_path: Path
) -> None:
    """A -D override of film_thickness scales the film body (the variables are live)."""
    import subprocess

    from shrinkfold.cad.scad import openscad_executable, render_stl

    out = tmp_path / "out"
    assert cli("build", root / "designs" / "coupons.py", "-o", out, "--quiet").returncode == 0
    base = stl_volume(render_stl(out / "design.scad", tmp_path / "a.stl", "film"))
    subprocess.run(
        [
            openscad_executable(),
            "-o",
            str(tmp_path / "b.stl"),
            "-D",
            'body="film"',
            "-D",
            "film_thickness=0.6",
            str(out / "design.scad"),
        ],
        check=True,
        capture_output=True,
    )
    assert stl_volume(tmp_path / "b.stl") == pytest.approx(2 * base, rel=1e-6)


def test_missing_openscad_names_the_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shrinkfold.cad.scad import render_stl

    monkeypatch.setenv("PATH", str(tmp_path))  # an empty PATH: no openscad
    scad = tmp_path / "design.scad"
    scad.write_text("cube(1);\n")
    with pytest.raises(ShrinkfoldError, match="install Debian's 'openscad' package"):
        render_stl(scad, tmp_path / "x.stl")

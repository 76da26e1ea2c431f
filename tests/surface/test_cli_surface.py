"""Surface sources through the real CLI: a good STL goes all the way; each bad input gets its
one-line error, exit 1 and no output folder."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from shrinkfold.surface.mesh import TriSurface
from tests.conftest import ROOT, Run
from tests.surface.shapes import cap, cylinder, write_stl


def _obj(path: Path, V: np.ndarray, F: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in V] + [
        f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_bowl_stl_builds_the_contract_folder(cli: Callable[..., object], tmp_path: Path) -> None:
    src = tmp_path / "bowl.stl"
    write_stl(src, cap())
    run = cli("build", src, "-o", tmp_path / "out", "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out"
    for name in (
        "codes.json",
        "layout.json",
        "check.json",
        "target.ply",
        "distortion.png",
        "codes.svg",
        "flat.step",
    ):
        assert (out / name).is_file(), name
    codes = json.loads((out / "codes.json").read_text())
    assert {p["type"] for p in codes["patches"]} == {"dual_axis"}
    assert codes["outline"]
    checks = json.loads((out / "check.json").read_text())
    assert checks["ok"] and any(c["name"] == "flattening" for c in checks["checks"])
    import trimesh

    target = trimesh.load(str(out / "target.ply"), process=False)
    assert len(target.faces) > 100


def test_codes_of_a_cylinder_in_cm(cli: Callable[..., object], tmp_path: Path) -> None:
    s = cylinder(12.0, 30.0)
    src = tmp_path / "cyl.stl"
    write_stl(src, TriSurface(s.vertices / 10.0, s.faces, "cm"))
    run = cli("codes", src, "-o", tmp_path / "codes.json", "--units", "cm")
    assert run.returncode == 0, run.stderr
    doc = json.loads((tmp_path / "codes.json").read_text())
    assert {p["type"] for p in doc["patches"]} == {"one_axis"}
    assert all(p["pattern"]["kind"] == "bars" for p in doc["patches"])


def _ascii_stl(path: Path, V: np.ndarray, F: np.ndarray) -> None:
    import trimesh

    trimesh.Trimesh(V, F, process=False).export(str(path), file_type="stl_ascii")


def test_an_ascii_stl_reads_whole(tmp_path: Path) -> None:
    from shrinkfold.surface.loaders import stl

    c = cap()
    path = tmp_path / "cap.stl"
    _ascii_stl(path, c.vertices, c.faces)
    assert path.read_bytes().startswith(b"solid")
    assert len(stl.load(path).faces) == len(c.faces)
    named = tmp_path / "named.stl"  # a solid's name in UTF-8 (bytes >= 127) is still ASCII STL
    text = path.read_bytes().split(b"\n", 1)
    named.write_bytes("solid Schale_größe".encode() + b"\n" + text[1])
    assert len(stl.load(named).faces) == len(c.faces)


BAD_CASES = 16  # len(_bad_cases(...)); test_every_bad_case_is_run holds the two together


def test_every_bad_case_is_run(tmp_path: Path) -> None:
    assert len(_bad_cases(tmp_path)) == BAD_CASES


def _bad_cases(tmp: Path) -> list[tuple[Path, list[str], str]]:
    c = cap()
    V, F = c.vertices, c.faces
    cases: list[tuple[Path, list[str], str]] = []
    # NaN in a vertex
    Vn = V.copy()
    Vn[17] = np.nan
    from shrinkfold.surface.outputs import ply_bytes

    (tmp / "nan.ply").write_bytes(ply_bytes(TriSurface(Vn, F, "nan")))
    cases.append((tmp / "nan.ply", [], "NaN or infinite coordinate in vertex 17"))
    # face referencing a missing vertex
    p = _obj(tmp / "missing.obj", V, F)
    p.write_text(p.read_text() + f"f 1 2 {len(V) + 5}\n")
    cases.append((p, [], "face references vertex"))
    # metres
    m = tmp / "metres.stl"
    write_stl(m, TriSurface(V / 1000.0, F, "m"))
    cases.append((m, [], "is the file in metres? pass --units m"))
    # a millimetre file read in metres: refused at once (it used to lay out millions of patches)
    mm = tmp / "millimetres.stl"
    write_stl(mm, TriSurface(V, F, "mm"))
    cases.append((mm, ["--units", "m"], "is the file in millimetres? pass --units mm"))
    # two components
    two = tmp / "two.stl"
    write_stl(
        two, TriSurface(np.r_[V, V + np.array((40.0, 0.0, 0.0))], np.r_[F, F + len(V)], "two")
    )
    cases.append((two, [], "2 components"))
    # closed surface: a box
    import trimesh

    box = tmp / "box.stl"
    trimesh.creation.box((20, 20, 5)).export(str(box))
    cases.append((box, [], "closed surface: no boundary to flatten"))
    # non-manifold edge: a fin glued on an interior edge
    a, b = F[len(F) // 2][:2]
    fin = np.r_[V, [V[a] + np.array((0.0, 0.0, 5.0))]]
    nm = tmp / "fin.stl"
    write_stl(nm, TriSurface(fin, np.r_[F, [[a, b, len(V)]]], "fin"))
    cases.append((nm, [], "non-manifold edge"))
    # a hole
    center = int(np.argmin(np.linalg.norm(V[:, :2], axis=1)))
    holed = F[~(center == F).any(axis=1)]
    h = tmp / "hole.stl"
    write_stl(h, TriSurface(V, holed, "hole"))
    cases.append((h, [], "2 boundary loops"))
    # empty and truncated STL
    (tmp / "empty.stl").write_bytes(b"")
    cases.append((tmp / "empty.stl", [], "empty file"))
    trunc = tmp / "trunc.stl"
    trunc.write_bytes(b"\0" * 80 + struct.pack("<I", 100) + b"\0" * 120)
    cases.append((trunc, [], "truncated binary STL"))
    ascii_stl = tmp / "ascii.stl"
    _ascii_stl(ascii_stl, V, F)
    half = tmp / "half_ascii.stl"
    half.write_bytes(ascii_stl.read_bytes()[: ascii_stl.stat().st_size // 2])
    cases.append((half, [], "truncated ASCII STL: it ends without an 'endsolid' line"))
    # a PLY header without the y coordinate (trimesh's reader raised a bare KeyError)
    no_y = tmp / "no_y.ply"
    no_y.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n0\n1\n2\n3 0 1 2\n"
    )
    cases.append((no_y, [], "cannot read as PLY: the header has no property 'y'"))
    cut = tmp / "cut_header.ply"
    cut.write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    cases.append((cut, [], "PLY header without 'end_header'"))
    # patch larger than the part, beyond the calibration
    small = tmp / "small.stl"
    write_stl(small, TriSurface(V * 0.25, F, "small"))
    cases.append((small, ["--patch-size", "10"], "larger than the part"))
    deep = tmp / "deep.stl"
    write_stl(deep, cylinder(4.5, 0.0, 30.0, 12.0))
    cases.append((deep, [], "curve beyond calibration 'default' at 10 mm patches"))
    # a spiral ramp of 1.15 turns: laid flat, its annulus overlaps itself
    t, r = np.meshgrid(np.linspace(0, 2.3 * np.pi, 200), np.linspace(12, 20, 12), indexing="ij")
    ramp = np.c_[(r * np.cos(t)).ravel(), (r * np.sin(t)).ravel(), (1.5 * t).ravel()]
    idx = np.arange(ramp.shape[0]).reshape(t.shape)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    spiral = tmp / "spiral.stl"
    write_stl(spiral, TriSurface(ramp, np.r_[np.c_[a, b, c], np.c_[a, c, d]], "spiral"))
    cases.append((spiral, [], "its flattened outline crosses itself (boundary edges"))
    return cases


@pytest.mark.parametrize("index", range(BAD_CASES))
def test_bad_surface_inputs(cli: Callable[..., object], tmp_path: Path, index: int) -> None:
    src, extra, message = _bad_cases(tmp_path)[index]
    out = tmp_path / "out"
    run = cli("build", src, "-o", out, *extra)
    assert run.returncode == 1, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("shrinkfold: error:")]
    assert len(errors) == 1 and errors[0] == lines[-1], run.stderr
    assert message in errors[0], errors[0]
    assert "Traceback" not in run.stderr
    assert not out.exists()


def test_a_broken_step_file_gets_one_line_quoting_the_reader(
    cli: Callable[..., Run], tmp_path: Path
) -> None:
    """OCCT prints its parse errors on fd 1, past --quiet: they go into the error line."""
    text = (ROOT / "designs" / "data" / "cap.step").read_bytes()
    broken = tmp_path / "broken.step"
    broken.write_bytes(text[: len(text) // 2])
    run = cli("codes", broken, "-o", tmp_path / "codes.json", "--quiet")
    assert run.returncode == 1 and run.stdout == "", run.stdout
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"shrinkfold: error: {broken}"), run.stderr
    assert "the STEP reader said:" in lines[0] and "\x1b" not in lines[0]
    assert not (tmp_path / "codes.json").exists()


def test_units_on_a_step_file_are_ignored_with_a_warning(
    cli: Callable[..., Run], tmp_path: Path
) -> None:
    """A STEP file carries its units: --units cm cannot scale it, and says so in one line."""
    step = ROOT / "designs" / "data" / "cap.step"
    plain = cli("codes", step, "-o", tmp_path / "mm.json", "--quiet")
    assert plain.returncode == 0 and "warning" not in plain.stderr, plain.stderr
    run = cli("codes", step, "-o", tmp_path / "cm.json", "--units", "cm", "--quiet")
    assert run.returncode == 0, run.stderr
    assert run.stderr.strip().splitlines() == [
        f"shrinkfold: warning: {step}: --units cm ignored: a STEP file carries its own units, "
        "which OCCT's reader converts to mm"
    ]
    assert (tmp_path / "cm.json").read_text() == (tmp_path / "mm.json").read_text()

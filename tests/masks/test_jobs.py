"""The masks stage of a build: masks, SL1 jobs, job.json, outline, registration, job inspect."""

from __future__ import annotations

import configparser
import hashlib
import io
import json
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from shrinkfold.masks.profile import load_profile
from shrinkfold.masks.registration import CLEARANCE_MM
from shrinkfold.masks.sl1 import CONFIG_KEYS, PRUSA_KEYS, read_sl1
from shrinkfold.masks.stage import write_masks

from shrinkfold.layout import cross_section, read_layout
from tests.conftest import Run
from tests.masks.conftest import DESIGNS


def ini(data: bytes) -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string("[job]\n" + data.decode())
    return parser["job"]


def test_coupons_build_writes_masks_and_one_job_per_resin_side(built: dict[str, Path]) -> None:
    out = built["coupons"]
    layout = json.loads((out / "layout.json").read_text())
    for side in ("top", "bottom"):
        has = bool(layout["resin"][side])
        assert (out / f"{side}.sl1").exists() == has
        assert (out / f"{side}.job.json").exists() == has
        assert (out / "masks" / side).exists() == has
    assert (out / "bottom.sl1").exists()  # the coupons carry their patterns on the bottom
    assert (out / "outline.svg").exists() and (out / "outline.dxf").exists()
    check = json.loads((out / "check.json").read_text())
    assert any(c["name"] == "mask_area" and c["ok"] for c in check["checks"])


@pytest.mark.parametrize("design", DESIGNS)
def test_sl1_opens_with_zip_and_ini_readers(built: dict[str, Path], design: str) -> None:
    out = built[design]
    profile = load_profile()
    for job in sorted(out.glob("*.sl1")):
        side = job.stem
        with zipfile.ZipFile(job) as zf:
            assert zf.testzip() is None
            config = ini(zf.read("config.ini"))
            prusa = ini(zf.read("prusaslicer.ini"))
            for key in CONFIG_KEYS:
                assert key in config
            for key in PRUSA_KEYS:
                assert key in prusa
            assert config["jobDir"] == side
            assert prusa["display_mirror_x"] == "0" and prusa["display_mirror_y"] == "0"
            assert prusa["display_orientation"] == "landscape"
            assert prusa["printer_technology"] == "SLA"
            assert int(prusa["display_pixels_x"]) == profile.display_pixels_x
            assert float(prusa["display_width"]) == pytest.approx(profile.field_mm[0])
            assert float(config["layerHeight"]) == profile.layer_height_mm
            n = int(config["numFast"]) + int(config["numSlow"])
            assert n == 2  # 0.1 mm resin / 0.05 mm layers
            files = sorted((out / "masks" / side).glob("*.png"))
            assert [f.name for f in files] == [f"{i:05d}.png" for i in range(n)]
            for i, f in enumerate(files):
                assert zf.read(f"{side}{i:05d}.png") == f.read_bytes()  # byte for byte
                img = Image.open(f)
                assert img.mode == "L" and img.size == (1920, 1080)
            assert any(name.startswith("thumbnail/") for name in zf.namelist())
            ours = json.loads(zf.read("shrinkfold.json"))
        assert ours == json.loads((out / f"{side}.job.json").read_text())
        assert ours["frame"]["mirror_x"] == (side == "bottom")
        for entry, f in zip(ours["layers"], files, strict=True):
            assert entry["sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()


@pytest.mark.parametrize("design", DESIGNS)
def test_mask_area_matches_polygon_area_on_every_layer(built: dict[str, Path], design: str) -> None:
    out = built[design]
    layout = read_layout(out / "layout.json")
    pitch = load_profile().pitch_mm
    for side in ("top", "bottom"):
        if not layout.resin[side]:
            continue
        expected = layout.resin_area(side)  # the prism's every slice is the layout's polygons
        for f in sorted((out / "masks" / side).glob("*.png")):
            grey = np.asarray(Image.open(f), dtype=np.int64)
            area = grey.sum() / 255 * pitch * pitch
            assert abs(area - expected) / expected < 1e-3, (side, f.name)


def test_bottom_masks_are_the_layout_seen_from_above_mirrored(built: dict[str, Path]) -> None:
    """The bottom image (from the CAD slices) flipped in x equals the layout's own polygons
    rasterised as seen from above, centred on the part."""
    from shrinkfold.masks.frame import Frame
    from shrinkfold.masks.raster import rasterize

    out = built["coupons"]
    layout = read_layout(out / "layout.json")
    x0, y0, x1, y1 = layout.bounds()
    above = Frame(((x0 + x1) / 2, (y0 + y1) / 2), 0.05, (1920, 1080), mirror_x=False)
    rings = [
        above.to_pixels(r)
        for reg in layout.resin["bottom"]
        for p in reg.polygons
        for r in p.rings()
    ]
    expected = rasterize(rings, above.shape).astype(int)
    mask = np.asarray(Image.open(out / "masks" / "bottom" / "00000.png"), dtype=int)
    assert np.abs(mask[:, ::-1] - expected).max() <= 1
    assert np.abs(mask - expected).max() == 255  # the coupons are not mirror-symmetric


def test_registration_holes_are_film_holes_clear_of_resin(built: dict[str, Path]) -> None:
    for design in DESIGNS:
        out = built[design]
        doc = json.loads((out / "layout.json").read_text())
        holes = doc["registration"]
        assert len(holes) == 3, design
        layout = read_layout(out / "layout.json")
        film = cross_section(layout.pieces)
        resin = cross_section(p for s in layout.resin.values() for r in s for p in r.polygons)
        import manifold3d as mf

        for h in holes:
            disc = mf.CrossSection.circle(h["diameter_mm"] / 2 + CLEARANCE_MM - 1e-3, 64)
            disc = disc.translate((h["x"], h["y"]))
            assert (disc - film).area() < 1e-6, (design, h)  # inside the film with clearance
            assert (disc ^ resin).area() < 1e-6, (design, h)  # never on resin
        svg = (out / "outline.svg").read_text()
        assert svg.count('class="registration"') == 3
        import ezdxf

        doc_dxf = ezdxf.readfile(out / "outline.dxf")
        circles = doc_dxf.modelspace().query("CIRCLE")
        assert sorted((round(c.dxf.center.x, 3), round(c.dxf.center.y, 3)) for c in circles) == (
            sorted((round(h["x"], 3), round(h["y"], 3)) for h in holes)
        )
        polylines = doc_dxf.modelspace().query("LWPOLYLINE")
        assert len(polylines) == sum(1 + len(p.holes) for p in layout.pieces)
        job = json.loads(next(out.glob("*.job.json")).read_text())
        assert len(job["registration"]) == 3


def test_job_inspect(built: dict[str, Path], cli: Callable[..., Run]) -> None:
    job = built["coupons"] / "bottom.sl1"
    text = cli("job", "inspect", job)
    assert text.returncode == 0, text.stderr
    assert "2 layers of 0.05 mm" in text.stdout
    assert "registration hole 2" in text.stdout and "field use" in text.stdout
    res = cli("job", "inspect", job, "--json")
    info = json.loads(res.stdout)
    layout = read_layout(built["coupons"] / "layout.json")
    assert info["layers"] == 2
    assert [e["exposure_s"] for e in info["per_layer"]] == [12.0, 8.0]
    for e in info["per_layer"]:
        assert e["area_mm2"] == pytest.approx(layout.resin_area("bottom"), rel=1e-3)
    w, h = info["field"]["lit_mm"]
    assert w <= 70.0 + 1e-9 and h <= 50.0 + 1e-9
    assert info["part_mm"] == [70.0, 50.0]


def _damaged(tmp_path: Path, job: Path, kind: str) -> Path:
    data = job.read_bytes()
    bad = tmp_path / f"{kind}.sl1"
    if kind == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif kind == "foreign":
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("hello.txt", "not a job")
        bad.write_bytes(buf.getvalue())
    elif kind == "text":
        bad.write_text("G28\n")
    elif kind == "missing_slice":
        buf = io.BytesIO()
        with zipfile.ZipFile(job) as src, zipfile.ZipFile(buf, "w") as zf:
            for name in src.namelist():
                if name != "bottom00001.png":
                    zf.writestr(name, src.read(name))
        bad.write_bytes(buf.getvalue())
    elif kind == "corrupt_member":
        with zipfile.ZipFile(job) as src:
            info = src.getinfo("bottom00000.png")
        start = info.header_offset + 30 + len(info.filename) + 40
        bad.write_bytes(
            data[:start] + bytes(b ^ 0xFF for b in data[start : start + 8]) + data[start + 8 :]
        )
    return bad


@pytest.mark.parametrize(
    ("kind", "needle"),
    [
        ("truncated", "not a zip file, or truncated"),
        ("foreign", "no config.ini"),
        ("text", "not a zip file"),
        ("missing_slice", "promises 2 slices"),
        ("corrupt_member", "damaged zip"),
    ],
)
def test_bad_jobs_get_one_line(
    built: dict[str, Path], tmp_path: Path, cli: Callable[..., Run], kind: str, needle: str
) -> None:
    bad = _damaged(tmp_path, built["coupons"] / "bottom.sl1", kind)
    for args in (("job", "inspect", bad), ("print", bad, "--port", "/dev/null")):
        res = cli(*args)
        assert res.returncode == 1, res
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("shrinkfold: error: "), res.stderr
        assert needle in lines[0] and str(bad) in lines[0]


def test_masks_command_refuses_a_too_big_part_and_a_bad_layer_height(
    built: dict[str, Path], tmp_path: Path, cli: Callable[..., Run]
) -> None:
    import shutil

    out = tmp_path / "copied"  # not the design's name: the report must keep the design's
    shutil.copytree(built["coupons"], out)
    before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}
    text = (Path(__file__).resolve().parents[2] / "templates/printers/mipsl_1080p.toml").read_text()
    small = tmp_path / "small.toml"
    small.write_text(text.replace("display_pixels_x = 1920", "display_pixels_x = 1000"))
    res = cli("masks", out, "--printer", small)
    assert res.returncode == 1
    assert "20.00 mm too wide (" in res.stderr and "too tall" not in res.stderr
    odd = tmp_path / "odd.toml"
    odd.write_text(text.replace("layer_height_mm = 0.05", "layer_height_mm = 0.03"))
    res = cli("masks", out, "--printer", odd)
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1
    assert re.search(r"does not divide the (top|bottom) resin thickness 0\.1 mm", res.stderr)
    assert "use a layer height of 0.025 or 0.03333 mm" in res.stderr
    after = {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}
    assert after == before  # nothing half-written
    from shrinkfold.report.html import write_report

    write_report(out, "coupons")  # the fixture's build skipped the report: it is redrawn below
    assert "mipsl_1080p" in (out / "report.html").read_text()
    res = cli("masks", out, "--printer", "mipsl_4k")
    assert res.returncode == 0, res.stderr
    assert Image.open(out / "masks" / "bottom" / "00000.png").size == (3840, 2160)

    # the record follows: check.json's printer_field, and the report (where there is one)
    def field_detail() -> str:
        checks = json.loads((out / "check.json").read_text())["checks"]
        return next(c["detail"] for c in checks if c["name"] == "printer_field")

    assert "'mipsl_4k' field 192 x 108 mm" in field_detail()
    page = (out / "report.html").read_text()
    assert "mipsl_4k" in page and "mipsl_1080p" not in page
    assert "<title>shrinkfold report: coupons</title>" in page  # the design's, not the folder's
    # and masks OUT without --printer keeps the build's printer, not the default one
    res = cli("masks", out)
    assert res.returncode == 0, res.stderr
    assert Image.open(out / "masks" / "bottom" / "00000.png").size == (3840, 2160)
    assert "'mipsl_4k'" in field_detail()


def test_a_profile_file_given_relative_to_another_folder_stays_the_builds(
    built: dict[str, Path], tmp_path: Path, cli: Callable[..., Run]
) -> None:
    import shutil

    out = tmp_path / "copied"
    shutil.copytree(built["coupons"], out)
    text = (Path(__file__).resolve().parents[2] / "templates/printers/mipsl_4k.toml").read_text()
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "lab_bench.toml").write_text(text.replace('name = "mipsl_4k"', 'name = "lab_bench"'))
    res = cli("masks", out, "--printer", "lab_bench.toml", cwd=bench)
    assert res.returncode == 0, res.stderr
    recorded = json.loads((out / "bottom.job.json").read_text())["printer"]["source"]
    assert recorded == str((bench / "lab_bench.toml").resolve())
    res = cli("masks", out)  # from tmp_path, neither the build's folder nor the profile's
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "bottom.job.json").read_text())["printer"]["name"] == "lab_bench"
    assert Image.open(out / "masks" / "bottom" / "00000.png").size == (3840, 2160)


def test_a_side_without_resin_gets_no_job(built: dict[str, Path], tmp_path: Path) -> None:
    import dataclasses

    layout = read_layout(built["coupons"] / "layout.json")
    bare = dataclasses.replace(layout, resin={"top": (), "bottom": ()})
    checks = write_masks(tmp_path, bare, load_profile(), lambda _: None)
    assert [c.ok for c in checks] == [True]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outline.dxf", "outline.svg"]


def test_read_sl1_round_trip(built: dict[str, Path]) -> None:
    job = read_sl1(built["coupons"] / "bottom.sl1")
    assert job.layers == 2 and job.pixels == (1920, 1080)
    assert job.pitch_mm == pytest.approx(0.05)
    settings: dict[str, Any] = job.settings or {}
    assert settings["gcode"]["layers"][0][0] == "G1 Z3.0500 F300"

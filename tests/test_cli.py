"""The command line: bad input gets one line and exit 1, outputs are atomic, --help is light."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT, codes_doc, write_json

COUPONS = ROOT / "designs" / "coupons.py"


def assert_one_line_error(run, *needles: str) -> None:  # type: ignore[no-untyped-def]
    assert run.returncode == 1, (run.returncode, run.stderr)
    lines = run.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("shrinkfold: error: ")]
    assert len(errors) == 1, run.stderr
    assert "Traceback" not in run.stderr
    for needle in needles:
        assert needle in errors[0], errors[0]


def test_help_does_not_import_the_cad_stack() -> None:
    code = (
        "import sys, contextlib, io\n"
        "from shrinkfold.cli import make_parser\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    make_parser().parse_args(['--help'])\n"
        "heavy = ('OCP', 'build123d', 'cadquery', 'manifold3d', 'numpy')\n"
        "heavy = [m for m in heavy if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_build_codes_file_writes_the_contract_folder(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    src = write_json(tmp_path / "some_codes.json", codes_doc())
    run = cli("build", src)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "build" / "some_codes"
    assert run.stdout.strip() == str(Path("build") / "some_codes")
    names = {p.name for p in out.iterdir()}
    assert {
        "codes.json",
        "layout.json",
        "flat.step",
        "film.stl",
        "resin_top.stl",
        "resin_bottom.stl",
        "check.json",
        "codes.svg",
        "codes.png",
        "calibration.toml",
        "provenance.json",
    } <= names
    codes = json.loads((out / "codes.json").read_text())
    assert codes["patches"][0]["pattern"]["kind"] == "bars"
    assert codes["calibration"]["sha256"]
    assert json.loads((out / "check.json").read_text())["ok"] is True
    assert not [p for p in tmp_path.joinpath("build").iterdir() if p.name.startswith(".")]


BAD_CODES = {
    "malformed": ('{"version": 1,,}', "line 1 column 15: malformed JSON"),
    "version": (codes_doc(version=3), "codes version 3 is not supported"),
    "calibration": (codes_doc(calibration="nosuch"), "calibration 'nosuch': no such file"),
    "patch_size_range": (
        codes_doc(
            patch_size_mm=25.0, patches=[{**codes_doc()["patches"][0], "center_mm": [12.5, 12.5]}]
        ),
        "patch size 25 mm: calibration 'default' was measured on 10 mm units",
    ),
    "type": (
        codes_doc(patches=[{**codes_doc()["patches"][0], "type": "saddle"}]),
        "patch (0, 0): field 'type' is \"saddle\"",
    ),
    "axis": (
        codes_doc(patches=[{**codes_doc()["patches"][0], "axis_deg": 200}]),
        "patch (0, 0): field 'axis_deg' 200 is outside [0, 180)",
    ),
    "nan": (
        '{"version": 1, "patch_size_mm": 10, "patches": [{"row": 0, "col": 0, '
        '"center_mm": [5, 5], "type": "one_axis", "phi": NaN, "orientation": "up"}]}',
        "patch (0, 0): field 'phi' is nan",
    ),
    "negative": (
        codes_doc(patches=[{**codes_doc()["patches"][0], "phi": -0.2}]),
        "field 'phi' must be >= 0",
    ),
    "beyond": (
        codes_doc(patches=[{**codes_doc()["patches"][0], "phi": 0.4}]),
        "patch (0, 0): phi 0.400 is beyond the one_axis calibration range",
    ),
    "duplicate": (
        codes_doc(patches=[codes_doc()["patches"][0], codes_doc()["patches"][0]]),
        "patch (0, 0): duplicate (row, col)",
    ),
    "patch_size": (codes_doc(patch_size_mm=0), "field 'patch_size_mm' must be > 0"),
    "dots_pitch": (
        codes_doc(
            patches=[
                codes_doc()["patches"][0],
                {
                    **codes_doc()["patches"][1],
                    "pattern": {
                        "kind": "dots",
                        "side": "top",
                        "bar_width_mm": 0.8,
                        "params": {"pitch_mm": -2},
                    },
                },
            ]
        ),
        "patch (0, 1) pattern: field 'params.pitch_mm' must be > 0, got -2",
    ),
    "dash": (
        codes_doc(
            patches=[
                {
                    **codes_doc()["patches"][0],
                    "pattern": {
                        "kind": "bars",
                        "side": "bottom",
                        "bar_width_mm": 0.8,
                        "params": {"dash_mm": 0.4, "gap_mm": 1.0},
                    },
                }
            ]
        ),
        "patch (0, 0) pattern: field 'params.dash_mm' 0.4 mm is below the 0.5 mm",
    ),
    "dots_one_axis": (
        codes_doc(
            patches=[
                {
                    **codes_doc()["patches"][0],
                    "pattern": {
                        "kind": "dots",
                        "side": "bottom",
                        "bar_width_mm": 0.8,
                        "params": {"pitch_mm": 2.0},
                    },
                }
            ]
        ),
        "patch (0, 0): pattern kind 'dots' does not fit a one_axis patch",
    ),
    "thin_bar": (
        codes_doc(
            patches=[
                {
                    **codes_doc()["patches"][0],
                    "pattern": {"kind": "bars", "side": "bottom", "bar_width_mm": 0.3},
                }
            ]
        ),
        "check min_feature failed at patch (0, 0): bars width 0.300 mm",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CODES))
def test_bad_codes_files(cli, tmp_path: Path, case: str) -> None:  # type: ignore[no-untyped-def]
    content, needle = BAD_CODES[case]
    src = tmp_path / f"{case}.json"
    src.write_text(content if isinstance(content, str) else json.dumps(content))
    out = tmp_path / "out"
    out.mkdir()
    (out / "previous.txt").write_text("the last good build")
    run = cli("build", src, "-o", out)
    assert_one_line_error(run, str(src) if case != "thin_bar" else "check", needle)
    assert [p.name for p in out.iterdir()] == ["previous.txt"]  # untouched
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_allow_failed_checks_writes_and_reports(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    thin = {"kind": "bars", "side": "bottom", "bar_width_mm": 0.3}  # an explicit 0.3 mm bar
    doc = codes_doc(patches=[{**codes_doc()["patches"][0], "pattern": thin}])
    src = write_json(tmp_path / "thin.json", doc)
    assert_one_line_error(cli("build", src), "min_feature", "0.300 mm")
    run = cli("build", src, "--allow-failed-checks")
    assert run.returncode == 0
    check = json.loads((tmp_path / "build" / "thin" / "check.json").read_text())
    assert check["ok"] is False
    assert [c["patch"] for c in check["checks"] if c["name"] == "min_feature" and not c["ok"]] == [
        [0, 0]
    ]
    # the console says so, in the first of its warning lines (the workbench shows the same)
    first = next(ln for ln in run.stderr.splitlines() if ln.startswith("shrinkfold: warning:"))
    assert (
        first.startswith("shrinkfold: warning: ") and "checks failed (written because of" in first
    )
    assert "check min_feature failed at patch (0, 0)" in first


def test_patch_size_option_must_be_positive(cli) -> None:  # type: ignore[no-untyped-def]
    assert_one_line_error(cli("build", COUPONS, "--patch-size", "-2"), "--patch-size -2")
    assert_one_line_error(cli("build", COUPONS, "--set", "patch_size_mm=0"), "patch size 0 mm")


def test_bad_calibration_files(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    text = (ROOT / "shrinkfold" / "data" / "calibration" / "default.toml").read_text()
    flat = tmp_path / "flat.toml"
    flat.write_text(text.replace("bar_width_mm = 2.0", "bar_width_mm = 1.2", 1))
    assert_one_line_error(
        cli("build", COUPONS, "--calibration", flat),
        "one_axis row 5 ('v'): bar_width_mm 1.2 is not above",
    )
    lacking = tmp_path / "lacking.toml"
    lacking.write_text(text.replace("width_mm = 8.68\n", "", 1))
    assert_one_line_error(
        cli("build", COUPONS, "--calibration", lacking),
        "one_axis row 3: column 'width_mm' is missing",
    )


def test_design_script_errors_name_file_and_line(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    syntax = tmp_path / "syntax.py"
    syntax.write_text("def build(:\n    pass\n")
    assert_one_line_error(cli("build", syntax), f"{syntax} line 1: SyntaxError")
    raises = tmp_path / "raises.py"
    raises.write_text(
        "from shrinkfold import Design\n\n\ndef build(n: int = 1) -> Design:\n    return 1 / 0\n"
    )
    assert_one_line_error(
        cli("build", raises), f"{raises} line 5: ZeroDivisionError: division by zero"
    )
    wrong = tmp_path / "wrong.py"
    wrong.write_text("def build(n: int = 1):\n    return 42\n")
    assert_one_line_error(cli("build", wrong), "build() returned int, not a shrinkfold.Design")
    nobuild = tmp_path / "nobuild.py"
    nobuild.write_text("x = 1\n")
    assert_one_line_error(cli("build", nobuild), "defines no build(**params)")


def test_set_is_checked_against_the_signature(cli) -> None:  # type: ignore[no-untyped-def]
    assert_one_line_error(
        cli("build", COUPONS, "--set", "colour=red"), "no parameter 'colour'", "per_row: int = 4"
    )
    assert_one_line_error(
        cli("build", COUPONS, "--set", "per_row=many"), "--set per_row=many: must be int"
    )
    assert_one_line_error(
        cli("build", COUPONS, "--set", "samples=some"), "must be one of all, one_axis, dual_axis"
    )
    assert_one_line_error(cli("build", COUPONS, "--set", "per_row"), "expected NAME=VALUE")
    assert_one_line_error(  # not the nan the design's arithmetic would make of it
        cli("build", COUPONS, "--set", "axis_deg=inf"), "--set axis_deg=inf: must be a finite"
    )


def test_set_changes_the_design(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli(
        "build",
        COUPONS,
        "-o",
        tmp_path / "one",
        "--set",
        "samples=one_axis",
        "--set",
        "per_row=6",
        "--printer",
        "mipsl_4k",
        "--quiet",
    )
    assert run.returncode == 0, run.stderr
    # quiet: no progress, only the bare coupon's warning
    assert [ln.split(":")[2].strip() for ln in run.stderr.splitlines()] == [
        "no_pattern at patch (0, 0)"
    ]
    codes = json.loads((tmp_path / "one" / "codes.json").read_text())
    assert {p["type"] for p in codes["patches"]} == {"one_axis"}
    assert max(p["col"] for p in codes["patches"]) == 10


def test_missing_or_folder_source(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    assert_one_line_error(cli("build", tmp_path / "nope.py"), "nope.py: no such file")
    assert_one_line_error(cli("build", tmp_path), "is a folder")
    surface = tmp_path / "bowl.stl"
    surface.write_text("solid x\nendsolid x\n")
    assert_one_line_error(cli("build", surface), "no triangles")


def test_usage_errors_exit_2(cli) -> None:  # type: ignore[no-untyped-def]
    run = cli("build")
    assert run.returncode == 2 and "usage" in run.stderr
    assert cli("frobnicate").returncode == 2


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_and_quiet_work_before_or_after_the_command(where: str) -> None:
    from shrinkfold.cli import make_parser

    for flag in ("--quiet", "--debug"):
        command = ["build", "designs/bowl.py"]
        argv = [flag, *command] if where == "before" else [*command, flag]
        args = make_parser().parse_args(argv)
        assert getattr(args, flag[2:]) is True
        other = "debug" if flag == "--quiet" else "quiet"
        assert getattr(args, other) is False
    plain = make_parser().parse_args(["build", "designs/bowl.py"])
    assert plain.quiet is False and plain.debug is False


def test_quiet_before_the_command_silences_the_progress(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    codes = tmp_path / "c.json"
    assert cli("codes", COUPONS, "-o", codes).returncode == 0
    build = ("build", codes, "-o", tmp_path / "out", "--skip", "sim,masks,report")
    loud = cli(*build)
    assert loud.returncode == 0 and "] layout:" in loud.stderr, loud.stderr
    quiet = cli("--quiet", *build)
    assert quiet.returncode == 0, quiet.stderr
    # no progress; the warnings stay (the bare coupon has no pattern), the same as without it
    warned = [ln for ln in loud.stderr.splitlines() if ln.startswith("shrinkfold: warning:")]
    assert warned and quiet.stderr.splitlines() == warned, quiet.stderr


def test_new_writes_a_design_that_builds(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli("new", "my_sheet")
    assert run.returncode == 0 and (tmp_path / "my_sheet.py").exists()
    assert "my_sheet" in (tmp_path / "my_sheet.py").read_text()
    assert_one_line_error(cli("new", "my_sheet"), "already exists")
    assert_one_line_error(cli("new", "x", "--template", "nope"), "no such template")
    build = cli("build", "my_sheet.py", "--quiet", "--set", "rows=1")
    assert build.returncode == 0, build.stderr
    assert (tmp_path / "build" / "my_sheet" / "flat.step").exists()


def test_codes_command_writes_resolved_codes(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli("codes", COUPONS, "-o", tmp_path / "c.json")
    assert run.returncode == 0, run.stderr
    doc = json.loads((tmp_path / "c.json").read_text())
    assert len(doc["patches"]) == 12 and all("pattern" in p for p in doc["patches"])


def test_a_misspelt_codes_field_is_one_warning_line(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    doc = codes_doc()
    doc["patches"][0]["axis_degs"] = doc["patches"][0].pop("axis_deg")
    src = write_json(tmp_path / "typo.json", doc)
    run = cli("build", src, "-o", tmp_path / "out", "--skip", "sim,masks", "--quiet")
    assert run.returncode == 0, run.stderr
    warned = [ln for ln in run.stderr.splitlines() if ln.startswith("shrinkfold: warning:")]
    assert warned == [
        f"shrinkfold: warning: {src}: unknown fields ignored: patch (0, 0) 'axis_degs' (misspelt?)"
    ], run.stderr
    assert "Warning" not in run.stderr  # shrinkfold's line, not Python's warnings format


def test_a_clipped_flag_the_outline_contradicts_is_taken_from_it(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # the triangle keeps a quarter of patch (0, 0) and three quarters of (0, 1), both "whole"
    doc = codes_doc(outline=[{"outer": [[0, 0], [20, 0], [20, 10]]}])
    for patch in doc["patches"]:
        patch["clipped"] = False
    src = write_json(tmp_path / "tri.json", doc)
    run = cli("codes", src, "-o", tmp_path / "c.json")
    assert run.returncode == 0, run.stderr
    warned = [ln for ln in run.stderr.splitlines() if ln.startswith("shrinkfold: warning:")]
    assert warned == [
        f"shrinkfold: warning: {src}: 'clipped' disagrees with the outline at patch (0, 0) says "
        f"false, 75 mm^2 of its square is not film, (0, 1) says false, 25 mm^2 of its square "
        f"is not film: taken from the outline"
    ], run.stderr
    written = json.loads((tmp_path / "c.json").read_text())["patches"]
    assert [p["clipped"] for p in written] == [True, True]
    doc["outline"] = None  # no outline: the union of the squares, nothing clipped
    doc["patches"][0]["clipped"] = True
    run = cli("codes", write_json(tmp_path / "squares.json", doc), "-o", tmp_path / "s.json")
    assert run.returncode == 0, run.stderr
    assert "at patch (0, 0) says true, its square is all film: taken" in run.stderr
    assert not json.loads((tmp_path / "s.json").read_text())["patches"][0]["clipped"]


def test_element_edge_is_checked_before_any_stage(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    for bad in ("0", "nan", "-1"):
        run = cli("build", COUPONS, "-o", out, "--element-mm", bad, sim=True)
        assert_one_line_error(run, f"--element-mm {bad}", "must be a finite number > 0")
        assert "CAD:" not in run.stderr  # refused before the first stage, not at the mesh
        assert not out.exists() and not list(tmp_path.glob(".out.tmp-*"))
    # simulate OUT refuses it before reading the folder (0 used to fall back to 0.5 mm)
    assert_one_line_error(cli("simulate", tmp_path, "--element-mm", "0"), "--element-mm 0")


def test_unwritable_output_paths_name_the_path(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    blocker = tmp_path / "taken.json"
    blocker.write_text("{}")
    run = cli("build", COUPONS, "-o", blocker / "out", "--skip", "sim,masks")
    assert_one_line_error(run, f"{blocker / 'out'}: cannot write here", f"({blocker})")
    folder = tmp_path / "a_folder"
    folder.mkdir()
    run = cli("codes", COUPONS, "-o", folder)
    assert_one_line_error(run, f"{folder}: is a folder")
    assert "internal error" not in run.stderr and ".tmp" not in run.stderr
    assert list(folder.iterdir()) == []


def test_outputs_get_the_umask_modes(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import os
    import stat

    old = os.umask(0o027)  # the subprocess inherits it (not the usual 022: a test that can fail)
    try:
        out = tmp_path / "out"
        assert cli("build", COUPONS, "-o", out, "--skip", "sim,masks").returncode == 0
        codes = tmp_path / "codes.json"
        assert cli("codes", COUPONS, "-o", codes).returncode == 0
    finally:
        os.umask(old)
    # tempfile makes its folders 0700 and files 0600; the renamed outputs must not stay so
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
    assert stat.S_IMODE((out / "codes.json").stat().st_mode) == 0o640
    assert stat.S_IMODE(codes.stat().st_mode) == 0o640


def test_sigterm_cleans_up_like_ctrl_c(tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "bowl"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shrinkfold",
            "build",
            str(ROOT / "designs" / "bowl.py"),
            "-o",
            str(out),
            "--skip",
            "masks",
        ],
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".bowl.tmp-*")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob(".bowl.tmp-*")), "the build never made its temporary folder"
    time.sleep(1.0)  # into the CAD or the simulation, where the folder has files
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.strip().splitlines()[-1].startswith("shrinkfold: error: terminated (SIGTERM)")
    assert not out.exists() and not list(tmp_path.glob(".bowl.*")), list(tmp_path.iterdir())

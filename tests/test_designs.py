"""Every design in designs/ builds, in a subprocess, and matches its golden summary."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shrinkfold.regen import build_summary, compare
from tests.conftest import ROOT

DESIGNS = sorted((ROOT / "designs").glob("*.py"))


def test_there_are_designs() -> None:
    assert {p.stem for p in DESIGNS} >= {"coupons", "usc_letters"}


@pytest.mark.parametrize("script", DESIGNS, ids=lambda p: p.stem)
def test_design_builds_and_matches_golden(cli, tmp_path: Path, script: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / script.stem
    run = cli("build", script, "-o", out, "--allow-failed-checks")
    assert run.returncode == 0, run.stderr
    summary = build_summary(out)
    diff = compare(script.stem, summary)
    assert not diff, diff
    golden = json.loads((ROOT / "tests" / "golden" / f"{script.stem}.json").read_text())
    assert golden["check"]["ok"] is True  # shipped designs pass their checks


def test_design_docstrings_carry_a_figure() -> None:
    for script in DESIGNS:
        text = script.read_text()
        # a design script has build(); a CadQuery script (run through cqgi) has show_object()
        assert text.startswith('"""') and ("def build(" in text or "show_object(" in text), script


def test_coupon_sheet_reproduces_table_2() -> None:
    from shrinkfold.design import run_design_script

    codes = run_design_script(ROOT / "designs" / "coupons.py").codes()
    by_label = {p.label: p for p in codes.patches}
    assert len(by_label) == 12
    assert by_label["1-ii 0.5 mm"].pattern.bar_width_mm == 0.5  # type: ignore[union-attr]
    assert by_label["1-ii 0.5 mm"].phi == pytest.approx(0.226)
    assert by_label["2-vi 5 mm"].pattern.kind == "cross"  # type: ignore[union-attr]
    assert by_label["2-vi 5 mm"].phi == pytest.approx(0.192)


def test_builds_are_deterministic(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    script = ROOT / "designs" / "usc_letters.py"
    for name in ("a", "b"):
        assert cli("build", script, "-o", tmp_path / name, "--quiet").returncode == 0
    for f in ("codes.json", "layout.json", "check.json", "codes.svg", "codes.png", "film.stl"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f

"""Reading coupon measurements for ``shrinkfold calibrate`` (``sim/calibrate.py``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from shrinkfold.sim.calibrate import rows_from_csv

from shrinkfold.errors import ShrinkfoldError
from tests.conftest import ROOT, Run

HEADER = "pattern,sample,bar_width_mm,depth_mm,width_mm,curvature"
GOOD = ["one_axis,i,0.0,0.60,9.63,0.062", "one_axis,ii,1.0,2.07,8.68,0.238"]


def _csv(tmp_path: Path, *rows: str) -> Path:
    path = tmp_path / "m.csv"
    path.write_text("# my coupons, 2026-12\n\n" + "\n".join([HEADER, *rows]) + "\n")
    return path


def test_the_template_is_table_2_and_what_the_shipped_calibration_holds() -> None:
    import tomllib

    rows = rows_from_csv(ROOT / "templates" / "calibration" / "coupons.csv")
    shipped = tomllib.loads((ROOT / "shrinkfold/data/calibration/default.toml").read_text())
    for ptype in ("one_axis", "dual_axis"):
        widths = [float(r["bar_width_mm"]) for r in rows[ptype]]
        phis = [float(r["curvature"]) for r in rows[ptype]]
        assert widths == [row["bar_width_mm"] for row in shipped[ptype]]
        assert phis == [row["curvature"] for row in shipped[ptype]]


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("one_axis,iii,1.5,abc,8.5,0.25", "line 6: depth_mm 'abc' is not a number"),
        ("one_axis,iii,1.5,2.1,8.5", "line 6: 5 fields, the header has 6"),
        ("one_axis,iii,1.5,2.1,8.5,0.25,2.0", "line 6: 7 fields, the header has 6"),
        ("one_axis,iii,1.5,2.1,nan,0.25", "line 6: width_mm nan must be a finite number > 0"),
        ("one_axis,iii,-1,2.1,8.5,0.25", "line 6: bar_width_mm -1 must be a finite number >= 0"),
        ("triple_axis,iii,1.5,2.1,8.5,0.25", "line 6: pattern 'triple_axis'"),
    ],
)
def test_a_bad_row_names_its_line_in_the_file(tmp_path: Path, bad: str, message: str) -> None:
    """Line numbers count the file's lines, comments and blank lines included."""
    path = _csv(tmp_path, *GOOD, bad)
    with pytest.raises(ShrinkfoldError) as err:
        rows_from_csv(path)
    assert str(err.value).startswith(f"{path}: {message}"), str(err.value)
    assert len(rows_from_csv(_csv(tmp_path, *GOOD))["one_axis"]) == 2


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ((GOOD[0], "one_axis,ii,1.0,2.07,8.68,0.3"), "line 5: curvature 0.3 is not depth/width"),
        (
            (*GOOD, "one_axis,iii,0.8,2.2,8.5,0.259"),
            "line 6 ('iii'): bar_width_mm 0.8 is not above the previous row's 1",
        ),
        (("one_axis,i,0.5,0.60,9.63,0.062", GOOD[1]), "line 4: the first one_axis row must be"),
    ],
)
def test_a_row_the_calibration_refuses_names_its_line_in_the_file(
    cli: Callable[..., Run], tmp_path: Path, rows: tuple[str, ...], message: str
) -> None:
    dual = ["dual_axis,i,0.0,0.61,13.82,0.044", "dual_axis,ii,0.5,0.90,13.0,0.069"]
    path = _csv(tmp_path, *rows, *dual)
    run = cli("calibrate", path, "-o", tmp_path / "mine.toml", "--max-evals", "0")
    assert run.returncode == 1, run
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert run.stderr.startswith(f"shrinkfold: error: {path}: {message}"), run.stderr
    assert not (tmp_path / "mine.toml").exists()

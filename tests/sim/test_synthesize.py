"""``calibrate --synthesize``: the shipped lookup is what the command makes (issue 7)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from shrinkfold.sim.caliper import CaliperReading
from shrinkfold.sim.fit import CouponResult
from shrinkfold.sim.synthesize import map_phi, transfer_curve

from shrinkfold.calibration import SHIPPED_DIR, load_calibration
from shrinkfold.lookup import min_feature_mm
from shrinkfold.rules import MIN_FEATURE_MM


def _row(ptype: str, predicted: float, measured: float) -> CouponResult:
    return CouponResult(ptype, "x", 1.0, measured, CaliperReading(predicted, 1.0, 10.0), True)


def test_transfer_curve_maps_table_rows_onto_their_measurements() -> None:
    rows = [
        _row("one_axis", 0.062, 0.062),
        _row("one_axis", 0.212, 0.226),
        _row("one_axis", 0.250, 0.238),
        _row("one_axis", 0.249, 0.250),
    ]
    curve = transfer_curve(rows, "one_axis")
    # sorted by prediction, kept where both still rise: the (0.250, 0.238) row is dropped
    assert curve == ([0.062, 0.212, 0.249], [0.062, 0.226, 0.25])
    assert map_phi(0.212, curve) == pytest.approx(0.226)
    assert map_phi(0.137, curve) == pytest.approx(0.144)  # halfway
    assert map_phi(0.30, curve) == pytest.approx(0.301)  # beyond: shifted by the end error


def test_shipped_lookup_is_regenerated_by_one_command(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "mine.toml"
    run = cli("calibrate", "-o", out, "--synthesize", "--max-evals", "0", "--quiet")
    assert run.returncode == 0, run.stderr
    shipped = tomllib.loads((SHIPPED_DIR / "default.toml").read_text())["lookup"]
    made = tomllib.loads(out.read_text())["lookup"]
    assert made.keys() == shipped.keys()
    for ptype in shipped:
        assert [f["label"] for f in made[ptype]] == [f["label"] for f in shipped[ptype]]
        for a, b in zip(made[ptype], shipped[ptype], strict=True):
            assert a["values"] == b["values"] and a["pattern"] == b["pattern"]
            assert a["phi"] == pytest.approx(b["phi"], abs=2e-3)
    # and the metric control's clamp table (docs/patterns.md)
    shipped_clamp = tomllib.loads((SHIPPED_DIR / "default.toml").read_text())["clamp"]
    made_clamp = tomllib.loads(out.read_text())["clamp"]
    assert made_clamp["edge_mm"] == shipped_clamp["edge_mm"]
    assert made_clamp["shrink"] == pytest.approx(shipped_clamp["shrink"], abs=1e-4)
    # every member prints: all features and gaps >= 0.5 mm
    for fams in load_calibration().lookup.families.values():  # type: ignore[union-attr]
        for fam in fams:
            for v in fam.values:
                assert min_feature_mm(fam.pattern_json(v, "bottom"), 10.0) >= MIN_FEATURE_MM

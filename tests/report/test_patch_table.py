"""The report's patch table: phi designed against both readings of the fold."""

from __future__ import annotations

from typing import Any

from shrinkfold.report.html import PHI_TOLERANCE, _patch_rows


def _codes(*phis: float) -> dict[str, Any]:
    return {
        "patches": [
            {
                "row": 0,
                "col": k,
                "type": "one_axis",
                "axis_deg": 30.0,
                "orientation": "up",
                "phi": phi,
                "pattern": {"kind": "bars", "side": "bottom"},
            }
            for k, phi in enumerate(phis)
        ]
    }


def test_the_difference_is_taken_against_the_arc_where_there_is_one() -> None:
    off = 2 * PHI_TOLERANCE
    metrics = {
        "patches": [
            # a bend gathered under one bar: deep on the caliper, its arc on the design
            {"row": 0, "col": 0, "phi_design": 0.145, "phi_predicted": 0.145 + off,
             "phi_arc": 0.146},
            # the paper's bars: no arc, the caliper is what Table 2 measured
            {"row": 0, "col": 1, "phi_design": 0.240, "phi_predicted": 0.240 + off},
            # an arc off the design is marked even when the caliper agrees
            {"row": 0, "col": 2, "phi_design": 0.145, "phi_predicted": 0.145,
             "phi_arc": 0.145 - off},
        ]
    }  # fmt: skip
    table, n_off = _patch_rows(_codes(0.145, 0.240, 0.145), metrics)
    assert n_off == 2
    rows = table.split("<tr")[2:]  # after the header
    assert 'class="off"' not in rows[0] and "+0.001" in rows[0]
    assert f"{0.145 + off:.3f}" in rows[0] and "0.146" in rows[0]
    assert 'class="off"' in rows[1] and f"+{off:.3f}" in rows[1] and "—" in rows[1]
    assert 'class="off"' in rows[2] and f"-{off:.3f}" in rows[2]
    assert "φ predicted (arc)" in table and "φ predicted (caliper)" in table

"""The report's patch table: phi designed against both readings of the fold."""

from __future__ import annotations

import re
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
    head = re.findall(r"<th>(.*?)</th>", table)
    rows = [re.findall(r"<td>(.*?)</td>", row) for row in table.split("<tr")[2:]]
    marked = ['class="off"' in row for row in table.split("<tr")[2:]]
    caliper, arc, diff = (
        head.index(h) for h in ("φ predicted (caliper)", "φ predicted (arc)", "Δφ")
    )
    assert [(r[caliper], r[arc], r[diff]) for r in rows] == [
        (f"{0.145 + off:.3f}", "0.146", "+0.001"),
        (f"{0.240 + off:.3f}", "—", f"+{off:.3f}"),
        ("0.145", f"{0.145 - off:.3f}", f"-{off:.3f}"),
    ]
    assert marked == [False, True, True]


def test_a_clipped_patch_without_a_reading_says_why() -> None:
    codes = _codes(0.145, 0.240)
    codes["patches"][1]["clipped"] = True  # under 90 % film: metrics lists no reading for it
    metrics = {"patches": [{"row": 0, "col": 0, "phi_design": 0.145, "phi_predicted": 0.150}]}
    table, _ = _patch_rows(codes, metrics)
    rows = [re.findall(r"<td>(.*?)</td>", row) for row in table.split("<tr")[2:]]
    head = re.findall(r"<th>(.*?)</th>", table)
    caliper = head.index("φ predicted (caliper)")
    assert [r[caliper] for r in rows] == ["0.150", "— (clipped)"]
    assert "less than 90 % film is not read" in table
    unsimulated, _ = _patch_rows(codes, None)  # no fold at all: no reason to give per patch
    assert "(clipped)" not in unsimulated

"""Patch benchmark: the in-plane shrink and the caliper phi of lone dual-axis coupons.

Metric control (docs/patterns.md) sets each patch's in-plane shrink with a two-sided clamp,
chosen from the calibration's ``[clamp]`` table of *bare* coupons. This prints what the bending
patterns do to that shrink, and what a clamp does to their bending, on lone 10 mm coupons with
the shipped material: the bare film, the paper's crosses, each synthesized dual-axis family
member, clamps alone, and crosses under clamps. ``shrink`` is sqrt(folded / flat mid-surface
area) (linear), ``delta`` its excess over the bare film, ``phi_sim`` the simulator's caliper
reading (before the lookup's transfer onto Table 2). About 20 s on 2 cores. A 9 mm
clamp covers the whole of every cross (its arms end 0.5 mm from the patch's edges), so its rows
are the clamp alone.

    python bench/patch_shrink.py [--element-mm 0.5] [--json]

With ``--json`` the last stdout line is one JSON object: ``{"rows": [{"pattern", "clamp_mm",
"shrink", "delta", "phi_sim", "converged"}, ...], "seconds"}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from typing import Any

from shrinkfold.sim.fit import CouponSimulator
from shrinkfold.sim.stage import material_from_calibration
from shrinkfold.sim.synthesize import DEFAULT_FAMILIES

from shrinkfold.calibration import load_calibration
from shrinkfold.codes import CLAMP_PARAM, Pattern, parse_pattern
from shrinkfold.lookup import with_field

PATCH_MM = 10.0
#: The paper's cross widths (Table 2's dual-axis rows), mm.
CROSS_WIDTHS_MM = (1.0, 2.0, 3.0, 4.0, 5.0)
#: Clamp edges tried alone and over crosses of CLAMPED_CROSS_MM, mm.
CLAMP_EDGES_MM = (4.0, 7.0, 9.0)
CLAMPED_CROSS_MM = (1.0, 3.0, 5.0)


def cases() -> Iterator[tuple[str, float, Pattern]]:
    """(label, clamp edge, pattern) of every coupon the benchmark folds."""
    yield "bare film", 0.0, Pattern()
    for w in CROSS_WIDTHS_MM:
        yield f"cross {w:g} mm", 0.0, Pattern("cross", "bottom", w)
    for spec in DEFAULT_FAMILIES:
        if spec.ptype != "dual_axis":
            continue
        for value in spec.values_10mm:
            doc = {**with_field(spec.template, spec.vary, value), "side": "bottom"}
            yield f"{spec.label}, {spec.vary} {value:g}", 0.0, parse_pattern(doc, "bench")
    for e in CLAMP_EDGES_MM:
        yield "clamp alone", e, Pattern(params={CLAMP_PARAM: e})
        for w in CLAMPED_CROSS_MM:
            yield f"cross {w:g} mm", e, Pattern("cross", "bottom", w, params={CLAMP_PARAM: e})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--element-mm", type=float, default=0.5)
    parser.add_argument("--json", action="store_true", help="print one JSON line last")
    args = parser.parse_args(argv)
    cal = load_calibration()
    material = material_from_calibration(cal)
    sim = CouponSimulator(
        PATCH_MM, cal.film_thickness_mm, cal.resin_thickness_mm, args.element_mm, tol=1e-5
    )
    started = time.monotonic()
    rows: list[dict[str, Any]] = []
    bare = None
    print(f"{'pattern':44s} {'clamp':>6s} {'shrink':>7s} {'delta':>8s} {'phi_sim':>7s}")
    for label, clamp, pattern in cases():
        shrink, reading, converged = sim.simulate_shrink(pattern, material)
        bare = shrink if bare is None else bare
        row = {
            "pattern": label,
            "clamp_mm": clamp,
            "shrink": round(shrink, 5),
            "delta": round(shrink - bare, 5),
            "phi_sim": round(reading.phi, 4),
            "converged": converged,
        }
        rows.append(row)
        flag = "" if converged else "  (not converged)"
        print(
            f"{label:44s} {clamp:6.1f} {shrink:7.4f} {shrink - bare:+8.4f} "
            f"{reading.phi:7.3f}{flag}",
            flush=True,
        )
    seconds = time.monotonic() - started
    print(f"{len(rows)} coupons in {seconds:.1f} s")
    if args.json:
        print(json.dumps({"rows": rows, "seconds": round(seconds, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

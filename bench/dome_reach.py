"""How much of a dome's Gaussian curvature the film's metric control can give, and how far from
the target a dome with only that much lies (docs/patterns.md, "The reach, on the conformal
flattening").

A fold that follows its cut's lengths has the cut's metric times exp(2 f), f the log of the
patch's in-plane shrink against the bare film's. Clamps change the shrink equally in every
direction, so such a fold is true to the target only where the cut is a conformal map of it,
and f must then range over the conformal flattening's scale range
(shrinkfold/surface/flatten.py ``conformal_range``). The clamps give f a range of ln(g_max)
only (the shipped ``[clamp]`` table: 0.9843 / 0.9494), and scaling f down to it scales the
Gaussian curvature K = -exp(-2 f) lap f by ln(g_max) / ln(range)
(shrinkfold/surface/metric.py ``curvature_share``).

For each spherical cap (a design's defaults: its rim diameter and depth), this prints the
conformal range, that share, and the Hausdorff distance (max / mean, mm; sim/metrics.py
``fold_distance``, aligned) between the target and the cap of the same geodesic radius whose
Gaussian curvature is the share of the target's (the "reach cap"), against issue 7's target
of 2 % / 0.5 % of the diameter. It is not a strict floor: a fold need not be a cap, and the
film strains a little against its rest lengths (the closed loop's gentle bowl came to
1.527 / 0.639 mm against the reach cap's 1.676 / 0.816), but it says how far the target is
beyond what the film's metric can follow.

    python bench/dome_reach.py [--json]

With ``--json`` the last stdout line is one JSON object: ``{"designs": [{"design",
"diameter_mm", "depth_mm", "conformal_range", "reach", "curvature_share", "cap_max_mm",
"cap_mean_mm", "target_max_mm", "target_mean_mm"}, ...]}``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from shrinkfold.sim.metrics import fold_distance

from shrinkfold.calibration import load_calibration
from shrinkfold.design import design_parameters, script_build_function
from shrinkfold.surface.analytic import HeightField, disk
from shrinkfold.surface.flatten import flatten
from shrinkfold.surface.metric import curvature_share
from shrinkfold.surface.validate import validate_surface

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ("bowl", "gentle_bowl")


def cap(sphere_mm: float, geodesic_mm: float, spacing_mm: float = 0.5) -> HeightField:
    """The spherical cap of radius ``sphere_mm`` whose pole-to-rim arc is ``geodesic_mm``."""
    rim = sphere_mm * math.sin(geodesic_mm / sphere_mm)

    def z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return sphere_mm - np.sqrt(np.maximum(sphere_mm**2 - x * x - y * y, 0.0))

    return HeightField(z, disk(rim), spacing_mm)


def reach_row(name: str, gain_max: float) -> dict[str, Any]:
    """The figures of design ``name``'s cap (its build() defaults)."""
    build = script_build_function(ROOT / "designs" / f"{name}.py")
    defaults = {p.name: p.default for p in design_parameters(build)}
    diameter = float(defaults["diameter_mm"])
    depth = float(defaults["depth_mm"])
    a = diameter / 2
    sphere = (a * a + depth * depth) / (2 * depth)
    geodesic = sphere * math.asin(a / sphere)
    target = validate_surface(cap(sphere, geodesic).triangulate(name), "mm")
    conformal = flatten(target).conformal_range
    share = curvature_share(conformal, gain_max)
    reachable = validate_surface(cap(sphere / math.sqrt(share), geodesic).triangulate(name), "mm")
    near = fold_distance(reachable.vertices, reachable.faces, target.vertices, target.faces)
    return {
        "design": name,
        "diameter_mm": diameter,
        "depth_mm": depth,
        "conformal_range": round(conformal, 4),
        "reach": round(gain_max, 4),
        "curvature_share": round(share, 3),
        "cap_max_mm": round(near.max_mm, 3),
        "cap_mean_mm": round(near.mean_mm, 3),
        "target_max_mm": round(0.02 * diameter, 3),
        "target_mean_mm": round(0.005 * diameter, 3),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--json", action="store_true", help="end with one JSON line")
    args = parser.parse_args(argv)
    table = load_calibration().clamp
    if table is None:
        parser.error("the shipped calibration has no [clamp] table")
    gain_max = table.most / table.bare
    rows = [reach_row(name, gain_max) for name in DESIGNS]
    print(
        f"{'design':12} {'dome':>12} {'conformal':>10} {'reach':>7} {'K share':>8} "
        f"{'reach cap':>15} {'issue 7 target':>15}"
    )
    for r in rows:
        print(
            f"{r['design']:12} {r['diameter_mm']:5g} x {r['depth_mm']:<4g} "
            f"{100 * (r['conformal_range'] - 1):9.1f}% {100 * (r['reach'] - 1):6.1f}% "
            f"{r['curvature_share']:8.2f} {r['cap_max_mm']:7.3f}/{r['cap_mean_mm']:.3f} "
            f"{r['target_max_mm']:9.3f}/{r['target_mean_mm']:.3f}"
        )
    if args.json:
        print(json.dumps({"designs": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Closed-loop benchmark: issue 7's designs built with ``--optimize``, against issue 7's targets.

Each design is built as ``shrinkfold build designs/NAME.py --optimize --skip masks,report``
would build it (in a temporary folder), and the figures come from its ``metrics.json``
(``optimization``): the open loop's and the optimised fold's Hausdorff max and mean (mm), the
ratio of the maxima, the build's final fold over the heating ramp (``hausdorff_mm``), the
other cut the loop kept if any (sim/optimize.py ``optimize``: the cut stretched along a one-axis
part's axis, or a dome's ARAP cut), the loop's seconds and why it stopped. The targets (issue
7), judged on the loop's figures:

- the paper's bowl and flower: the optimised max at most half the open loop's;
- the gentle bowl (diameter 50 mm) and the gentle cylinder (radius 12 mm): max within 2 % and
  mean within 0.5 % of the diameter (1.0 / 0.25 mm and 0.48 / 0.12 mm). Their loops are given
  that 2 % as the tolerance (the loop's default is 2 % of the target's extent from above,
  44.8 mm for the cylinder's strip).

The time target (a 50 mm part in at most 2 minutes on 2 cores) is the gentle bowl's row.
About 4.5 minutes on 2 cores for the four designs (the gentle cylinder runs its loop twice,
from the mapper's cut and from the cut stretched along its axis, and the bowl from its cut
within the clamps' reach and from the ARAP one).

    python bench/optimize_bench.py [NAME ...] [--json]

With ``--json`` the last stdout line is one JSON object: ``{"designs": [{"design",
"open_max_mm", "open_mean_mm", "max_mm", "mean_mm", "ratio", "tolerance_mm", "final_max_mm",
"final_mean_mm", "cut_stretch", "cut_flattening", "seconds", "stop", "target", "met"}, ...],
"seconds"}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shrinkfold.build import BuildOptions, build

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Target:
    """Issue 7's target for one design: a ratio of the maxima, or a diameter's shares."""

    ratio: float | None = None  # optimised max at most open max / ratio
    diameter_mm: float | None = None  # max within 2 %, mean within 0.5 % of it

    @property
    def tolerance_mm(self) -> float | None:
        return None if self.diameter_mm is None else 0.02 * self.diameter_mm

    def describe(self) -> str:
        if self.ratio is not None:
            return f"max / {self.ratio:g}"
        assert self.diameter_mm is not None
        return f"max <= {0.02 * self.diameter_mm:.3g}, mean <= {0.005 * self.diameter_mm:.3g}"

    def met(self, open_max: float, max_mm: float, mean_mm: float) -> bool:
        if self.ratio is not None:
            return max_mm * self.ratio <= open_max
        assert self.diameter_mm is not None
        return max_mm <= 0.02 * self.diameter_mm and mean_mm <= 0.005 * self.diameter_mm


TARGETS: dict[str, Target] = {
    "bowl": Target(ratio=2.0),
    "flower": Target(ratio=2.0),
    "gentle_bowl": Target(diameter_mm=50.0),
    "gentle_cylinder": Target(diameter_mm=24.0),
}


def run_design(name: str, folder: Path) -> dict[str, Any]:
    """Build ``designs/NAME.py`` with the loop into ``folder``; its row of figures."""
    target = TARGETS[name]
    options = BuildOptions(
        out=folder / name,
        skip=frozenset({"masks", "report"}),
        optimize=True,
        tolerance_mm=target.tolerance_mm,
        argv=["bench/optimize_bench.py", name],
    )
    build(ROOT / "designs" / f"{name}.py", options)
    metrics = json.loads((folder / name / "metrics.json").read_text(encoding="utf-8"))
    opt = metrics["optimization"]
    open_loop, best = opt["open_loop"]["hausdorff_mm"], opt["optimized"]["hausdorff_mm"]
    return {
        "design": name,
        "open_max_mm": open_loop["max"],
        "open_mean_mm": open_loop["mean"],
        "max_mm": best["max"],
        "mean_mm": best["mean"],
        "ratio": round(open_loop["max"] / best["max"], 3),
        "tolerance_mm": opt["tolerance_mm"],
        "final_max_mm": metrics["hausdorff_mm"]["max"],
        "final_mean_mm": metrics["hausdorff_mm"]["mean"],
        "cut_stretch": opt.get("cut_stretch"),
        "cut_flattening": opt.get("cut_flattening"),
        "seconds": round(float(opt["seconds"]), 1),
        "stop": opt["stop"],
        "target": target.describe(),
        "met": target.met(open_loop["max"], best["max"], best["mean"]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("designs", nargs="*", metavar="NAME", help=f"of {', '.join(TARGETS)}")
    parser.add_argument("--json", action="store_true", help="end with one JSON line")
    args = parser.parse_args(argv)
    names = args.designs or list(TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        parser.error(f"unknown design {unknown[0]!r}; one of {', '.join(TARGETS)}")
    started = time.monotonic()
    rows = []
    with tempfile.TemporaryDirectory(prefix="optimize_bench_") as tmp:
        for name in names:
            print(f"{name}: building with --optimize ...", file=sys.stderr, flush=True)
            rows.append(run_design(name, Path(tmp)))
    print(
        f"{'design':16} {'open max/mean':>14} {'optimised':>14} {'ratio':>6} {'final':>14} "
        f"{'loop s':>7}  {'target':28} {'met':4} stop"
    )
    for r in rows:
        stretch, flattening = r["cut_stretch"], r["cut_flattening"]
        cut = (
            f" (cut {stretch['factor']:.4f} x along {stretch['axis_deg']:g} deg)"
            if stretch
            else f" (cut from the {flattening} flattening)"
            if flattening
            else ""
        )
        print(
            f"{r['design']:16} {r['open_max_mm']:6.3f}/{r['open_mean_mm']:<7.3f} "
            f"{r['max_mm']:6.3f}/{r['mean_mm']:<7.3f} {r['ratio']:5.2f}x "
            f"{r['final_max_mm']:6.3f}/{r['final_mean_mm']:<7.3f} {r['seconds']:7.1f}  "
            f"{r['target']:28} {'yes' if r['met'] else 'no':4} {r['stop']}{cut}"
        )
    if args.json:
        print(json.dumps({"designs": rows, "seconds": round(time.monotonic() - started, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``make regen``: rebuild every design into ``outputs/`` and compare with the golden summaries.

A summary is what a person would check by hand, rounded so that it is stable across machines:
the STEP's named bodies with their volumes and bounding boxes (read back from the STEP itself),
patch counts per type and pattern kind, resin areas per side, and the check status. STEP bytes are
never compared. The mask stage adds its pixel counts. The fold simulation is not part of it: it
would make ``make regen`` take many minutes, and the fold's figures are held by the simulator's
own tests instead (tests/sim: Table 2 within its targets on ``designs/coupons.py``, the
Hausdorff figures against Metro's), which fail where a change moves them.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from shrinkfold.build import BuildOptions, build
from shrinkfold.errors import ShrinkfoldError, atomic_write_text
from shrinkfold.paths import PACKAGE_DIR

ROOT = PACKAGE_DIR.parent
GOLDEN_DIR = ROOT / "tests" / "golden"


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd) + 0.0  # + 0.0 turns -0.0 into 0.0


def step_summary(step: Path) -> dict[str, Any]:
    """Named bodies of a STEP file with volume (mm^3) and bounding box (mm)."""
    import build123d as bd

    shape = bd.import_step(step)
    out: dict[str, Any] = {}
    for child in shape.children:
        bb = child.bounding_box()
        out[child.label] = {
            "solids": len(child.solids()),
            "volume_mm3": _r(child.volume),
            "bbox_mm": [
                _r(v) for v in (bb.min.X, bb.min.Y, bb.min.Z, bb.max.X, bb.max.Y, bb.max.Z)
            ],
        }
    return out


def mask_summary(out: Path) -> dict[str, Any]:
    """Per side and layer: cured pixel count (sum of grey / 255, rounded) and the PNG's sha256."""
    import hashlib

    import numpy as np
    from PIL import Image

    sides: dict[str, Any] = {}
    for folder in sorted((out / "masks").glob("*")) if (out / "masks").is_dir() else []:
        layers = []
        for png in sorted(folder.glob("*.png")):
            data = png.read_bytes()
            grey = np.asarray(Image.open(png), dtype=np.float64)
            layers.append(
                {
                    "pixels": round(float(grey.sum()) / 255.0, 1),
                    "sha256": hashlib.sha256(data).hexdigest()[:16],
                }
            )
        sides[folder.name] = layers
    return sides


def build_summary(out: Path) -> dict[str, Any]:
    """The golden summary of a build folder."""
    codes = json.loads((out / "codes.json").read_text())
    layout = json.loads((out / "layout.json").read_text())
    check = json.loads((out / "check.json").read_text())
    types = Counter(p["type"] for p in codes["patches"])
    kinds = Counter(p.get("pattern", {}).get("kind", "none") for p in codes["patches"])
    return {
        "patch_size_mm": codes["patch_size_mm"],
        "patches": {"total": len(codes["patches"]), **dict(sorted(types.items()))},
        "patterns": dict(sorted(kinds.items())),
        "pieces": len(layout["pieces"]),
        "resin_patches": {
            side: len({tuple(r["patch"]) for r in v}) for side, v in layout["resin"].items()
        },
        "step": step_summary(out / "flat.step"),
        "masks": mask_summary(out),
        "check": {
            "ok": check["ok"],
            "failed": sorted(
                {c["name"] for c in check["checks"] if not c["ok"] and "severity" not in c}
            ),
            "warnings": sorted(
                {c["name"] for c in check["checks"] if c.get("severity") == "warning"}
            ),
        },
        "files": sorted(p.name for p in out.iterdir()),
    }


def regen_design(script: Path, outputs: Path) -> dict[str, Any]:
    """Build one design (checks allowed to fail: the golden file records the status)."""
    # The fold simulation is left out until the solver meets its speed target: with it, regen
    # of the bowl alone takes minutes (docs/simulation.md); the simulator has its own tests.
    result = build(
        script,
        BuildOptions(
            out=outputs / script.stem,
            allow_failed_checks=True,
            skip=frozenset({"sim"}),
            argv=["regen", str(script)],
        ),
    )
    return build_summary(result.out)


def compare(name: str, summary: dict[str, Any], golden_dir: Path = GOLDEN_DIR) -> str:
    """A unified diff between the golden summary and this one ('' when equal)."""
    path = golden_dir / f"{name}.json"
    new = json.dumps(summary, indent=1, sort_keys=True).splitlines()
    if not path.exists():
        return f"{path}: no golden summary (run make regen UPDATE=1)\n"
    old = path.read_text().splitlines()
    return "\n".join(
        difflib.unified_diff(old, new, f"golden/{name}.json", f"outputs/{name}", lineterm="")
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shrinkfold.regen")
    parser.add_argument("--update", action="store_true", help="rewrite the golden summaries")
    parser.add_argument("--outputs", type=Path, default=ROOT / "outputs")
    parser.add_argument("designs", nargs="*", type=Path)
    args = parser.parse_args(argv)
    scripts = args.designs or sorted((ROOT / "designs").glob("*.py"))
    changed = 0
    for script in scripts:
        try:
            summary = regen_design(script, args.outputs)
        except ShrinkfoldError as exc:
            print(f"shrinkfold: error: {exc}", file=sys.stderr)
            return 1
        if args.update:
            GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
            atomic_write_text(
                GOLDEN_DIR / f"{script.stem}.json",
                json.dumps(summary, indent=1, sort_keys=True) + "\n",
            )
            print(f"{script.stem}: golden summary written")
            continue
        diff = compare(script.stem, summary)
        if diff:
            changed += 1
            print(f"{script.stem}: CHANGED\n{diff}")
        else:
            print(f"{script.stem}: unchanged")
    if changed:
        print(f"{changed} design(s) changed; if intended: make regen UPDATE=1", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``shrinkfold calibrate``: coupon measurements (CSV) -> a calibration TOML with fitted [sim]."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from pathlib import Path

from shrinkfold.sim.fit import CouponResult, CouponSimulator, fit_material, results_table
from shrinkfold.sim.stage import material_from_calibration

from shrinkfold.calibration import Calibration, load_calibration, parse_calibration
from shrinkfold.errors import ShrinkfoldError, atomic_write_text

COLUMNS = ("pattern", "sample", "bar_width_mm", "depth_mm", "width_mm", "curvature")


def rows_from_csv(path: Path) -> dict[str, list[dict[str, str]]]:
    """Measurement rows per pattern type from a CSV with the columns of Table 2.

    Raises:
        ShrinkfoldError: missing columns or unknown pattern, naming the file and line.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ShrinkfoldError(f"{path}: cannot read: {exc.strerror}") from None
    lines = [
        line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")
    ]
    reader = csv.DictReader(io.StringIO("\n".join(lines)))
    missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise ShrinkfoldError(
            f"{path}: missing columns {', '.join(missing)} (need {', '.join(COLUMNS)})"
        )
    out: dict[str, list[dict[str, str]]] = {"one_axis": [], "dual_axis": []}
    for i, row in enumerate(reader, start=2):
        if row["pattern"] not in out:
            raise ShrinkfoldError(
                f"{path}: row {i}: pattern {row['pattern']!r}; allowed: one_axis, dual_axis"
            )
        out[row["pattern"]].append(row)
    return out


def toml_text(
    base: Calibration,
    rows: dict[str, list[dict[str, str]]] | None,
    sim: dict[str, float],
    name: str,
    source: str,
) -> str:
    """A calibration file: the base's header, the measured rows, and the fitted [sim] table."""
    head = [
        "# shrinkfold calibration written by `shrinkfold calibrate`.",
        f"# Measurements: {source}. curvature = depth / width, the caliper reading (CONTRACT).",
        f'name = "{name}"',
        f'source = "{source}"',
        f"patch_size_mm = {base.measured_patch_mm}",
        f"film_thickness_mm = {base.film_thickness_mm}",
        f"resin_thickness_mm = {base.resin_thickness_mm}",
        f"temperature_c = {base.temperature_c}",
        "",
    ]
    body: list[str] = []
    for ptype in ("one_axis", "dual_axis"):
        if rows is not None:
            items = [
                (
                    r["sample"],
                    float(r["bar_width_mm"]),
                    float(r["depth_mm"]),
                    float(r["width_mm"]),
                    float(r["curvature"]),
                )
                for r in rows[ptype]
            ]
        else:
            c = base.curve(ptype)
            items = list(zip(c.samples, c.widths_mm, c.depths_mm, c.chords_mm, c.phis, strict=True))
        for sample, w, d, chord, phi in items:
            body += [
                f"[[{ptype}]]",
                f'sample = "{sample}"',
                f"bar_width_mm = {w}",
                f"depth_mm = {d}",
                f"width_mm = {chord}",
                f"curvature = {phi}",
                "",
            ]
    tail = [
        "# The fold simulator's material, fitted on the one-axis rows (shrinkfold calibrate).",
        "[sim]",
    ]
    tail += [f"{k} = {v:.6g}" for k, v in sim.items()]
    return "\n".join(head + body + tail) + "\n"


def calibrate(
    measurements: Path | None,
    out: Path,
    element_mm: float,
    max_evaluations: int,
    progress: Callable[[str], None],
) -> tuple[Calibration, list[CouponResult]]:
    """Fit the simulator on the one-axis rows, predict the dual-axis rows, write ``out``."""
    base = load_calibration()
    rows = rows_from_csv(measurements) if measurements is not None else None
    source = str(measurements) if measurements is not None else base.source
    name = out.stem
    # validate the measurements through the same reader as any calibration file
    draft = parse_calibration(
        toml_text(base, rows, dict(base.sim), name, source), str(measurements or out)
    )
    simulator = CouponSimulator(
        draft.measured_patch_mm, draft.film_thickness_mm, draft.resin_thickness_mm, element_mm
    )
    material, results = fit_material(
        draft, material_from_calibration(draft), simulator, max_evaluations, progress
    )
    sim = {
        "shrink_ratio": material.shrink_ratio,
        "resin_stiffness": material.resin_stiffness,
        "side_difference": material.side_difference,
        "resin_shrink": material.resin_shrink,
        "element_mm": element_mm,
    }
    text = toml_text(base, rows, sim, name, source)
    fitted = parse_calibration(text, str(out))
    atomic_write_text(out, text)
    return fitted, results


__all__ = ["calibrate", "results_table", "rows_from_csv", "toml_text"]

"""``shrinkfold calibrate``: coupon measurements (CSV) -> a calibration TOML with fitted [sim]."""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from shrinkfold.sim.fit import (
    CouponResult,
    CouponSimulator,
    fit_material,
    predict_rows,
    results_table,
)
from shrinkfold.sim.stage import material_from_calibration
from shrinkfold.sim.synthesize import DEFAULT_FAMILIES, SYNTH_ELEMENT_MM, synthesize_clamp
from shrinkfold.sim.synthesize import synthesize as synthesize_families

from shrinkfold.calibration import Calibration, load_calibration, parse_calibration
from shrinkfold.clamp import clamp_toml
from shrinkfold.errors import ShrinkfoldError, atomic_write_text
from shrinkfold.lookup import lookup_toml, toml_value

COLUMNS = ("pattern", "sample", "bar_width_mm", "depth_mm", "width_mm", "curvature")


def rows_from_csv(path: Path) -> dict[str, list[dict[str, str]]]:
    """Measurement rows per pattern type from a CSV with the columns of Table 2 (``COLUMNS``:
    pattern one_axis / dual_axis, sample, bar_width_mm, depth_mm, width_mm in mm, curvature =
    depth / width); blank lines and lines starting with ``#`` are skipped.

    Raises:
        ShrinkfoldError: missing columns, an unknown pattern, a missing or non-numeric value,
            naming the file and its line.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ShrinkfoldError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ShrinkfoldError(f"{path}: not a UTF-8 text file") from None
    numbered = [
        (n, line)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise ShrinkfoldError(f"{path}: no rows (need the columns {', '.join(COLUMNS)})")
    header = next(csv.reader([numbered[0][1]]))
    header = [h.strip() for h in header]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ShrinkfoldError(
            f"{path}: missing columns {', '.join(missing)} (need {', '.join(COLUMNS)})"
        )
    out: dict[str, list[dict[str, str]]] = {"one_axis": [], "dual_axis": []}
    for n, line in numbered[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise ShrinkfoldError(
                f"{path}: line {n}: {len(cells)} fields, the header has {len(header)}"
            )
        row = dict(zip(header, cells, strict=False))
        if row["pattern"] not in out:
            raise ShrinkfoldError(
                f"{path}: line {n}: pattern {row['pattern']!r}; allowed: one_axis, dual_axis"
            )
        for column in COLUMNS[2:]:
            try:
                value = float(row[column])
            except ValueError:
                raise ShrinkfoldError(
                    f"{path}: line {n}: {column} {row[column]!r} is not a number"
                ) from None
            if not math.isfinite(value) or value < 0 or (value == 0 and column != "bar_width_mm"):
                raise ShrinkfoldError(
                    f"{path}: line {n}: {column} {row[column]} must be a finite number "
                    f"{'>= 0' if column == 'bar_width_mm' else '> 0'}"
                )
        out[row["pattern"]].append({**row, "line": str(n)})
    return out


def _leading_comments(text: str) -> list[str]:
    """The comment block a calibration file starts with."""
    out: list[str] = []
    for line in text.splitlines():
        if not line.startswith("#") and not (out and not line.strip()):
            break
        out.append(line)
    while out and not out[-1].strip():
        out.pop()
    return out


def _carried_tables(base: Calibration, names: tuple[str, ...]) -> list[str]:
    """Tables of ``base`` a refit keeps as they are (e.g. the shrink profile), with the comment
    block above each."""
    doc = tomllib.loads(base.text)
    lines = base.text.splitlines()
    out: list[str] = []
    for name in names:
        table = doc.get(name)
        if not isinstance(table, dict):
            continue
        header = f"[{name}]"
        at = next((i for i, line in enumerate(lines) if line.strip() == header), len(lines))
        above: list[str] = []
        for line in reversed(lines[:at]):
            if not line.startswith("#"):
                break
            above.insert(0, line)
        out += above + [header] + [f"{k} = {toml_value(v)}" for k, v in table.items()] + [""]
    return out


def toml_text(
    base: Calibration,
    rows: dict[str, list[dict[str, str]]] | None,
    sim: dict[str, float],
    name: str,
    source: str,
) -> str:
    """A calibration file: the base's header, the measured rows, and the fitted [sim] table."""
    # a refit of the shipped measurements keeps their description; new ones get a generic one
    described = [] if rows is not None else _leading_comments(base.text)
    head = described or [
        "# shrinkfold calibration written by `shrinkfold calibrate`.",
        f"# Measurements: {source}. curvature = depth / width, the caliper reading (CONTRACT).",
    ]
    head += [
        "",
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
    tail = _carried_tables(base, ("shrink_profile",))
    tail += [
        "# The fold simulator's material (shrinkfold.sim), fitted on the one-axis rows above only",
        "# (shrinkfold calibrate, Nelder-Mead on R, resin stiffness and side difference); the",
        "# dual-axis rows are the held-out check. See docs/simulation.md for the table.",
        "# poisson (Poisson's ratio of film and resin, the in-plane area term of sim/model.py) is",
        "# a material constant, set by --poisson and not fitted.",
        "[sim]",
    ]
    tail += [f"{k} = {toml_value(float(v))}" for k, v in sim.items()]
    return "\n".join(head + body + tail) + "\n"


def calibrate(
    measurements: Path | None,
    out: Path,
    element_mm: float,
    max_evaluations: int,
    progress: Callable[[str], None],
    synthesize: bool = False,
    poisson: float | None = None,
) -> tuple[Calibration, list[CouponResult]]:
    """Fit the simulator on the one-axis rows, predict the dual-axis rows, write ``out``.

    ``max_evaluations`` 0 keeps the base calibration's ``[sim]`` parameters (no fit).
    ``synthesize`` adds the pattern-family lookup (sim/synthesize.py) simulated with them.
    ``poisson`` replaces the base's Poisson's ratio; it is a material constant, not fitted.
    """
    base = load_calibration()
    rows = rows_from_csv(measurements) if measurements is not None else None
    source = str(measurements) if measurements is not None else base.source
    name = out.stem
    # validate the measurements through the same reader as any calibration file
    lines = (
        None if rows is None else {t: [f"line {r['line']}" for r in rs] for t, rs in rows.items()}
    )
    draft = parse_calibration(
        toml_text(base, rows, dict(base.sim), name, source), str(measurements or out), lines
    )
    simulator = CouponSimulator(
        draft.measured_patch_mm, draft.film_thickness_mm, draft.resin_thickness_mm, element_mm
    )
    start = material_from_calibration(draft)
    if poisson is not None:
        start = replace(start, poisson=poisson)
    if max_evaluations > 0:
        material, results = fit_material(draft, start, simulator, max_evaluations, progress)
    else:
        material = start
        results = predict_rows(draft, material, simulator)
    sim = {
        "shrink_ratio": material.shrink_ratio,
        "resin_stiffness": material.resin_stiffness,
        "side_difference": material.side_difference,
        "resin_shrink": material.resin_shrink,
        "poisson": material.poisson,
        "element_mm": element_mm,
    }
    text = toml_text(base, rows, sim, name, source)
    if synthesize:
        # at most the builds' element: a part then folds as its coupons did
        fine = CouponSimulator(
            draft.measured_patch_mm,
            draft.film_thickness_mm,
            draft.resin_thickness_mm,
            min(element_mm, SYNTH_ELEMENT_MM),
        )
        rows_fine = predict_rows(draft, material, fine)
        families = synthesize_families(
            DEFAULT_FAMILIES, draft.measured_patch_mm, material, fine, rows_fine, progress
        )
        text += (
            "\n# Pattern families (issue 7, docs/patterns.md): each member simulated as one "
            f"coupon at {fine.element_mm:g} mm\n# elements with the [sim] material above; phi_sim "
            "is the simulator's caliper reading, phi the\n# same mapped onto Table 2 through the "
            "simulator's error on its rows (sim/synthesize.py).\n# Regenerate: shrinkfold "
            "calibrate -o shrinkfold/data/calibration/default.toml --synthesize --max-evals 0\n\n"
            + lookup_toml(families)
            + "\n# Metric control (docs/patterns.md): a centred square of resin on both sides, "
            "edge_mm -> the coupon's\n# linear in-plane shrink, simulated with the [sim] "
            "material above.\n"
            + clamp_toml(synthesize_clamp(draft.measured_patch_mm, material, fine, progress))
        )
    fitted = parse_calibration(text, str(out))
    atomic_write_text(out, text)
    return fitted, results


__all__ = ["calibrate", "results_table", "rows_from_csv", "toml_text"]

"""Design-rule checks on the 2D layout -> entries of ``check.json``.

The CAD checks (closed manifolds, volumes) live in :mod:`shrinkfold.cad.manifold_check`; this
module judges the layout itself: resin inside the film, the 0.5 mm MIP-SL rule for features and
gaps, unintended fusion of neighbouring patterns, and the printer field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import manifold3d as mf

from shrinkfold.calibration import Calibration, CurveType
from shrinkfold.codes import Codes, Patch
from shrinkfold.errors import ShrinkfoldError, atomic_write_text, where_patch
from shrinkfold.layout import Layout, ResinRegion, cross_section, field_overshoot, resin_off_film
from shrinkfold.masks.profile import larger_field_hint
from shrinkfold.rules import AREA_EPS_MM2, FEATURE_PROBE_MM, MIN_FEATURE_MM

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Check:
    """One entry of ``check.json``. A warning never fails the build."""

    name: str
    ok: bool
    detail: str
    patch: tuple[int, int] | None = None
    severity: Severity = "error"

    @property
    def failed(self) -> bool:
        return not self.ok and self.severity == "error"

    def message(self) -> str:
        where = f" at {where_patch(*self.patch)}" if self.patch else ""
        return f"check {self.name} failed{where}: {self.detail}"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "ok": self.ok, "detail": self.detail}
        if self.patch is not None:
            out["patch"] = list(self.patch)
        if self.severity != "error":
            out["severity"] = self.severity
        return out


def _region_cs(region: ResinRegion) -> mf.CrossSection:
    return cross_section(region.polygons)


def check_resin_inside(layout: Layout) -> list[Check]:
    """Every resin region lies on the film."""
    bad = [
        Check(
            "resin_inside_film", False, f"{outside:.3f} mm^2 of {side} resin lies off the film", key
        )
        for side, key, outside in resin_off_film(layout)
    ]
    return bad or [Check("resin_inside_film", True, "all resin lies on the film")]


def check_pattern_widths(codes: Codes, calibration: Calibration) -> list[Check]:
    """The 0.5 mm rule on the pattern widths (bars, cross arms, islands), with the printable phi
    range as the fix where the calibration knows the pattern. The other family parameters (dash,
    gap, dot pitch) are held to the rule by the codes reader (``validate_pattern``)."""
    bad = []
    for patch in codes.patches:
        pattern = patch.pattern
        if pattern is None or pattern.kind == "none" or pattern.bar_width_mm is None:
            continue
        if pattern.bar_width_mm < MIN_FEATURE_MM - 1e-9:
            if pattern.kind == "dots" or pattern.dashes is not None:
                # the calibration's widths are those of solid bars and crosses: no phi range here
                fix = f"make every feature of the pattern at least {MIN_FEATURE_MM} mm"
            else:
                printable = (
                    calibration.printable_phi(cast(CurveType, patch.type), MIN_FEATURE_MM)
                    if patch.type in calibration.curves
                    else None
                )
                fix = (
                    f"printable {patch.type} phi at {codes.patch_size_mm:g} mm patches: "
                    f"{printable[0]:.3f}-{printable[1]:.3f}"
                    if printable
                    else "no printable phi at this patch size"
                )
            what = "dots island edge" if pattern.kind == "dots" else f"{pattern.kind} width"
            bad.append(
                Check(
                    "min_feature",
                    False,
                    f"{what} {pattern.bar_width_mm:.3f} mm (phi {patch.phi:.3f}) is "
                    f"below the {MIN_FEATURE_MM} mm MIP-SL minimum; {fix}",
                    patch.key,
                )
            )
    return bad


def check_feature_geometry(
    layout: Layout, already_failed: frozenset[tuple[int, int]] = frozenset()
) -> list[Check]:
    """Features at least 0.5 mm wide and gaps at least 0.5 mm, tested by offsets.

    An inward offset of just under 0.25 mm must keep every component (a narrower neck or sliver
    vanishes or splits); an outward one must not merge components of one patch. Patches in
    ``already_failed`` (their pattern width is below the minimum) are not reported twice; at most
    one narrow feature is reported per patch.
    """
    bad = []
    for side, regions in layout.resin.items():
        for region in regions:
            if region.patch in already_failed:
                continue
            for poly in region.polygons:
                shrunk = cross_section([poly]).offset(-FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
                pieces = len(shrunk.decompose()) if not shrunk.is_empty() else 0
                if pieces != 1:
                    x, y = poly.outer.mean(axis=0)
                    what = "vanishes" if pieces == 0 else f"splits into {pieces}"
                    bad.append(
                        Check(
                            "min_feature",
                            False,
                            f"a {side} feature near ({x:.1f}, {y:.1f}) mm is narrower than "
                            f"{MIN_FEATURE_MM} mm (it {what} under a {FEATURE_PROBE_MM:.4f} mm "
                            f"inward offset)",
                            region.patch,
                        )
                    )
                    break
            grown = _region_cs(region).offset(FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
            if len(grown.decompose()) < len(region.polygons):
                bad.append(
                    Check(
                        "min_gap",
                        False,
                        f"{side} features of this patch are closer than {MIN_FEATURE_MM} mm",
                        region.patch,
                    )
                )
    if not bad:
        bad.append(
            Check("min_feature", True, f"every resin feature and gap is >= {MIN_FEATURE_MM} mm")
        )
    return bad


def _continues(a: Patch, b: Patch, patch_size: float) -> bool:
    """Do the patterns of neighbours a and b join on purpose (collinear bars running across)?"""
    pa, pb = a.pattern, b.pattern
    if pa is None or pb is None or pa.kind != "bars" or pb.kind != "bars":
        return False
    same = (
        math.isclose(a.axis_deg, b.axis_deg, abs_tol=1e-9)
        and pa.count == pb.count
        and pa.length_mm is None
        and pb.length_mm is None
        and pa.dashes is None  # dashes stop short of the patch edge: they never run on
        and pb.dashes is None
        and pa.line_pitch_mm is None  # nor do lines (0.3 mm short: judged like any pattern)
        and pb.line_pitch_mm is None
        and pa.side == pb.side
    )
    if not same:
        return False
    # Bars run along v = axis + 90 deg: they continue into the neighbour lying along v.
    dx, dy = b.center_mm[0] - a.center_mm[0], b.center_mm[1] - a.center_mm[1]
    ux, uy = math.cos(math.radians(a.axis_deg)), math.sin(math.radians(a.axis_deg))
    return abs(dx * ux + dy * uy) < 1e-6 * patch_size


def check_neighbour_fusion(codes: Codes, layout: Layout) -> list[Check]:
    """Patterns of neighbouring patches stay >= 0.5 mm apart unless their bars continue."""
    patches = {p.key: p for p in codes.patches}
    bad = []
    for side, regions in layout.resin.items():
        by_key = {r.patch: r for r in regions}
        grown = {
            k: _region_cs(r).offset(FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
            for k, r in by_key.items()
        }
        for (row, col), region in by_key.items():
            for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):
                other = (row + dr, col + dc)
                if other not in by_key:
                    continue
                if _continues(patches[region.patch], patches[other], codes.patch_size_mm):
                    continue
                touch = (grown[region.patch] ^ grown[other]).area()
                if touch > AREA_EPS_MM2:
                    bad.append(
                        Check(
                            "neighbour_fusion",
                            False,
                            f"{side} patterns of {where_patch(row, col)} and "
                            f"{where_patch(*other)} are closer than {MIN_FEATURE_MM} mm and "
                            f"would fuse into one resin body",
                            region.patch,
                        )
                    )
    return bad or [
        Check("neighbour_fusion", True, "no unintended fusion between neighbouring patterns")
    ]


def check_no_pattern_warnings(codes: Codes, calibration: Calibration) -> list[Check]:
    """One-axis patches whose phi the bare film already gives: no pattern, a warning."""
    out = []
    for patch in codes.patches:
        if patch.type == "one_axis" and patch.pattern is not None and patch.pattern.kind == "none":
            out.append(
                Check(
                    "no_pattern",
                    False,
                    f"one_axis phi {patch.phi:.3f} is at most the uncoated film's own "
                    f"{calibration.curves['one_axis'].phi_min:.3f}: the patch gets no pattern "
                    f"and its axis and orientation are left to the film",
                    patch.key,
                    severity="warning",
                )
            )
    return out


def check_printer_field(layout: Layout, field_mm: tuple[float, float], name: str) -> Check:
    """The part fits the projector field of the selected profile."""
    x0, y0, x1, y1 = layout.bounds()
    w, h = x1 - x0, y1 - y0
    overshoot = field_overshoot((w, h), field_mm)
    if overshoot is not None:
        hint = larger_field_hint((w, h), name)
        return Check(
            "printer_field",
            False,
            f"the part is {w:.1f} x {h:.1f} mm, the '{name}' field {field_mm[0]:g} x "
            f"{field_mm[1]:g} mm: {overshoot}{hint}",
        )
    return Check(
        "printer_field",
        True,
        f"{w:.1f} x {h:.1f} mm fits the '{name}' field {field_mm[0]:g} x {field_mm[1]:g} mm",
    )


def layout_checks(
    codes: Codes,
    layout: Layout,
    calibration: Calibration,
    field_mm: tuple[float, float],
    printer: str,
) -> list[Check]:
    """All design-rule checks of a resolved codes set and its layout."""
    widths = check_pattern_widths(codes, calibration)
    flagged = frozenset(c.patch for c in widths if c.patch is not None)
    return [
        *check_resin_inside(layout),
        *widths,
        *check_feature_geometry(layout, flagged),
        *check_neighbour_fusion(codes, layout),
        *check_no_pattern_warnings(codes, calibration),
        check_printer_field(layout, field_mm, printer),
    ]


def summary(checks: Sequence[Check]) -> dict[str, Any]:
    """The ``check.json`` object."""
    return {"ok": not any(c.failed for c in checks), "checks": [c.to_json() for c in checks]}


def write_checks(checks: Iterable[Check], path: Path) -> None:
    atomic_write_text(path, json.dumps(summary(list(checks)), indent=1) + "\n")


def replace_checks(path: Path, checks: Sequence[Check]) -> None:
    """Put ``checks`` into the ``check.json`` at ``path`` in place of the entries of the same
    names (a stage run again on a build folder: ``masks OUT``, ``simulate OUT``); the others
    stay, in their order. A folder without a check.json gets one of these checks alone."""
    names = {c.name for c in checks}
    old = read_checks(path) if path.exists() else []
    at = next((i for i, c in enumerate(old) if c.name in names), len(old))
    kept = [c for c in old if c.name not in names]
    write_checks([*kept[:at], *checks, *kept[at:]], path)


def simulation_check(converged: bool, iterations: int, max_iterations: int) -> Check:
    """The ``simulation`` entry: converged, or a warning that never pretends it did."""
    if converged:
        return Check("simulation", True, f"converged in {iterations} iterations")
    return Check(
        "simulation",
        False,
        f"the fold did not converge within {max_iterations} iterations per heating step; "
        f"metrics.json says converged: false",
        severity="warning",
    )


def read_checks(path: Path) -> list[Check]:
    """The checks of a ``check.json`` that :func:`write_checks` wrote.

    Raises:
        ShrinkfoldError: the file is missing or is not such a file.
    """
    try:
        raw = json.loads(path.read_text())
        checks = []
        for c in raw["checks"]:
            if not isinstance(c, dict):
                raise ValueError(f"a check must be an object, not {c!r}")
            severity = c.get("severity", "error")
            if severity not in ("error", "warning") or not isinstance(c["ok"], bool):
                raise ValueError(f"check {c.get('name')!r}: ok must be true/false, severity "
                                 "error or warning")  # fmt: skip
            checks.append(
                Check(
                    name=str(c["name"]),
                    ok=c["ok"],
                    detail=str(c["detail"]),
                    patch=(int(c["patch"][0]), int(c["patch"][1])) if "patch" in c else None,
                    severity=cast(Severity, severity),
                )
            )
        return checks
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise ShrinkfoldError(f"{path}: not a check.json of shrinkfold ({exc})") from exc


def first_failure(checks: Sequence[Check]) -> ShrinkfoldError | None:
    """The one-line error for a failed set of checks (None when all pass)."""
    failed = [c for c in checks if c.failed]
    if not failed:
        return None
    more = f" (+{len(failed) - 1} more failed checks)" if len(failed) > 1 else ""
    return ShrinkfoldError(
        f"{failed[0].message()}{more}; see check.json with --allow-failed-checks"
    )

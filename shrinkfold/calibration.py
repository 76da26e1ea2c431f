"""Calibration: the measured curve phi <-> bar width (paper Table 2), its rules and its scaling.

Where the bar width is decided. The shipped calibration is Table 2 of the paper as
``shrinkfold/data/calibration/default.toml``; a user's own (from ``shrinkfold calibrate``) has the
same layout. ``phi`` is always the caliper reading of CONTRACT: depth including the sheet's own
thickness over the chord (one-axis: perpendicular to the axis; dual-axis: the diagonals).

Rules (docs/calibration.md explains the choices):

* phi below :data:`~shrinkfold.rules.FLAT_PHI` (0.044) is flat.
* Each type spans its measured rows. Between the flat threshold and the uncoated coupon's own
  reading (one-axis 0.062, dual-axis 0.044) a patch gets no pattern (the bare film already curls
  that much); the build warns for one-axis.
* Above the last measured row is an error naming the patch, its phi, the range and the fix (a
  lower phi or a larger patch; a surface's mapper instead names the largest patch size at which
  the surface's patches fit). Nothing is extrapolated.
* Between rows, the width is interpolated linearly (paper Sec. 3.4). A width below the 0.5 mm
  MIP-SL minimum is *reported*, not altered: ``build`` fails its ``min_feature`` check for it.
* Table 2 was measured on 10 mm units. Another patch size L uses the scaling rule of
  :meth:`Calibration.for_patch_size` (same bend radius for the same covered fraction), within
  [L0/2, 2 L0]; outside that range it is refused.
"""

from __future__ import annotations

import functools
import hashlib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final, Literal, cast

import numpy as np

from shrinkfold.arcs import rescale_arc
from shrinkfold.clamp import ClampCurve, parse_clamp
from shrinkfold.codes import (
    NO_PATTERN,
    SIDE_FOR_ORIENTATION,
    CalibrationRef,
    Codes,
    Patch,
    Pattern,
)
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.lookup import Family, PatternLookup, parse_lookup
from shrinkfold.rules import CROSS_CLEARANCE_MM, FLAT_PHI, MIN_FEATURE_MM

CurveType = Literal["one_axis", "dual_axis"]
CURVE_TYPES: Final[tuple[CurveType, ...]] = ("one_axis", "dual_axis")
ROW_FIELDS: Final = ("sample", "bar_width_mm", "depth_mm", "width_mm", "curvature")
SHIPPED_DIR: Final = Path(__file__).parent / "data" / "calibration"

#: Range of patch sizes, as a multiple of the measured coupon size, the scaling rule covers.
PATCH_SCALE_RANGE: Final = (0.5, 2.0)
#: Tolerance of curvature against depth / width in a calibration file (Table 2 rounds to 1e-3).
CURVATURE_ROUNDING: Final = 2e-3


def decimals_apart(value: float, limit: float, digits: int = 3) -> int:
    """The decimals (``digits`` or more, up to 9) at which ``value`` and ``limit`` read apart:
    "phi 0.2229 is beyond ... 0.2228", not "0.223 is beyond ... 0.223"."""
    while digits < 9 and f"{value:.{digits}f}" == f"{limit:.{digits}f}":
        digits += 1
    return digits


@dataclass(frozen=True)
class Curve:
    """One measured curve: bar width (mm) against caliper phi, strictly increasing in both.

    Attributes:
        samples: row names, e.g. ``("i", "ii", ...)``.
        widths_mm: (n,) float64 bar widths, the first one 0 (the uncoated coupon).
        phis: (n,) float64 caliper curvatures.
        depths_mm, chords_mm: (n,) float64 caliper readings the curvature came from.
    """

    samples: tuple[str, ...]
    widths_mm: tuple[float, ...]
    phis: tuple[float, ...]
    depths_mm: tuple[float, ...]
    chords_mm: tuple[float, ...]

    @property
    def phi_min(self) -> float:
        """The uncoated coupon's phi: below or at it, no pattern."""
        return self.phis[0]

    @property
    def phi_max(self) -> float:
        return self.phis[-1]

    def bar_width(self, phi: float) -> float:
        """Linearly interpolated bar width (mm) for ``phi`` in [phi_min, phi_max]."""
        if not self.phi_min <= phi <= self.phi_max:
            raise ValueError(f"phi {phi:g} outside [{self.phi_min:g}, {self.phi_max:g}]")
        return float(np.interp(phi, self.phis, self.widths_mm))

    def phi_for_width(self, width_mm: float) -> float:
        """The inverse: phi (caliper) for a bar width (mm) in the measured range."""
        if not self.widths_mm[0] <= width_mm <= self.widths_mm[-1]:
            raise ValueError(
                f"bar width {width_mm:g} mm outside [{self.widths_mm[0]:g}, {self.widths_mm[-1]:g}]"
            )
        return float(np.interp(width_mm, self.widths_mm, self.phis))


@dataclass(frozen=True)
class Calibration:
    """A calibration file, validated, possibly rescaled to another patch size.

    Attributes:
        name: its name (``default`` for the shipped Table 2).
        source: where the numbers come from.
        sha256: hash of the file's bytes (what codes.json pins).
        text: the file's text (copied into every build folder).
        measured_patch_mm: the coupon size the rows were measured on (10 mm for Table 2).
        patch_size_mm: the patch size the curves below apply to.
        film_thickness_mm, resin_thickness_mm: the stack it was measured with.
        shrink_ratio: the film's in-plane shrink R at the folding temperature.
        curves: ``one_axis`` and ``dual_axis`` :class:`Curve`.
        sim: the simulator's fitted material parameters (``[sim]`` table; empty = defaults).
        lookup: the synthesized pattern families (``[[lookup.*]]`` tables, issue 7), or None:
            then every pattern is the paper's, interpolated on the Table 2 curve.
        clamp: the synthesized clamp edge -> in-plane shrink table (``[clamp]``,
            :mod:`shrinkfold.clamp`), or None: then no patch gets a two-sided clamp.
    """

    name: str
    source: str
    sha256: str
    text: str
    measured_patch_mm: float
    patch_size_mm: float
    film_thickness_mm: float
    resin_thickness_mm: float
    temperature_c: float
    shrink_ratio: float
    curves: Mapping[str, Curve]
    sim: Mapping[str, float] = field(default_factory=dict)
    lookup: PatternLookup | None = None
    clamp: ClampCurve | None = None

    @property
    def ref(self) -> CalibrationRef:
        return CalibrationRef(name=self.name, sha256=self.sha256)

    def curve(self, ptype: str) -> Curve:
        return self.curves[ptype]

    def bar_width(self, ptype: CurveType, phi: float) -> float:
        """Bar (one-axis) or cross (dual-axis) width in mm for a caliper ``phi``."""
        return self.curves[ptype].bar_width(phi)

    def phi_for_width(self, ptype: CurveType, width_mm: float) -> float:
        """Caliper phi for a bar / cross width in mm (inverse of :meth:`bar_width`)."""
        return self.curves[ptype].phi_for_width(width_mm)

    def for_patch_size(self, patch_size_mm: float) -> Calibration:
        """This calibration for patches of another size L (mm).

        Scaling rule: a bilayer bends to a radius set by its thicknesses and by the fraction of
        the patch the resin covers, not by the patch size. So a pattern scaled with the patch
        (bar width x L/L0) bends to the same radius. Each measured row is turned into its bend
        radius (sagitta = depth - sheet thickness over the chord), the arc length is scaled by
        L/L0, and the caliper phi is read off again, thickness included. At L = L0 nothing
        changes. Outside [L0/2, 2 L0] the 10 mm coupons say too little (edge effects, the bars'
        own stiffness), so such a size is refused.

        Raises:
            ShrinkfoldError: the patch size is out of the covered range.
        """
        if not math.isfinite(patch_size_mm) or patch_size_mm <= 0:
            raise ShrinkfoldError(f"patch size {patch_size_mm:g} mm: must be a positive number")
        scale = patch_size_mm / self.measured_patch_mm
        if abs(scale - 1.0) < 1e-12:
            return replace(self, patch_size_mm=patch_size_mm, curves=dict(self.curves))
        lo, hi = PATCH_SCALE_RANGE
        if not lo <= scale <= hi:
            raise ShrinkfoldError(
                f"patch size {patch_size_mm:g} mm: calibration '{self.name}' was measured on "
                f"{self.measured_patch_mm:g} mm units and covers "
                f"{lo * self.measured_patch_mm:g}-{hi * self.measured_patch_mm:g} mm patches; "
                f"measure a coupon sheet at this size (shrinkfold calibrate)"
            )
        curves = {}
        for ptype, curve in self.curves.items():
            depths, chords, phis = [], [], []
            for width, depth, chord in zip(
                curve.widths_mm, curve.depths_mm, curve.chords_mm, strict=True
            ):
                thickness = self.film_thickness_mm + (self.resin_thickness_mm if width else 0.0)
                d, c = rescale_arc(depth - thickness, chord, scale)
                depths.append(d + thickness)
                chords.append(c)
                phis.append((d + thickness) / c)
            curves[ptype] = Curve(
                samples=curve.samples,
                widths_mm=tuple(w * scale for w in curve.widths_mm),
                phis=tuple(phis),
                depths_mm=tuple(depths),
                chords_mm=tuple(chords),
            )
            _check_monotone(self.name, ptype, curves[ptype])
        lookup = (
            self.lookup.for_patch_size(
                patch_size_mm, self.film_thickness_mm + self.resin_thickness_mm
            )
            if self.lookup is not None
            else None
        )
        clamp = self.clamp.for_patch_size(patch_size_mm) if self.clamp is not None else None
        return replace(self, patch_size_mm=patch_size_mm, curves=curves, lookup=lookup, clamp=clamp)

    def pattern_for(self, patch: Patch) -> Pattern:
        """The pattern this calibration gives a patch's code (type, phi, orientation).

        Raises:
            ShrinkfoldError: phi beyond the measured range (names the patch, phi, range, fix).
        """
        self.check_phi(patch)
        if patch.type == "flat":
            return NO_PATTERN
        curve = self.curves[patch.type]
        if patch.phi <= curve.phi_min:
            return NO_PATTERN
        if self.lookup is not None:
            return self.lookup_pattern(patch, patch.phi)[0]
        side = SIDE_FOR_ORIENTATION[patch.orientation]
        width = round(curve.bar_width(patch.phi), 3)
        if patch.type == "one_axis":
            return Pattern(kind="bars", side=side, bar_width_mm=width, count=3)
        return Pattern(kind="cross", side=side, bar_width_mm=width)

    def lookup_pattern(
        self, patch: Patch, phi: float, prefer: str | None = None
    ) -> tuple[Pattern, Family | None]:
        """The lookup's pattern for ``patch`` at caliper ``phi`` (its side from the patch's
        orientation, the measured family included) and the family it came from."""
        if self.lookup is None:
            raise ShrinkfoldError(f"calibration '{self.name}' has no pattern lookup")
        ptype = cast(CurveType, patch.type)
        return self.lookup.choose(
            ptype,
            phi,
            SIDE_FOR_ORIENTATION[patch.orientation],
            self.measured_family(ptype),
            self.curves[ptype].phi_min,
            prefer,
        )

    def measured_family(self, ptype: CurveType) -> Family | None:
        """The paper's pattern (three bars / a cross) as a lookup family, over the printable
        part of the measured curve (widths >= 0.5 mm, the 0.5 mm end interpolated)."""
        curve = self.curves[ptype]
        lo = self.printable_phi(ptype, MIN_FEATURE_MM)
        if lo is None:
            return None
        phis = [lo[0]] + [p for p in curve.phis if p > lo[0] + 1e-12]
        widths = [curve.bar_width(p) for p in phis]
        template: dict[str, Any] = (
            {"kind": "bars", "count": 3} if ptype == "one_axis" else {"kind": "cross"}
        )
        chords = [float(np.interp(p, curve.phis, curve.chords_mm)) for p in phis]
        return Family(
            ptype,
            "Table 2 bars" if ptype == "one_axis" else "Table 2 cross",
            template,
            "bar_width_mm",
            tuple(widths),
            tuple(phis),
            tuple(phis),
            tuple(chords),
            components=3 if ptype == "one_axis" else 1,
            measured=True,
        )

    def check_phi(self, patch: Patch) -> None:
        """Refuse a phi beyond what this calibration measured (never extrapolate)."""
        if patch.type == "flat":
            return
        curve = self.curves[patch.type]
        if patch.phi > curve.phi_max + 1e-12:
            largest = PATCH_SCALE_RANGE[1] * self.measured_patch_mm
            advice = (
                f"lower the phi, or use larger patches (up to {largest:g} mm: a design script's "
                f"--patch-size, a codes file's patch_size_mm): a bend reads as a larger phi on a "
                f"larger patch"
                if self.patch_size_mm < largest - 1e-9
                else f"lower the phi: {largest:g} mm is the largest patch it covers"
            )
            d = decimals_apart(patch.phi, curve.phi_max)
            raise ShrinkfoldError(
                f"{patch.where}: phi {patch.phi:.{d}f} is beyond the {patch.type} calibration "
                f"range {FLAT_PHI:g}-{curve.phi_max:.{d}f} (calibration '{self.name}' at "
                f"{self.patch_size_mm:g} mm patches); {advice}"
            )

    def printable_phi(self, ptype: CurveType, min_width_mm: float) -> tuple[float, float] | None:
        """The phi interval whose interpolated width is at least ``min_width_mm`` (or None)."""
        curve = self.curves[ptype]
        if curve.widths_mm[-1] < min_width_mm:
            return None
        return (curve.phi_for_width(max(min_width_mm, curve.widths_mm[0])), curve.phi_max)

    def to_summary(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "sha256": self.sha256,
            "patch_size_mm": self.patch_size_mm,
            "ranges": {t: [c.phi_min, c.phi_max] for t, c in self.curves.items()},
        }


def _check_monotone(
    source: str, ptype: str, curve: Curve, row_names: Sequence[str] | None = None
) -> None:
    for i in range(1, len(curve.samples)):
        where = row_names[i] if row_names else f"{ptype} row {i + 1}"
        for label, values in (("bar_width_mm", curve.widths_mm), ("curvature", curve.phis)):
            if not values[i] > values[i - 1]:
                raise ShrinkfoldError(
                    f"{source}: {where} ('{curve.samples[i]}'): {label} "
                    f"{values[i]:g} is not above the previous row's {values[i - 1]:g}; "
                    f"the calibration must increase monotonically"
                )


def _shrink_ratio_from_uncoated(
    curves: Mapping[str, Curve], film_thickness_mm: float, patch_mm: float
) -> float:
    """R from the uncoated coupons: their arc length over the cut length (one side, diagonal)."""
    ratios = []
    for ptype, curve in curves.items():
        if curve.widths_mm[0] != 0.0:
            continue
        sagitta = max(curve.depths_mm[0] - film_thickness_mm, 0.0)
        chord = curve.chords_mm[0]
        if sagitta > 0:
            radius = (chord * chord / 4 + sagitta * sagitta) / (2 * sagitta)
            arc = 2 * radius * math.asin(chord / (2 * radius))
        else:
            arc = chord
        cut = patch_mm * (math.sqrt(2.0) if ptype == "dual_axis" else 1.0)
        ratios.append(arc / cut)
    return float(np.mean(ratios))


def parse_calibration(
    text: str, source: str, row_names: Mapping[str, Sequence[str]] | None = None
) -> Calibration:
    """Validate calibration TOML text. ``row_names`` names each [[one_axis]] / [[dual_axis]]
    row in messages where the rows came from elsewhere (``shrinkfold calibrate`` passes the
    CSV's "line N"), instead of "one_axis row 3".

    Raises:
        ShrinkfoldError: naming ``source``, the curve, the row and the column.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ShrinkfoldError(f"{source}: malformed TOML: {exc}") from None

    def number(obj: Mapping[str, Any], key: str, where: str) -> float:
        if key not in obj:
            raise ShrinkfoldError(f"{source}: {where}: column '{key}' is missing")
        value = obj[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ShrinkfoldError(f"{source}: {where}: '{key}' must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0:
            raise ShrinkfoldError(f"{source}: {where}: '{key}' must be finite and >= 0")
        return float(value)

    head = "header"
    patch_mm = number(doc, "patch_size_mm", head)
    film_t = number(doc, "film_thickness_mm", head)
    resin_t = number(doc, "resin_thickness_mm", head)
    if patch_mm <= 0 or film_t <= 0 or resin_t <= 0:
        raise ShrinkfoldError(f"{source}: {head}: sizes and thicknesses must be > 0")
    curves: dict[str, Curve] = {}
    for ptype in CURVE_TYPES:
        rows = doc.get(ptype)
        if not isinstance(rows, list) or len(rows) < 2:
            raise ShrinkfoldError(
                f"{source}: needs at least two [[{ptype}]] rows (the uncoated coupon and one more)"
            )
        cols: dict[str, list[Any]] = {k: [] for k in ROW_FIELDS}
        names = list(row_names[ptype]) if row_names and len(row_names[ptype]) == len(rows) else []
        for i, row in enumerate(rows):
            where = names[i] if names else f"{ptype} row {i + 1}"
            if not isinstance(row, dict):
                raise ShrinkfoldError(f"{source}: {where}: must be a table")
            cols["sample"].append(str(row.get("sample", i + 1)))
            for key in ROW_FIELDS[1:]:
                cols[key].append(number(row, key, where))
            depth, chord, phi = cols["depth_mm"][-1], cols["width_mm"][-1], cols["curvature"][-1]
            if chord <= 0 or abs(depth / chord - phi) > CURVATURE_ROUNDING:
                raise ShrinkfoldError(
                    f"{source}: {where}: curvature {phi:g} is not depth/width "
                    f"{depth:g}/{chord:g} = {depth / chord if chord else math.inf:.4f}"
                )
        if cols["bar_width_mm"][0] != 0.0:
            raise ShrinkfoldError(
                f"{source}: {names[0] if names else f'{ptype} row 1'}: the first {ptype} row "
                f"must be the uncoated coupon (bar_width_mm = 0)"
            )
        curve = Curve(
            samples=tuple(cols["sample"]),
            widths_mm=tuple(cols["bar_width_mm"]),
            phis=tuple(cols["curvature"]),
            depths_mm=tuple(cols["depth_mm"]),
            chords_mm=tuple(cols["width_mm"]),
        )
        _check_monotone(source, ptype, curve, names)
        curves[ptype] = curve
    ratio = doc.get("shrink_ratio")
    if ratio is None:
        ratio = _shrink_ratio_from_uncoated(curves, film_t, patch_mm)
    elif not (isinstance(ratio, int | float) and 0 < ratio <= 1):
        raise ShrinkfoldError(f"{source}: header: 'shrink_ratio' must be in (0, 1]")
    raw_sim = doc.get("sim", {})
    if not isinstance(raw_sim, dict):
        raise ShrinkfoldError(f"{source}: [sim] must be a table")
    # sub-tables of [sim] (e.g. the temperature profile) are read by their own modules
    sim = {k: v for k, v in raw_sim.items() if not isinstance(v, dict | list)}
    if not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        for v in sim.values()
    ):
        raise ShrinkfoldError(f"{source}: [sim]: every parameter must be a finite number")
    if not 0 <= sim.get("poisson", 0.0) < 0.5:
        raise ShrinkfoldError(
            f"{source}: [sim]: poisson = {sim['poisson']}: Poisson's ratio must be in [0, 0.5)"
        )
    return Calibration(
        name=str(doc.get("name", Path(source).stem)),
        source=str(doc.get("source", source)),
        sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        text=text,
        measured_patch_mm=patch_mm,
        patch_size_mm=patch_mm,
        film_thickness_mm=film_t,
        resin_thickness_mm=resin_t,
        temperature_c=float(doc.get("temperature_c", math.nan)),
        shrink_ratio=float(ratio),
        curves=curves,
        sim={k: float(v) for k, v in sim.items()},
        lookup=parse_lookup(doc.get("lookup"), patch_mm, source),
        clamp=parse_clamp(doc.get("clamp"), patch_mm, source),
    )


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, mtime_ns: int) -> Calibration:
    text = Path(path).read_text(encoding="utf-8")
    display = path if not path.startswith(str(SHIPPED_DIR)) else f"calibration '{Path(path).stem}'"
    return parse_calibration(text, display)


def shipped_calibrations() -> list[str]:
    """Names of the calibrations shipped with shrinkfold."""
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.toml"))


def load_calibration(spec: str | Path | None = None) -> Calibration:
    """A shipped calibration by name (``default``) or a TOML file; read once per process.

    Raises:
        ShrinkfoldError: unknown name, unreadable or invalid file.
    """
    spec = spec or "default"
    path = Path(spec)
    if not path.suffix and (SHIPPED_DIR / f"{spec}.toml").exists():
        path = SHIPPED_DIR / f"{spec}.toml"
    if not path.is_file():
        raise ShrinkfoldError(
            f"calibration {str(spec)!r}: no such file or shipped name "
            f"(shipped: {', '.join(shipped_calibrations())})"
        )
    try:
        return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)
    except OSError as exc:
        raise ShrinkfoldError(f"{path}: cannot read: {exc.strerror}") from None


def assign_patterns(codes: Codes, calibration: Calibration, source: str | None = None) -> Codes:
    """Fill in every missing pattern from phi; check every phi against the calibration's range.

    ``calibration`` must already be scaled to ``codes.patch_size_mm``. Explicit patterns are kept
    as written (their printability is judged by the build's checks). Cross arm length and bar
    count defaults are left implicit, as CONTRACT defines them.

    Raises:
        ShrinkfoldError: a phi beyond the calibrated range.
    """
    out: list[Patch] = []
    for patch in codes.patches:
        try:
            calibration.check_phi(patch)
        except ShrinkfoldError as exc:
            raise ShrinkfoldError(f"{source}: {exc}" if source else str(exc)) from None
        if patch.pattern is None:
            patch = replace(patch, pattern=calibration.pattern_for(patch))
        out.append(patch)
    return replace(codes.with_patches(out), calibration=calibration.ref)


def default_arm_length(patch_size_mm: float) -> float:
    """CONTRACT: a cross arm is L - 1 mm unless given."""
    return patch_size_mm - CROSS_CLEARANCE_MM

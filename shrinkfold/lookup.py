"""The pattern lookup: phi -> a printable pattern, for every phi the film can reach (issue 7).

Table 2 covers one-axis phi 0.226-0.313 and dual-axis 0.077-0.192 with features of at least
0.5 mm; below that the paper's bars and crosses would need narrower features than MIP-SL prints.
The lookup adds *pattern families* whose every feature is >= 0.5 mm (fewer bars, short bars,
dashed bars, short-armed crosses, island arrays), each a one-parameter curve value -> phi
predicted by the calibrated simulator (``shrinkfold calibrate --synthesize``, sim/synthesize.py),
mapped onto the measurements through the simulator's own error on the Table 2 coupons.

Choice rule for a patch of phi (documented in docs/patterns.md):

1. the measured family (the paper's three bars / cross, Table 2) wherever it covers phi: a
   measurement beats a prediction;
2. else the family that covers phi and spreads the bend across the patch (one-axis: lines and
   bars through the patch before short bars: :func:`bend_spread`), then the fewest resin
   components, then the largest smallest feature (ties: fewer, larger features), its parameter
   interpolated linearly to hit phi;
3. else the nearest reachable phi (a family's end, or no pattern at the uncoated film's phi).

Pure: numpy and the codes types only. The lookup is stored in the calibration TOML as
``[[lookup.one_axis]]`` / ``[[lookup.dual_axis]]`` tables (see :func:`lookup_toml`).
"""

from __future__ import annotations

import copy
import itertools
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np

from shrinkfold.arcs import rescale_phi
from shrinkfold.codes import NO_PATTERN, PATTERN_FIELDS, Pattern, parse_pattern
from shrinkfold.errors import ShrinkfoldError, ShrinkfoldWarning, warn_unknown
from shrinkfold.rules import MIN_FEATURE_MM

#: Pattern JSON fields that are lengths (scaled with the patch size), dotted for ``params``.
LENGTH_FIELDS: Final = (
    "bar_width_mm",
    "length_mm",
    "arm_length_mm",
    "params.dash_mm",
    "params.gap_mm",
    "params.pitch_mm",
    "params.line_pitch_mm",
)
#: Pattern kinds allowed per patch type.
KINDS_FOR_TYPE: Final = {"one_axis": ("bars",), "dual_axis": ("cross", "dots")}
#: A target phi this close to a family's end counts as covered (phi is read to 1e-3).
PHI_EPS: Final = 1e-6


def get_field(obj: Mapping[str, Any], name: str) -> Any:
    """A (possibly dotted, ``params.x``) field of a pattern JSON object; None when absent."""
    head, _, rest = name.partition(".")
    value = obj.get(head)
    if rest:
        return value.get(rest) if isinstance(value, Mapping) else None
    return value


def set_field(obj: dict[str, Any], name: str, value: Any) -> None:
    """Set a (possibly dotted) field of a pattern JSON object in place."""
    head, _, rest = name.partition(".")
    if rest:
        obj.setdefault(head, {})[rest] = value
    else:
        obj[head] = value


def with_field(pattern: Mapping[str, Any], name: str, value: Any) -> dict[str, Any]:
    """A copy of a pattern JSON object with one (possibly dotted) field set."""
    out = copy.deepcopy(dict(pattern))
    set_field(out, name, value)
    return out


def scale_lengths(pattern: Mapping[str, Any], scale: float, keep: str) -> dict[str, Any]:
    """A copy of a pattern JSON object with every length but ``keep`` times ``scale`` (mm,
    rounded to 0.1 um)."""
    out = copy.deepcopy(dict(pattern))
    for name in LENGTH_FIELDS:
        if name != keep and (v := get_field(out, name)) is not None:
            set_field(out, name, round(float(v) * scale, 4))
    return out


def min_feature_mm(pattern: Mapping[str, Any], patch_size_mm: float) -> float:
    """The smallest resin feature or gap of a pattern JSON object, mm (what the 0.5 mm rule
    judges): widths, dashes and the gaps between dashes, bars and islands."""
    sizes = [
        float(v)
        for f in ("bar_width_mm", "params.dash_mm", "params.gap_mm")
        if (v := get_field(pattern, f)) is not None
    ]
    width = get_field(pattern, "bar_width_mm")
    count = get_field(pattern, "count")
    if pattern.get("kind") == "bars" and width is not None and count and count > 1:
        sizes.append(patch_size_mm / float(count) - float(width))
    line_pitch = get_field(pattern, "params.line_pitch_mm")
    if line_pitch is not None and width is not None:
        sizes.append(float(line_pitch) - float(width))
    pitch = get_field(pattern, "params.pitch_mm")
    if pitch is not None and width is not None:
        sizes.append(float(pitch) - float(width))
    return min(sizes) if sizes else math.inf


@dataclass(frozen=True)
class Family:
    """One pattern family: a template pattern with one length varied, and its phi curve.

    Attributes:
        ptype: ``one_axis`` or ``dual_axis``.
        label: what a person calls it (``"1 bar"``, ``"short cross"``).
        template: pattern JSON fields (CONTRACT pattern object, no ``side``), mm.
        vary: the field the parameter sets (dotted for params, e.g. ``params.dash_mm``).
        values: (n,) the parameter's values, mm, phi increasing along them.
        phi: (n,) caliper phi used for the choice (predicted, mapped onto the measurements).
        phi_sim: (n,) the simulator's own caliper phi (equal to ``phi`` for measured rows).
        chord_mm: (n,) the caliper chord of each sample, mm (for the patch-size rule).
        components: resin components per patch (the "fewer features" of the tie rule).
        measured: True for the paper's Table 2 family.
        phi_part: (n,) the phi each sample bends a part to (one-axis families: the arc of a
            tile's centre patch, shifted like ``phi`` onto the measurements; docs/patterns.md,
            "Lines"), what the choice matches the mapper's phi with; None: ``phi`` (the
            coupon's reading, as the paper's method takes it).
    """

    ptype: str
    label: str
    template: Mapping[str, Any]
    vary: str
    values: tuple[float, ...]
    phi: tuple[float, ...]
    phi_sim: tuple[float, ...]
    chord_mm: tuple[float, ...]
    components: int
    measured: bool = False
    phi_part: tuple[float, ...] | None = None

    @property
    def choice_phi(self) -> tuple[float, ...]:
        """(n,) the phi the choice rule reads: ``phi_part`` where known, else ``phi``."""
        return self.phi_part if self.phi_part is not None else self.phi

    @property
    def phi_range(self) -> tuple[float, float]:
        return (self.choice_phi[0], self.choice_phi[-1])

    def covers(self, phi: float) -> bool:
        lo, hi = self.phi_range
        return lo - PHI_EPS <= phi <= hi + PHI_EPS

    def value_for(self, phi: float) -> float:
        """The parameter (mm) that gives ``phi`` (:attr:`choice_phi`), linear between samples,
        clamped to the ends."""
        return float(np.interp(phi, self.choice_phi, self.values))

    def pattern_json(self, value: float, side: str) -> dict[str, Any]:
        obj = with_field(self.template, self.vary, round(float(value), 3))
        obj["side"] = side
        return obj

    def pattern(self, value: float, side: str) -> Pattern:
        with warnings.catch_warnings():  # unknown template fields: warned once, by parse_family
            warnings.simplefilter("ignore", ShrinkfoldWarning)
            return parse_pattern(self.pattern_json(value, side), f"lookup family '{self.label}'")

    def scaled(self, scale: float, thickness_mm: float, patch_size_mm: float) -> Family | None:
        """This family on patches ``scale`` times the size: same bend radius per sample (the
        calibration's patch-size rule); samples whose features fall below 0.5 mm are dropped.
        None when none is left."""
        template = scale_lengths(self.template, scale, self.vary)
        keep = []
        parts = self.choice_phi
        for value, phi, part, chord in zip(
            self.values, self.phi, parts, self.chord_mm, strict=True
        ):
            probe = with_field(template, self.vary, value * scale)
            if min_feature_mm(probe, patch_size_mm) >= MIN_FEATURE_MM - 1e-9:
                keep.append(
                    (
                        value * scale,
                        rescale_phi(phi, chord, thickness_mm, scale),
                        rescale_phi(part, chord, thickness_mm, scale),
                        chord,
                    )
                )
        if len(keep) < 2:
            return None
        values, phis, part_phis, chords = zip(*keep, strict=True)
        ratio = [p / q if q else 1.0 for p, q in zip(self.phi_sim, self.phi, strict=True)]
        sims = tuple(p * r for p, r in zip(phis, ratio, strict=False))
        return replace(
            self,
            template=template,
            values=tuple(values),
            phi=tuple(phis),
            phi_sim=sims,
            chord_mm=tuple(c * scale for c in chords),
            phi_part=tuple(part_phis) if self.phi_part is not None else None,
        )


@dataclass(frozen=True)
class PatternLookup:
    """The families of one film stack at one patch size (mm)."""

    patch_size_mm: float
    families: Mapping[str, tuple[Family, ...]]

    def sim_slope(self, ptype: str, phi: float, part: bool = False) -> float:
        """d phi_sim / d phi at ``phi``: how the simulator's reading moves with the mapped phi
        (every family of a type shares the one transfer map, so their samples are pooled);
        1 outside the samples, where the map is a shift, and for a pattern read as the bend in
        a part (``part``: ``phi_part`` is the simulator's own reading, shifted)."""
        if part:  # phi_part is the simulator's own reading, shifted: slope 1
            return 1.0
        pairs = sorted(
            {(a, b) for f in self.families[ptype] for a, b in zip(f.phi, f.phi_sim, strict=True)}
        )
        if len(pairs) < 2 or not pairs[0][0] <= phi <= pairs[-1][0]:
            return 1.0
        xs = np.array([a for a, _ in pairs])
        ys = np.array([b for _, b in pairs])
        h = 0.01
        lo, hi = max(phi - h, xs[0]), min(phi + h, xs[-1])
        if hi - lo < 1e-9:
            return 1.0
        slope = (np.interp(hi, xs, ys) - np.interp(lo, xs, ys)) / (hi - lo)
        return float(np.clip(slope, 0.2, 5.0))

    def for_patch_size(self, patch_size_mm: float, thickness_mm: float) -> PatternLookup:
        scale = patch_size_mm / self.patch_size_mm
        if abs(scale - 1) < 1e-12:
            return self
        out: dict[str, tuple[Family, ...]] = {}
        for ptype, fams in self.families.items():
            scaled = (f.scaled(scale, thickness_mm, patch_size_mm) for f in fams)
            out[ptype] = tuple(f for f in scaled if f is not None)
        return PatternLookup(patch_size_mm, out)

    def choose(
        self,
        ptype: str,
        phi: float,
        side: str,
        measured: Family | None,
        uncoated_phi: float,
        prefer: str | None = None,
    ) -> tuple[Pattern, Family | None]:
        """The pattern for ``phi`` (the module's choice rule) and the family it came from.

        ``prefer`` names a family that goes first wherever it covers phi (the closed loop
        tries each family this way; the open-loop rule has none).
        """
        families = ([measured] if measured is not None else []) + list(self.families[ptype])
        covering = [f for f in families if f.covers(phi)]
        if covering:
            fam = min(
                covering,
                key=lambda f: (f.label != prefer, *_rank(f, f.value_for(phi), self.patch_size_mm)),
            )
            return fam.pattern(fam.value_for(phi), side), fam
        best: tuple[float, Family | None] = (abs(phi - uncoated_phi), None)
        for fam in families:
            for end in fam.phi_range:
                if abs(phi - end) < best[0]:
                    best = (abs(phi - end), fam)
        nearest = best[1]
        if nearest is None:
            return NO_PATTERN, None
        return nearest.pattern(nearest.value_for(phi), side), nearest


def reads_as_part(ptype: str, pattern: Pattern | None) -> bool:
    """Whether the lookup gives ``pattern``'s phi as the bend in a part (``phi_part``: every
    synthesized one-axis family) rather than as a coupon's caliper reading (the paper's three
    bars, measured in Table 2, and every dual-axis family)."""
    if ptype != "one_axis" or pattern is None or pattern.kind != "bars":
        return False
    paper = (
        pattern.count == 3
        and pattern.length_mm is None
        and pattern.dashes is None
        and pattern.line_pitch_mm is None
    )
    return not paper


def bend_spread(fam: Family) -> int:
    """How a one-axis family spreads the bend across the axis: 0 through the patch (lines, and
    bars solid or dashed with no ``length_mm``), 1 short bars (every other type: 0). A caliper
    reads the depth of a coupon, and a bend gathered under a short bar reads deeper than the
    same turning spread evenly: on the gentle cylinder (R 12 mm) the short bars chosen for phi
    0.145 folded the part to a radius of 20 mm (docs/patterns.md, "Lines")."""
    if fam.ptype != "one_axis":
        return 0
    short = get_field(fam.template, "length_mm") is not None or fam.vary == "length_mm"
    return 1 if short else 0


def _rank(fam: Family, value: float, patch_size_mm: float) -> tuple[int, int, int, float]:
    probe = fam.pattern_json(value, "top")
    return (
        0 if fam.measured else 1,
        bend_spread(fam),
        fam.components,
        -min_feature_mm(probe, patch_size_mm),
    )


def _floats(raw: Any, what: str, n: int | None) -> tuple[float, ...]:
    if not isinstance(raw, list) or not raw or (n is not None and len(raw) != n):
        size = f" of {n}" if n is not None else ""
        raise ValueError(f"'{what}' must be a non-empty list{size} of numbers")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw):
        raise ValueError(f"'{what}' must hold numbers only")
    if not all(math.isfinite(v) and v >= 0 for v in raw):
        raise ValueError(f"'{what}' must hold finite numbers >= 0")
    return tuple(float(v) for v in raw)


def parse_family(raw: Any, ptype: str, index: int, source: str) -> Family:
    """One ``[[lookup.<ptype>]]`` table.

    Raises:
        ShrinkfoldError: naming ``source``, the table and the field.
    """
    where = f"{source}: [[lookup.{ptype}]] {index + 1}"
    if not isinstance(raw, dict):
        raise ShrinkfoldError(f"{where}: must be a table")
    try:
        label = str(raw.get("label", f"{ptype} family {index + 1}"))
        template = raw.get("pattern")
        if not isinstance(template, dict):
            raise ValueError("'pattern' must be an inline table (the pattern object)")
        if template.get("kind") not in KINDS_FOR_TYPE[ptype]:
            allowed = ", ".join(KINDS_FOR_TYPE[ptype])
            raise ValueError(f"pattern kind {template.get('kind')!r}: allowed {allowed}")
        warn_unknown(
            where, [key for key in template if key not in PATTERN_FIELDS], "pattern fields"
        )
        vary = raw.get("vary")
        if vary not in LENGTH_FIELDS:
            raise ValueError(f"'vary' {vary!r}: allowed {', '.join(LENGTH_FIELDS)}")
        values = _floats(raw.get("values"), "values", None)
        n = len(values)
        phi = _floats(raw.get("phi"), "phi", n)
        phi_sim = _floats(raw.get("phi_sim", list(phi)), "phi_sim", n)
        chord = _floats(raw.get("chord_mm"), "chord_mm", n)
        if n < 2 or any(b <= a for a, b in itertools.pairwise(phi)):
            raise ValueError("'phi' must have two or more strictly increasing values")
        components = raw.get("components", 1)
        if not isinstance(components, int) or components < 1:
            raise ValueError("'components' must be an integer >= 1")
        part = _floats(raw["phi_part"], "phi_part", n) if "phi_part" in raw else None
        if part is not None and any(b <= a for a, b in itertools.pairwise(part)):
            raise ValueError("'phi_part' must be strictly increasing")
        family = Family(
            ptype, label, template, vary, values, phi, phi_sim, chord, components, phi_part=part
        )
        family.pattern(values[0], "top")  # the template must make a valid pattern
    except ValueError as exc:
        raise ShrinkfoldError(f"{where}: {exc}") from None
    except ShrinkfoldError as exc:
        raise ShrinkfoldError(f"{where}: {exc}") from None
    return family


def parse_lookup(raw: Any, patch_size_mm: float, source: str) -> PatternLookup | None:
    """The ``[lookup]`` table of a calibration file (None when absent)."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ShrinkfoldError(f"{source}: [lookup] must hold [[lookup.one_axis]] tables")
    unknown = set(raw) - set(KINDS_FOR_TYPE)
    if unknown:
        raise ShrinkfoldError(
            f"{source}: [lookup]: unknown type {sorted(unknown)[0]!r} (one_axis, dual_axis)"
        )
    families = {
        ptype: tuple(parse_family(f, ptype, i, source) for i, f in enumerate(raw.get(ptype, [])))
        for ptype in KINDS_FOR_TYPE
    }
    return PatternLookup(patch_size_mm, families)


def toml_value(value: Any) -> str:
    """One TOML value (inline tables and arrays included) for the files shrinkfold writes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = f"{value:.6g}"
        return text if any(c in text for c in ".ein") else text + ".0"  # stays a TOML float
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def lookup_toml(families: Sequence[Family]) -> str:
    """The ``[[lookup.<type>]]`` tables of ``families`` (appended to a calibration file)."""
    lines: list[str] = []
    for f in families:
        lines += [
            f"[[lookup.{f.ptype}]]",
            f"label = {toml_value(f.label)}",
            f"pattern = {toml_value(dict(f.template))}",
            f"vary = {toml_value(f.vary)}",
            f"components = {f.components}",
            f"values = {toml_value([round(v, 4) for v in f.values])}",
            f"phi = {toml_value([round(v, 4) for v in f.phi])}",
            f"phi_sim = {toml_value([round(v, 4) for v in f.phi_sim])}",
            f"chord_mm = {toml_value([round(v, 4) for v in f.chord_mm])}",
            *(
                [f"phi_part = {toml_value([round(v, 4) for v in f.phi_part])}"]
                if f.phi_part is not None
                else []
            ),
            "",
        ]
    return "\n".join(lines)

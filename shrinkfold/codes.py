"""Folding codes: the typed model of ``codes.json`` (CONTRACT), its validating reader and writer.

A design is a set of square patches on a grid of pitch ``patch_size_mm`` (L). Patch (row, col)
covers ``x in [x0 + col*L, x0 + (col+1)*L]``, ``y in [y0 + row*L, ...]``, (x0, y0) the lower-left
corner of the film outline's bounding box. The grid may be irregular at the outline: patches are a
sparse set keyed by (row, col), and a patch cut by the outline is marked ``clipped``.

Every error of the reader is a :class:`~shrinkfold.errors.ShrinkfoldError` naming the file, the
patch (row, col) and the field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final, Literal, cast, get_args

from shrinkfold.errors import ShrinkfoldError, atomic_write_text, warn_unknown, where_patch
from shrinkfold.rings import ring_crossing
from shrinkfold.rules import FLAT_PHI, GRID_TOL_MM, MIN_FEATURE_MM, PATTERN_CLEARANCE_MM

CODES_VERSION: Final = 1

PatchType = Literal["flat", "one_axis", "dual_axis"]
Orientation = Literal["up", "down", "flat"]
PatternKind = Literal["none", "bars", "cross", "dots"]
Side = Literal["top", "bottom"]

PATCH_TYPES: Final[tuple[str, ...]] = get_args(PatchType)
ORIENTATIONS: Final[tuple[str, ...]] = get_args(Orientation)
PATTERN_KINDS: Final[tuple[str, ...]] = get_args(PatternKind)
SIDES: Final[tuple[str, ...]] = get_args(Side)

#: Which side carries the resin for a given orientation (CONTRACT: ``up`` = pattern on the bottom).
SIDE_FOR_ORIENTATION: Final[dict[str, Side]] = {"up": "bottom", "down": "top"}
#: Which pattern kinds a patch type may carry.
KINDS_FOR_TYPE: Final[dict[str, tuple[str, ...]]] = {
    "flat": ("none",),
    "one_axis": ("none", "bars"),
    "dual_axis": ("none", "cross", "dots"),
}
#: The ``params`` keys of each pattern family (docs/patterns.md); other keys are kept and ignored.
FAMILY_PARAMS: Final[dict[str, tuple[str, ...]]] = {
    "none": (),
    "bars": ("dash_mm", "gap_mm", "line_pitch_mm"),
    "cross": (),
    "dots": ("pitch_mm", "count"),
}
#: The ``params`` keys that make bars dashed.
DASH_PARAMS: Final = ("dash_mm", "gap_mm")
#: ``params`` key of bars drawn as lines (docs/patterns.md).
LINE_PITCH_PARAM: Final = "line_pitch_mm"
#: ``params`` key every drawn kind accepts: the pattern's shift [du, dv] in the patch frame (mm),
#: set where the outline clips a patch so the pattern lands on the film that is kept.
OFFSET_PARAM: Final = "offset_mm"
#: ``params`` key any pattern (``none`` included) accepts: the edge of a square of resin centred
#: on the patch, sides along its frame, printed on **both** sides (docs/patterns.md, metric
#: control). Coated on both faces the film there neither shrinks nor bends, so the patch shrinks
#: less in plane: the graded in-plane shrink a doubly curved target needs.
CLAMP_PARAM: Final = "clamp_mm"
#: Most parallel bars a one-axis pattern may have (issue 7: the families' bar count is 1-3).
MAX_BARS: Final = 3
#: Slack of the family rules, mm: values written at 1e-6 mm resolution must read back valid.
_FAMILY_TOL_MM: Final = 1e-5

Point = tuple[float, float]
Ring = tuple[Point, ...]


@dataclass(frozen=True)
class FilmSettings:
    """The film stack. Thicknesses in mm; ``shrink_ratio`` overrides the calibration's R."""

    thickness_mm: float = 0.3
    resin_thickness_mm: float = 0.1
    shrink_ratio: float | None = None


@dataclass(frozen=True)
class CalibrationRef:
    """Which calibration produced the patterns: a shipped name, optionally pinned by sha256."""

    name: str = "default"
    sha256: str | None = None


@dataclass(frozen=True)
class Piece:
    """One connected piece of film: outer ring counter-clockwise, holes clockwise (mm)."""

    outer: Ring
    holes: tuple[Ring, ...] = ()


@dataclass(frozen=True)
class Pattern:
    """The resin constraint pattern of one patch (CONTRACT: pattern geometry; docs/patterns.md).

    Attributes:
        kind: ``none``, ``bars`` (one-axis), ``cross`` or ``dots`` (dual-axis).
        side: ``top`` or ``bottom``; None only for ``none``.
        bar_width_mm: width of each bar or of both cross arms (l1 / l2 in the paper); for
            ``dots`` the edge of each square island (mm).
        count: number of parallel bars (bars only, 1-3; the paper uses 3).
        length_mm: bar length; None = through the whole patch.
        arm_length_mm: cross arm length; None = L - 1 mm.
        params: the family parameters: ``dash_mm`` and ``gap_mm`` make bars dashed,
            ``line_pitch_mm`` makes them lines (one bar every pitch, see :mod:`layout`); ``dots``
            need ``pitch_mm`` and may give ``count`` (islands per row, odd); any drawn kind
            may give ``offset_mm`` [du, dv], its shift in the patch frame. Other keys are kept
            and ignored.
    """

    kind: PatternKind = "none"
    side: Side | None = None
    bar_width_mm: float | None = None
    count: int = 3
    length_mm: float | None = None
    arm_length_mm: float | None = None
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def dashes(self) -> tuple[float, float] | None:
        """(dash_mm, gap_mm) of dashed bars; None for solid bars and the other kinds.

        Raises:
            ValueError: only one of the two is given, or one is not a number.
        """
        if self.kind != "bars" or not any(k in self.params for k in DASH_PARAMS):
            return None
        return (_param_number(self.params, "dash_mm"), _param_number(self.params, "gap_mm"))

    @property
    def line_pitch_mm(self) -> float | None:
        """Line pitch of bars drawn as lines (mm, ``params.line_pitch_mm``); None otherwise."""
        if self.kind != "bars" or LINE_PITCH_PARAM not in self.params:
            return None
        return _param_number(self.params, LINE_PITCH_PARAM)

    @property
    def pitch_mm(self) -> float | None:
        """Grid pitch of a ``dots`` pattern (mm, island centre to centre); None otherwise.

        Raises:
            ValueError: a ``dots`` pattern without a numeric ``params.pitch_mm``.
        """
        return _param_number(self.params, "pitch_mm") if self.kind == "dots" else None

    @property
    def offset(self) -> tuple[float, float]:
        """(du, dv): the pattern's shift in the patch frame (mm), (0, 0) unless
        ``params.offset_mm`` gives it (see :func:`validate_pattern`)."""
        value = self.params.get(OFFSET_PARAM)
        if value is None:
            return (0.0, 0.0)
        return (float(value[0]), float(value[1]))

    @property
    def clamp_mm(self) -> float | None:
        """Edge of the two-sided clamp square (mm, ``params.clamp_mm``); None without one.

        Raises:
            ValueError: ``params.clamp_mm`` is not a finite number.
        """
        return _param_number(self.params, CLAMP_PARAM) if CLAMP_PARAM in self.params else None


NO_PATTERN: Final = Pattern()


def with_clamp(pattern: Pattern, clamp_mm: float | None) -> Pattern:
    """``pattern`` with its two-sided clamp set to ``clamp_mm`` (None or 0: removed)."""
    params = {k: v for k, v in pattern.params.items() if k != CLAMP_PARAM}
    if clamp_mm:
        params[CLAMP_PARAM] = float(clamp_mm)
    return replace(pattern, params=params)


def _validate_lines(pattern: Pattern, patch_size_mm: float | None) -> None:
    """The rules of bars drawn as lines (``params.line_pitch_mm``; docs/patterns.md).

    Raises:
        ValueError: naming the field.
    """
    pitch = _param_number(pattern.params, LINE_PITCH_PARAM)
    width = float(pattern.bar_width_mm or 0.0)
    if pattern.count != 1:
        raise ValueError(
            f"lines ('params.{LINE_PITCH_PARAM}') draw one bar per pitch: 'count' must be 1, "
            f"got {pattern.count}"
        )
    if pattern.length_mm is not None or any(k in pattern.params for k in DASH_PARAMS):
        raise ValueError(
            f"lines ('params.{LINE_PITCH_PARAM}') run through the whole patch: no "
            f"'length_mm', 'params.dash_mm' or 'params.gap_mm'"
        )
    # along the grid a line at a patch edge moves inside by up to half its width
    gap = pitch - 1.5 * width
    if gap < MIN_FEATURE_MM - _FAMILY_TOL_MM:
        raise ValueError(
            f"field 'params.{LINE_PITCH_PARAM}' {pitch:g} mm leaves {gap:g} mm between "
            f"{width:g} mm lines (pitch - 1.5 width: a line at a patch edge moves inside by up "
            f"to half its width); gaps must be >= {MIN_FEATURE_MM} mm"
        )
    if patch_size_mm is not None and pitch > math.sqrt(2.0) * patch_size_mm + _FAMILY_TOL_MM:
        raise ValueError(
            f"field 'params.{LINE_PITCH_PARAM}' {pitch:g} mm is wider than the "
            f"{math.sqrt(2.0) * patch_size_mm:.4g} mm diagonal of the patch (its phase would "
            f"move the lines off it)"
        )


def _param_number(params: Mapping[str, Any], key: str) -> float:
    """A numeric family parameter, finite.

    Raises:
        ValueError: missing or not a finite number, naming ``params.<key>``.
    """
    if key not in params:
        raise ValueError(f"field 'params.{key}' is missing")
    value = params[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"field 'params.{key}' must be a finite number, got {json.dumps(value)}")
    return float(value)


def dash_extent(pattern: Pattern, patch_size_mm: float) -> float:
    """The length along a dashed bar that its dashes may occupy (mm): ``length_mm`` when given,
    at most L - 1 mm so the dashes keep the cross arms' clearance to the next patch."""
    span = patch_size_mm - PATTERN_CLEARANCE_MM
    return span if pattern.length_mm is None else min(pattern.length_mm, span)


def dots_per_row(pattern: Pattern, patch_size_mm: float) -> int:
    """Islands per row (and per column) of a ``dots`` pattern: ``params.count`` when given, else
    the largest odd n with (n - 1) * pitch + edge <= L - 1 mm; 0 when not even one fits."""
    if "count" in pattern.params:
        return int(pattern.params["count"])
    pitch = cast(float, pattern.pitch_mm)
    room = patch_size_mm - PATTERN_CLEARANCE_MM - float(pattern.bar_width_mm or 0.0)
    if room < -_FAMILY_TOL_MM:
        return 0
    n = math.floor((max(room, 0.0) + _FAMILY_TOL_MM) / pitch) + 1
    return n if n % 2 == 1 else n - 1


def validate_pattern(pattern: Pattern, patch_size_mm: float | None) -> None:
    """Check a pattern's family parameters against the patch size L (docs/patterns.md).

    The reader calls this for every pattern it reads; a pattern made in Python (a design's
    ``Pattern``, a lookup's choice) can be checked the same way. Widths below 0.5 mm are left to
    the build's checks (they report the printable phi range); what is refused here are values no
    check could judge: a 4th bar, half a dash specification, dashes or gaps below 0.5 mm, a dot
    pitch that leaves less than 0.5 mm between islands, an island array that does not fit.
    ``patch_size_mm`` None skips the rules that need L (a dash longer than the bar's extent, an
    array wider than L - 1 mm).

    Raises:
        ValueError: naming the field (the caller adds file and patch).
    """
    L = patch_size_mm
    if OFFSET_PARAM in pattern.params:
        value = pattern.params[OFFSET_PARAM]
        if (
            not isinstance(value, list | tuple)
            or len(value) != 2
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        ):
            raise ValueError(
                f"field 'params.{OFFSET_PARAM}' must be [du, dv], two finite numbers (mm), "
                f"got {json.dumps(value)}"
            )
        # the shift is in the turned patch frame: its centre stays within L / sqrt 2 of the
        # patch centre whatever the axis (the square's circumscribed circle)
        reach = L / math.sqrt(2.0) if L is not None else None
        if reach is not None and math.hypot(*value) > reach + _FAMILY_TOL_MM:
            raise ValueError(
                f"field 'params.{OFFSET_PARAM}' {json.dumps(value)} moves the pattern's centre "
                f"off the {L:g} mm patch (at most {reach:.4g} mm from its centre)"
            )
    if CLAMP_PARAM in pattern.params:
        edge = pattern.clamp_mm
        assert edge is not None
        if edge < MIN_FEATURE_MM - _FAMILY_TOL_MM:
            raise ValueError(
                f"field 'params.{CLAMP_PARAM}' {edge:g} mm is below the {MIN_FEATURE_MM} mm "
                f"MIP-SL minimum"
            )
        span = None if L is None else L - PATTERN_CLEARANCE_MM
        if span is not None and edge > span + _FAMILY_TOL_MM:
            raise ValueError(
                f"field 'params.{CLAMP_PARAM}' {edge:g} mm is wider than L - "
                f"{PATTERN_CLEARANCE_MM:g} = {span:g} mm (the clearance to the next patch)"
            )
    for key in pattern.params:
        owners = [k for k, keys in FAMILY_PARAMS.items() if key in keys]
        if owners and pattern.kind not in owners:
            raise ValueError(
                f"field 'params.{key}' belongs to '{owners[0]}' patterns, "
                f"not to a '{pattern.kind}' pattern"
            )
    if pattern.kind == "bars":
        count = pattern.count
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_BARS:
            raise ValueError(f"field 'count' must be 1, 2 or {MAX_BARS} bars, got {count!r}")
        if LINE_PITCH_PARAM in pattern.params:
            _validate_lines(pattern, L)
        given = [k for k in DASH_PARAMS if k in pattern.params]
        if len(given) == 1:
            raise ValueError(
                f"dashed bars need both 'params.dash_mm' and 'params.gap_mm'; "
                f"only 'params.{given[0]}' is given"
            )
        dashes = pattern.dashes
        if dashes is None:
            return
        for key, value in zip(("dash_mm", "gap_mm"), dashes, strict=True):
            if value < MIN_FEATURE_MM - _FAMILY_TOL_MM:
                raise ValueError(
                    f"field 'params.{key}' {value:g} mm is below the {MIN_FEATURE_MM} mm "
                    f"MIP-SL minimum"
                )
        if L is None:
            return
        extent = dash_extent(pattern, L)
        if dashes[0] > extent + _FAMILY_TOL_MM:
            raise ValueError(
                f"field 'params.dash_mm' {dashes[0]:g} mm: no dash fits the bar's {extent:g} mm "
                f"(its length_mm, at most L - {PATTERN_CLEARANCE_MM:g} mm)"
            )
    elif pattern.kind == "dots":
        pitch = pattern.pitch_mm
        edge = float(pattern.bar_width_mm or 0.0)
        assert pitch is not None  # kind is dots
        if pitch <= 0:
            raise ValueError(f"field 'params.pitch_mm' must be > 0, got {pitch:g}")
        if pitch - edge < MIN_FEATURE_MM - _FAMILY_TOL_MM:
            raise ValueError(
                f"field 'params.pitch_mm' {pitch:g} mm leaves {pitch - edge:g} mm between "
                f"{edge:g} mm islands; gaps must be >= {MIN_FEATURE_MM} mm "
                f"(pitch >= {edge + MIN_FEATURE_MM:g} mm)"
            )
        if "count" in pattern.params:
            n = pattern.params["count"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1 or n % 2 == 0:
                raise ValueError(
                    f"field 'params.count' must be an odd integer >= 1 (one island at the "
                    f"centre), got {json.dumps(n)}"
                )
        if L is None:
            return
        span = L - PATTERN_CLEARANCE_MM
        if "count" in pattern.params:
            n = pattern.params["count"]
            need = (n - 1) * pitch + edge
            if need > span + _FAMILY_TOL_MM:
                raise ValueError(
                    f"field 'params.count' {n}: {n} islands per row span {need:g} mm, more than "
                    f"L - {PATTERN_CLEARANCE_MM:g} = {span:g} mm"
                )
        elif dots_per_row(pattern, L) < 1:
            raise ValueError(
                f"a {edge:g} mm island does not fit a {L:g} mm patch with "
                f"{PATTERN_CLEARANCE_MM:g} mm clearance"
            )


@dataclass(frozen=True)
class Patch:
    """One folding unit (paper Sec. 2.2): type, axis (deg from +x), caliper phi, orientation."""

    row: int
    col: int
    center_mm: Point
    type: PatchType
    axis_deg: float = 0.0
    phi: float = 0.0
    orientation: Orientation = "flat"
    clipped: bool = False
    pattern: Pattern | None = None
    label: str | None = None

    @property
    def key(self) -> tuple[int, int]:
        return (self.row, self.col)

    @property
    def where(self) -> str:
        return where_patch(self.row, self.col)


@dataclass(frozen=True)
class Codes:
    """The whole ``codes.json``: grid pitch, film, calibration reference, outline and patches."""

    patch_size_mm: float
    patches: tuple[Patch, ...]
    film: FilmSettings = FilmSettings()
    calibration: CalibrationRef = CalibrationRef()
    outline: tuple[Piece, ...] | None = None
    version: int = CODES_VERSION
    units: str = "mm"

    def patch(self, row: int, col: int) -> Patch:
        for p in self.patches:
            if p.row == row and p.col == col:
                return p
        raise KeyError((row, col))

    def origin(self) -> Point:
        """(x0, y0): the lower-left corner of the outline's bounding box (mm)."""
        return grid_origin(self.patch_size_mm, self.patches, self.outline)

    def with_patches(self, patches: Iterable[Patch]) -> Codes:
        return replace(self, patches=tuple(patches))


def grid_origin(
    patch_size_mm: float, patches: Sequence[Patch], outline: Sequence[Piece] | None
) -> Point:
    """The grid origin (x0, y0) in mm: outline bbox corner, else derived from the patch centres."""
    if outline:
        xs = [x for piece in outline for x, _ in piece.outer]
        ys = [y for piece in outline for _, y in piece.outer]
        return (min(xs), min(ys))
    if not patches:
        return (0.0, 0.0)
    L = patch_size_mm
    return (
        min(p.center_mm[0] - (p.col + 0.5) * L for p in patches),
        min(p.center_mm[1] - (p.row + 0.5) * L for p in patches),
    )


def grid_center(origin: Point, patch_size_mm: float, row: int, col: int) -> Point:
    """Centre of the full square of patch (row, col), mm."""
    return (origin[0] + (col + 0.5) * patch_size_mm, origin[1] + (row + 0.5) * patch_size_mm)


# ----------------------------------------------------------------------------------------------
# Reading


PATCH_FIELDS: Final = (
    "row",
    "col",
    "center_mm",
    "type",
    "axis_deg",
    "phi",
    "orientation",
    "clipped",
    "pattern",
    "label",
)
PATTERN_FIELDS: Final = (
    "kind",
    "side",
    "bar_width_mm",
    "count",
    "length_mm",
    "arm_length_mm",
    "params",
)


#: Pattern fields that belong to another kind, per kind: (field, the kind it belongs to).
FOREIGN_PATTERN_FIELDS: Final[dict[str, dict[str, str]]] = {
    "bars": {"arm_length_mm": "cross"},
    "cross": {"length_mm": "bars"},
    "dots": {"length_mm": "bars", "arm_length_mm": "cross"},
}


class _Reader:
    """Validates one decoded JSON document; every failure names ``source``, the patch and field."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.unknown: list[str] = []  # fields read past: "where 'name'", in the file's order

    def known(self, obj: Mapping[str, Any], where: str | None, fields: Iterable[str]) -> None:
        """Note the keys of ``obj`` this reader does not know (the schema lets readers ignore
        them; a misspelt optional field would otherwise fall back to its default unseen)."""
        allowed = set(fields)
        for key in obj:
            if key not in allowed:
                self.unknown.append(f"{where} '{key}'" if where else f"'{key}'")

    def fail(self, where: str | None, message: str) -> ShrinkfoldError:
        parts = [self.source] + ([where] if where else []) + [message]
        return ShrinkfoldError(": ".join(parts))

    def number(
        self,
        obj: Mapping[str, Any],
        key: str,
        where: str | None,
        *,
        positive: bool = False,
        minimum: float | None = None,
        default: float | None = None,
    ) -> float:
        if key not in obj:
            if default is not None:
                return default
            raise self.fail(where, f"field '{key}' is missing")
        value = obj[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"field '{key}' must be a number, got {json.dumps(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, f"field '{key}' is {value}, not a finite number")
        if positive and value <= 0:
            raise self.fail(where, f"field '{key}' must be > 0, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(where, f"field '{key}' must be >= {minimum:g}, got {value:g}")
        return value

    def integer(self, obj: Mapping[str, Any], key: str, where: str | None, minimum: int) -> int:
        if key not in obj:
            raise self.fail(where, f"field '{key}' is missing")
        value = obj[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"field '{key}' must be an integer, got {json.dumps(value)}")
        if value < minimum:
            raise self.fail(where, f"field '{key}' must be >= {minimum}, got {value}")
        return value

    def choice(
        self, obj: Mapping[str, Any], key: str, where: str | None, allowed: Sequence[str]
    ) -> str:
        if key not in obj:
            raise self.fail(where, f"field '{key}' is missing")
        value = obj[key]
        if value not in allowed:
            raise self.fail(
                where, f"field '{key}' is {json.dumps(value)}; allowed: {', '.join(allowed)}"
            )
        return cast(str, value)

    def mapping(self, value: Any, what: str, where: str | None) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, f"{what} must be an object, got {type(value).__name__}")
        return value

    def ring(self, value: Any, where: str) -> Ring:
        if not isinstance(value, list) or len(value) < 3:
            raise self.fail(where, "a ring needs at least 3 [x, y] points")
        points: list[Point] = []
        for i, pt in enumerate(value):
            ok = (
                isinstance(pt, list)
                and len(pt) == 2
                and all(isinstance(c, int | float) and not isinstance(c, bool) for c in pt)
                and all(math.isfinite(float(c)) for c in pt)
            )
            if not ok:
                raise self.fail(where, f"point {i} must be [x, y] finite numbers, got {pt!r}")
            points.append((float(pt[0]), float(pt[1])))
        crossing = ring_crossing(points)
        if crossing is not None:
            i, j = crossing
            raise self.fail(
                where,
                f"the ring crosses itself: its edge from point {i} to {(i + 1) % len(points)} "
                f"crosses the one from point {j} to {(j + 1) % len(points)}",
            )
        return tuple(points)

    # -- sections --------------------------------------------------------------------------

    def codes(self, doc: Any) -> Codes:
        doc = self.mapping(doc, "the document", None)
        if "version" not in doc:
            raise self.fail(None, "field 'version' is missing (this shrinkfold reads version 1)")
        if doc["version"] != CODES_VERSION:
            raise self.fail(
                None,
                f"codes version {json.dumps(doc['version'])} is not supported "
                f"(this shrinkfold reads version {CODES_VERSION})",
            )
        self.known(
            doc,
            None,
            ("version", "units", "patch_size_mm", "film", "calibration", "outline", "patches"),
        )
        units = doc.get("units", "mm")
        if units != "mm":
            raise self.fail(None, f"units {json.dumps(units)}: codes files are in mm")
        L = self.number(doc, "patch_size_mm", None, positive=True)
        film = self.film(doc.get("film", {}))
        calibration = self.calibration(doc.get("calibration", "default"))
        outline = self.outline(doc["outline"]) if doc.get("outline") is not None else None
        raw_patches = doc.get("patches")
        if not isinstance(raw_patches, list):
            raise self.fail(None, "field 'patches' must be a list")
        patches = tuple(self.patch(p, i, L) for i, p in enumerate(raw_patches))
        if not patches and not outline:
            raise self.fail(None, "no patches and no outline: nothing to build")
        self.check_grid(L, patches, outline)
        return Codes(
            patch_size_mm=L,
            patches=patches,
            film=film,
            calibration=calibration,
            outline=outline,
        )

    def film(self, raw: Any) -> FilmSettings:
        obj = self.mapping(raw, "field 'film'", "film")
        self.known(obj, "film", ("thickness_mm", "resin_thickness_mm", "shrink_ratio"))
        ratio = None
        if obj.get("shrink_ratio") is not None:
            ratio = self.number(obj, "shrink_ratio", "film", positive=True)
            if ratio > 1:
                raise self.fail("film", f"field 'shrink_ratio' must be in (0, 1], got {ratio:g}")
        return FilmSettings(
            thickness_mm=self.number(obj, "thickness_mm", "film", positive=True, default=0.3),
            resin_thickness_mm=self.number(
                obj, "resin_thickness_mm", "film", positive=True, default=0.1
            ),
            shrink_ratio=ratio,
        )

    def calibration(self, raw: Any) -> CalibrationRef:
        if isinstance(raw, str):
            return CalibrationRef(name=raw)
        obj = self.mapping(raw, "field 'calibration'", "calibration")
        self.known(obj, "calibration", ("name", "sha256"))
        name = obj.get("name")
        sha = obj.get("sha256")
        if not isinstance(name, str) or not name:
            raise self.fail("calibration", "field 'name' must be a non-empty string")
        if sha is not None and not (isinstance(sha, str) and len(sha) == 64):
            raise self.fail("calibration", "field 'sha256' must be 64 hex digits")
        return CalibrationRef(name=name, sha256=sha)

    def outline(self, raw: Any) -> tuple[Piece, ...]:
        if not isinstance(raw, list) or not raw:
            raise self.fail("outline", "must be a non-empty list of pieces")
        pieces = []
        for i, item in enumerate(raw):
            where = f"outline piece {i}"
            obj = self.mapping(item, "a piece", where)
            self.known(obj, where, ("outer", "holes"))
            holes_raw = obj.get("holes", [])
            if not isinstance(holes_raw, list):
                raise self.fail(where, "field 'holes' must be a list of rings")
            pieces.append(
                Piece(
                    outer=self.ring(obj.get("outer"), f"{where} outer"),
                    holes=tuple(self.ring(h, f"{where} hole {j}") for j, h in enumerate(holes_raw)),
                )
            )
        return tuple(pieces)

    def patch(self, raw: Any, index: int, patch_size_mm: float) -> Patch:
        obj = self.mapping(raw, f"patch {index}", f"patch {index}")
        row = self.integer(obj, "row", f"patch {index}", 0)
        col = self.integer(obj, "col", f"patch {index}", 0)
        where = where_patch(row, col)
        self.known(obj, where, PATCH_FIELDS)
        center = obj.get("center_mm")
        if not (
            isinstance(center, list)
            and len(center) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in center)
            and all(math.isfinite(float(c)) for c in center)
        ):
            raise self.fail(where, f"field 'center_mm' must be [x, y] in mm, got {center!r}")
        ptype = cast(PatchType, self.choice(obj, "type", where, PATCH_TYPES))
        axis = self.number(obj, "axis_deg", where, default=0.0)
        phi = self.number(obj, "phi", where, default=0.0 if ptype == "flat" else None)
        if phi < 0:
            raise self.fail(where, f"field 'phi' must be >= 0, got {phi:g}")
        orientation = cast(
            Orientation,
            self.choice(obj, "orientation", where, ORIENTATIONS)
            if "orientation" in obj or ptype != "flat"
            else "flat",
        )
        clipped = obj.get("clipped", False)
        if not isinstance(clipped, bool):
            raise self.fail(where, f"field 'clipped' must be true or false, got {clipped!r}")
        label = obj.get("label")
        if label is not None and not isinstance(label, str):
            raise self.fail(where, "field 'label' must be a string")
        pattern = self.pattern(obj["pattern"], where) if obj.get("pattern") is not None else None
        patch = Patch(
            row=row,
            col=col,
            center_mm=(float(center[0]), float(center[1])),
            type=ptype,
            axis_deg=axis,
            phi=phi,
            orientation=orientation,
            clipped=clipped,
            pattern=pattern,
            label=label,
        )
        try:
            validate_patch(patch)
        except ValueError as exc:
            raise self.fail(where, str(exc)) from None
        if pattern is not None:  # after validate_patch: a kind on the wrong type is named first
            try:
                validate_pattern(pattern, patch_size_mm)
            except ValueError as exc:
                raise self.fail(f"{where} pattern", str(exc)) from None
        return patch

    def pattern(self, raw: Any, where: str | None) -> Pattern:
        obj = self.mapping(raw, "field 'pattern'", where)
        w = f"{where} pattern" if where else "pattern"
        kind = cast(PatternKind, self.choice(obj, "kind", w, PATTERN_KINDS))
        self.known(obj, w, PATTERN_FIELDS)
        params = obj.get("params", {})
        if not isinstance(params, dict):
            raise self.fail(w, "field 'params' must be an object")
        if kind == "none":
            return Pattern(params=params)
        for key, owner in FOREIGN_PATTERN_FIELDS.get(kind, {}).items():
            if obj.get(key) is not None:  # known, so not warned: it would be dropped unseen
                raise self.fail(
                    w, f"field '{key}' belongs to '{owner}' patterns, not to a '{kind}' pattern"
                )
        side = cast(Side, self.choice(obj, "side", w, SIDES))
        width = self.number(obj, "bar_width_mm", w, positive=True)
        if kind == "bars":
            count = self.integer(obj, "count", w, 1) if "count" in obj else 3
            length = (
                self.number(obj, "length_mm", w, positive=True)
                if obj.get("length_mm") is not None
                else None
            )
            return Pattern(kind, side, width, count=count, length_mm=length, params=params)
        if kind == "dots":
            if "count" in obj:
                raise self.fail(
                    w, "dots have no field 'count' (the islands per row are 'params.count')"
                )
            return Pattern(kind, side, width, params=params)
        if "count" in obj:
            raise self.fail(w, "a cross has no field 'count'")
        arm = (
            self.number(obj, "arm_length_mm", w, positive=True)
            if obj.get("arm_length_mm") is not None
            else None
        )
        return Pattern(kind, side, width, arm_length_mm=arm, params=params)

    def check_grid(
        self, L: float, patches: Sequence[Patch], outline: Sequence[Piece] | None
    ) -> None:
        seen: set[tuple[int, int]] = set()
        for p in patches:
            if p.key in seen:
                raise self.fail(p.where, "duplicate (row, col): each patch may appear once")
            seen.add(p.key)
        if (
            not outline
            and patches
            and (min(p.row for p in patches) != 0 or min(p.col for p in patches) != 0)
        ):
            raise self.fail(
                None,
                "without an outline the film is the union of the patch squares, so the lowest "
                "row and col must be 0 (the grid starts at the film's bounding-box corner)",
            )
        origin = grid_origin(L, patches, outline)
        for p in patches:
            expected = grid_center(origin, L, p.row, p.col)
            if max(
                abs(a - b) for a, b in zip(p.center_mm, expected, strict=True)
            ) > GRID_TOL_MM * max(1.0, L):
                raise self.fail(
                    p.where,
                    f"field 'center_mm' {list(p.center_mm)} is not the grid centre "
                    f"[{expected[0]:g}, {expected[1]:g}] (origin = outline bbox corner "
                    f"[{origin[0]:g}, {origin[1]:g}], patch size {L:g} mm)",
                )


def validate_patch(patch: Patch) -> None:
    """Check a patch's internal consistency (CONTRACT rules).

    Raises:
        ValueError: with a message naming the field (the caller adds file and patch).
    """
    if patch.type == "flat":
        if patch.phi != 0.0:
            raise ValueError(f"a flat patch carries phi 0.0, got {patch.phi:g}")
        if patch.orientation != "flat":
            raise ValueError(f"a flat patch has orientation 'flat', got '{patch.orientation}'")
        if patch.pattern is not None and patch.pattern.kind != "none":
            raise ValueError(f"a flat patch has no pattern, got kind '{patch.pattern.kind}'")
        return
    upper = 180.0 if patch.type == "one_axis" else 90.0
    if not 0.0 <= patch.axis_deg < upper:
        raise ValueError(
            f"field 'axis_deg' {patch.axis_deg:g} is outside [0, {upper:g}) for {patch.type}"
        )
    if patch.phi < FLAT_PHI:
        raise ValueError(
            f"field 'phi' {patch.phi:g} is below the flat threshold {FLAT_PHI} "
            f"for a {patch.type} patch (make it flat)"
        )
    if patch.orientation == "flat":
        raise ValueError(f"a {patch.type} patch needs orientation 'up' or 'down'")
    pattern = patch.pattern
    if pattern is None:
        return
    if pattern.kind not in KINDS_FOR_TYPE[patch.type]:
        raise ValueError(
            f"pattern kind '{pattern.kind}' does not fit a {patch.type} patch "
            f"(allowed: {', '.join(KINDS_FOR_TYPE[patch.type])})"
        )
    if pattern.kind != "none" and pattern.side != SIDE_FOR_ORIENTATION[patch.orientation]:
        raise ValueError(
            f"pattern side '{pattern.side}' disagrees with orientation '{patch.orientation}' "
            f"(a patch oriented '{patch.orientation}' has its resin on the "
            f"{SIDE_FOR_ORIENTATION[patch.orientation]})"
        )


def parse_codes(doc: Any, source: str = "codes") -> Codes:
    """Validate a decoded ``codes.json`` document into :class:`Codes`."""
    reader = _Reader(source)
    codes = reader.codes(doc)
    warn_unknown(reader.source, reader.unknown)
    return codes


def parse_pattern(obj: Any, source: str = "pattern", patch_size_mm: float | None = None) -> Pattern:
    """Validate one decoded pattern object (a patch's ``pattern`` in ``codes.json``).

    With ``patch_size_mm`` the family rules that need L are applied too (see
    :func:`validate_pattern`); whether the kind fits a patch type is the patch's rule.

    Raises:
        ShrinkfoldError: ``<source>: pattern: <message>`` naming the field.
    """
    reader = _Reader(source)
    pattern = reader.pattern(obj, None)
    warn_unknown(reader.source, reader.unknown)
    try:
        validate_pattern(pattern, patch_size_mm)
    except ValueError as exc:
        raise reader.fail("pattern", str(exc)) from None
    return pattern


def read_codes(path: Path | str) -> Codes:
    """Read and validate ``codes.json``.

    Raises:
        ShrinkfoldError: naming the file, the patch (row, col) and the field.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ShrinkfoldError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ShrinkfoldError(f"{path}: not a UTF-8 text file") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ShrinkfoldError(
            f"{path}: line {exc.lineno} column {exc.colno}: malformed JSON: {exc.msg}"
        ) from None
    return parse_codes(doc, str(path))


# ----------------------------------------------------------------------------------------------
# Writing


def _num(x: float) -> float:
    """Round to 1e-6 mm so files are stable and readable."""
    return round(float(x), 6)


def pattern_json(p: Pattern) -> dict[str, Any]:
    """The CONTRACT pattern object of ``p`` (as in ``codes.json``)."""
    out: dict[str, Any] = {"kind": p.kind}
    if p.kind != "none":
        out["side"] = p.side
        out["bar_width_mm"] = _num(cast(float, p.bar_width_mm))
    if p.kind == "bars":
        out["count"] = p.count
        if p.length_mm is not None:
            out["length_mm"] = _num(p.length_mm)
    if p.kind == "cross" and p.arm_length_mm is not None:
        out["arm_length_mm"] = _num(p.arm_length_mm)
    if p.params:  # floats at the file's 1e-6 mm resolution, like every other length
        out["params"] = {k: _param_json(v) for k, v in p.params.items()}
    return out


def _param_json(value: Any) -> Any:
    """A ``params`` value for the file: floats (also inside [du, dv]) at 1e-6 mm."""
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, list | tuple):
        return [_param_json(v) for v in value]
    return value


def codes_to_json(codes: Codes) -> dict[str, Any]:
    """The CONTRACT JSON object for ``codes``."""
    film: dict[str, Any] = {
        "thickness_mm": _num(codes.film.thickness_mm),
        "resin_thickness_mm": _num(codes.film.resin_thickness_mm),
    }
    if codes.film.shrink_ratio is not None:
        film["shrink_ratio"] = _num(codes.film.shrink_ratio)
    calibration: str | dict[str, Any] = (
        {"name": codes.calibration.name, "sha256": codes.calibration.sha256}
        if codes.calibration.sha256
        else codes.calibration.name
    )
    doc: dict[str, Any] = {
        "version": codes.version,
        "units": codes.units,
        "patch_size_mm": _num(codes.patch_size_mm),
        "film": film,
        "calibration": calibration,
    }
    if codes.outline is not None:
        doc["outline"] = [
            {
                "outer": [[_num(x), _num(y)] for x, y in piece.outer],
                "holes": [[[_num(x), _num(y)] for x, y in h] for h in piece.holes],
            }
            for piece in codes.outline
        ]
    patches = []
    for p in sorted(codes.patches, key=lambda q: q.key):
        item: dict[str, Any] = {
            "row": p.row,
            "col": p.col,
            "center_mm": [_num(p.center_mm[0]), _num(p.center_mm[1])],
            "type": p.type,
            "axis_deg": _num(p.axis_deg) % (90.0 if p.type == "dual_axis" else 180.0),
            "phi": _num(p.phi),
            "orientation": p.orientation,
            "clipped": p.clipped,
        }
        if p.pattern is not None:
            item["pattern"] = pattern_json(p.pattern)
        if p.label is not None:
            item["label"] = p.label
        patches.append(item)
    doc["patches"] = patches
    return doc


def dumps_codes(codes: Codes) -> str:
    """``codes.json`` text: one patch per line, so diffs of hand edits stay readable."""
    doc = codes_to_json(codes)
    patches = doc.pop("patches")
    head = json.dumps(doc, indent=1)[:-2]
    body = ",\n".join("  " + json.dumps(p) for p in patches)
    return f'{head},\n "patches": [\n{body}\n ]\n}}\n'


def write_codes(codes: Codes, path: Path | str) -> None:
    """Write ``codes.json`` atomically."""
    atomic_write_text(Path(path), dumps_codes(codes))

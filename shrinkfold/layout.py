"""Codes -> the 2D layout: film pieces and the resin polygons of each side.

The layout is the one source that CAD, the simulator and the masks read (``layout.json``). Polygon
work is done with manifold3d's ``CrossSection`` (Clipper2: exact integer booleans and offsets).

Pattern geometry (CONTRACT, docs/patterns.md): drawn in the patch's frame (origin at ``center_mm``,
u along the folding axis, v perpendicular), then clipped to the patch square and the film outline.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import manifold3d as mf
import numpy as np
from numpy.typing import NDArray

from shrinkfold.calibration import default_arm_length
from shrinkfold.codes import (
    OFFSET_PARAM,
    Codes,
    Patch,
    Pattern,
    Piece,
    dash_extent,
    dots_per_row,
    with_clamp,
)
from shrinkfold.errors import ShrinkfoldError, ShrinkfoldWarning, atomic_write_text
from shrinkfold.rules import (
    AREA_EPS_MM2,
    FEATURE_PROBE_MM,
    MIN_FEATURE_MM,
    PATTERN_CLEARANCE_MM,
)

LAYOUT_VERSION: Final = 1

Array2 = NDArray[np.float64]


@dataclass(frozen=True)
class Polygon:
    """A polygon with holes. ``outer``: (n, 2) float64 mm, counter-clockwise; holes clockwise."""

    outer: Array2
    holes: tuple[Array2, ...] = ()

    @property
    def area(self) -> float:
        return ring_area(self.outer) + sum(ring_area(h) for h in self.holes)

    def rings(self) -> list[Array2]:
        return [self.outer, *self.holes]


@dataclass(frozen=True)
class ResinRegion:
    """The resin of one patch on one side: its polygons (a patch's bars are several)."""

    patch: tuple[int, int]
    polygons: tuple[Polygon, ...]

    @property
    def area(self) -> float:
        return sum(p.area for p in self.polygons)


@dataclass(frozen=True)
class RegistrationHole:
    """A hole cut in the film to align the turned-over sheet (never resin). mm."""

    x: float
    y: float
    diameter_mm: float


@dataclass(frozen=True)
class Layout:
    """The flat part in the CONTRACT frame (mm): film pieces, resin per side, z ranges.

    Attributes:
        pieces: film pieces (outer CCW, holes CW).
        resin: ``{"top": [...], "bottom": [...]}`` regions, one per patterned patch.
        z: ``{"film": (0, t), "top": (t, t + r), "bottom": (-r, 0)}``.
        patch_size_mm: grid pitch L.
        origin: (x0, y0) grid origin.
    """

    pieces: tuple[Polygon, ...]
    resin: dict[str, tuple[ResinRegion, ...]]
    z: dict[str, tuple[float, float]]
    patch_size_mm: float
    origin: tuple[float, float]
    registration: tuple[RegistrationHole, ...] = field(default=())

    @property
    def film_area(self) -> float:
        """Area of the film as cut (registration holes removed), mm^2."""
        return sum(p.area for p in self.film_polygons())

    def film_polygons(self) -> tuple[Polygon, ...]:
        """The film as cut: the pieces minus the registration holes (48-gons), mm."""
        if not self.registration:
            return self.pieces
        holes = [Polygon(hole_ring(h.x, h.y, h.diameter_mm / 2)) for h in self.registration]
        return polygons_of(cross_section(self.pieces) - cross_section(holes))

    def resin_area(self, side: str) -> float:
        return sum(r.area for r in self.resin[side])

    def thickness(self, body: str) -> float:
        lo, hi = self.z[body]
        return hi - lo

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the film in mm."""
        pts = np.concatenate([p.outer for p in self.pieces])
        return (
            float(pts[:, 0].min()),
            float(pts[:, 1].min()),
            float(pts[:, 0].max()),
            float(pts[:, 1].max()),
        )


def field_overshoot(size_mm: tuple[float, float], field_mm: tuple[float, float]) -> str | None:
    """How far a part of ``size_mm`` (w, h) overshoots a projector field, in words: "4.50 mm
    too wide", "3.00 mm too tall" or both; None where it fits."""
    over = (size_mm[0] - field_mm[0], size_mm[1] - field_mm[1])
    words = [f"{o:.2f} mm too {w}" for o, w in zip(over, ("wide", "tall"), strict=True) if o > 1e-9]
    return " and ".join(words) or None


# ----------------------------------------------------------------------------------------------
# Polygon helpers on CrossSection


def ring_area(ring: Array2) -> float:
    """Signed shoelace area of an (n, 2) ring (positive = counter-clockwise), mm^2."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


#: Segments of a registration hole's polygon in the CAD and the simulation.
HOLE_SEGMENTS: Final = 48


def hole_ring(x: float, y: float, radius: float) -> Array2:
    """A counter-clockwise regular polygon of ``HOLE_SEGMENTS`` sides inscribed in a circle (mm)."""
    a = np.linspace(0.0, 2 * math.pi, HOLE_SEGMENTS, endpoint=False)
    return np.stack([x + radius * np.cos(a), y + radius * np.sin(a)], axis=1)


def cross_section(polygons: Iterable[Polygon]) -> mf.CrossSection:
    """Polygons -> one CrossSection (union; holes by orientation)."""
    rings = [np.ascontiguousarray(r, dtype=np.float64) for p in polygons for r in p.rings()]
    if not rings:
        return mf.CrossSection()
    return mf.CrossSection(rings, mf.FillRule.NonZero)


def polygons_of(cs: mf.CrossSection) -> tuple[Polygon, ...]:
    """CrossSection -> polygons with holes, outer CCW / holes CW, sorted for determinism."""
    out = []
    for part in cs.decompose():
        rings = [np.asarray(r, dtype=np.float64) for r in part.to_polygons()]
        rings = [r for r in rings if abs(ring_area(r)) > AREA_EPS_MM2]
        outers = [r for r in rings if ring_area(r) > 0]
        holes = [r for r in rings if ring_area(r) < 0]
        if not outers:  # a part whose rings were all below the area threshold
            continue
        if len(outers) != 1:  # decompose() gives connected parts: one outer ring each
            raise AssertionError(f"a connected cross-section with {len(outers)} outer rings")
        out.append(Polygon(_canonical(outers[0]), tuple(_canonical(h) for h in holes)))
    out.sort(
        key=lambda p: (round(float(p.outer[:, 1].min()), 6), round(float(p.outer[:, 0].min()), 6))
    )
    return tuple(out)


def _canonical(ring: Array2) -> Array2:
    """Start a ring at its lowest-leftmost vertex so equal shapes give equal arrays."""
    key = np.lexsort((ring[:, 0].round(9), ring[:, 1].round(9)))
    return np.roll(ring, -int(key[0]), axis=0)


def square(center: tuple[float, float], size: float) -> mf.CrossSection:
    """An axis-aligned square of side ``size`` centred at ``center`` (mm)."""
    return mf.CrossSection.square((size, size), center=True).translate(center)


def piece_polygon(piece: Piece) -> Polygon:
    """A codes outline piece as a polygon, re-oriented (outer CCW, holes CW)."""
    outer = np.asarray(piece.outer, dtype=np.float64)
    if ring_area(outer) < 0:
        outer = outer[::-1]
    holes = []
    for h in piece.holes:
        hole = np.asarray(h, dtype=np.float64)
        holes.append(hole[::-1] if ring_area(hole) > 0 else hole)
    return Polygon(outer, tuple(holes))


# ----------------------------------------------------------------------------------------------
# Pattern geometry


def _rect(u0: float, u1: float, v0: float, v1: float) -> Array2:
    return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)


#: Slack of the "wholly inside" tests of dashes, mm (a dash that just touches the limit stays).
_INSIDE_TOL_MM: Final = 1e-9


def pattern_local(pattern: Pattern, patch_size_mm: float, axis_deg: float = 0.0) -> list[Array2]:
    """The unclipped pattern rings in the patch frame (u along the axis, v across), mm.

    Each ring is a (4, 2) float64 counter-clockwise rectangle; the rings may overlap (the cross's
    arms), callers union them with the non-zero rule.

    Bars: ``count`` rectangles of width w centred at u = (i + 0.5)/count * L - L/2, running along
    v (perpendicular to the axis), ``length_mm`` long (default: beyond the square, so clipping
    makes them run through the whole patch). Dashed bars (``params.dash_mm``/``gap_mm``): each bar
    is cut into dashes of dash_mm centred at v = k * (dash_mm + gap_mm), k integer (a dash at the
    centre), keeping only the whole dashes that lie within the bar's :func:`dash_extent` (at
    most L - 1 mm: a 0.5 mm margin to the patch edge along the bar) and wholly inside the patch
    square (it matters at oblique axes): a dash is left out, never cut into a sliver.
    Lines (``params.line_pitch_mm`` p): one bar every p, at u = k p (k integer) before the
    shift, through the whole square; :func:`phase_lines` shifts them so that patches of the
    same axis and pitch continue each other's lines across their common edges.
    Cross: one arm along u, one along v. Dots: n x n square islands of edge w on a grid of
    ``params.pitch_mm`` centred on the patch (n from :func:`dots_per_row`), square to the patch
    (an isotropic array: its x/y grid does not turn with the axis, so it always fits the
    square).

    Every kind is then shifted by ``params.offset_mm`` [du, dv] (patch frame; :func:`
    place_on_film`); the dashes the shifted square holds are judged after the shift.

    Args:
        pattern: the pattern (its family parameters already validated).
        patch_size_mm: patch edge L.
        axis_deg: the patch's axis (deg from +x). Only dashed bars and dots use it: to test
            which dashes the patch square holds, and to keep the island grid square to the patch.
    """
    if pattern.kind == "none":
        return []
    du, dv = pattern.offset
    rings = _pattern_rings(pattern, patch_size_mm, axis_deg, (du, dv))
    if du == 0.0 and dv == 0.0:
        return rings
    return [r + np.array([du, dv]) for r in rings]


def _pattern_rings(
    pattern: Pattern, patch_size_mm: float, axis_deg: float, offset: tuple[float, float]
) -> list[Array2]:
    """:func:`pattern_local` before its shift (dashes are judged at ``offset``)."""
    L = patch_size_mm
    w = float(pattern.bar_width_mm or 0.0)
    if pattern.kind == "bars":
        pitch = pattern.line_pitch_mm
        if pitch is None:
            centres = [(i + 0.5) / pattern.count * L - L / 2 for i in range(pattern.count)]
        else:
            centres = _line_centres(pitch, w, L, axis_deg, offset[0])
        dashes = pattern.dashes
        if dashes is None:
            half = 0.5 * (pattern.length_mm if pattern.length_mm is not None else 2.0 * L)
            return [_rect(c - w / 2, c + w / 2, -half, half) for c in centres]
        return _dashed_bars(centres, w, dashes, dash_extent(pattern, L), L, axis_deg, offset)
    if pattern.kind == "cross":
        arm = pattern.arm_length_mm if pattern.arm_length_mm is not None else default_arm_length(L)
        return [_rect(-arm / 2, arm / 2, -w / 2, w / 2), _rect(-w / 2, w / 2, -arm / 2, arm / 2)]
    if pattern.kind == "dots":
        n = dots_per_row(pattern, L)
        offsets = (np.arange(n) - (n - 1) / 2) * float(pattern.pitch_mm or 0.0)
        squares = [
            _rect(x - w / 2, x + w / 2, y - w / 2, y + w / 2) for y in offsets for x in offsets
        ]
        if axis_deg == 0.0:
            return squares
        # frame_to_world turns the patch frame by the axis: turn the grid back so it ends square
        return frame_to_world(squares, (0.0, 0.0), -axis_deg)
    raise ShrinkfoldError(f"pattern kind {pattern.kind!r} has no geometry")


def grid_aligned(axis_deg: float) -> bool:
    """Whether an axis runs along the grid (within :data:`GRID_ALIGNED_DEG`): its lines then run
    along two of a patch's edges instead of crossing them."""
    a = math.radians(axis_deg)
    return min(abs(math.sin(a)), abs(math.cos(a))) <= math.sin(math.radians(GRID_ALIGNED_DEG))


def _line_centres(pitch: float, width: float, L: float, axis_deg: float, du: float) -> list[float]:
    """u of a lines pattern's bars before the shift ``du`` (patch frame, mm). Oblique: every
    line the square may hold. Along the grid, a line belongs to the patch its centre lies in
    (u + du in [-L/2, L/2)) and is moved inside by up to half its width, so that none is cut
    in two along a patch edge (two slivers) and none is drawn twice."""
    reach = math.ceil((L / math.sqrt(2.0) + width + abs(du)) / pitch)
    centres = [k * pitch for k in range(-reach, reach + 1)]
    if not grid_aligned(axis_deg):
        return centres
    half = L / 2 - width / 2
    return [min(max(c + du, -half), half) - du for c in centres if -L / 2 <= c + du < L / 2]


def _dashed_bars(
    centres: Sequence[float],
    width: float,
    dashes: tuple[float, float],
    extent: float,
    patch_size_mm: float,
    axis_deg: float,
    offset: tuple[float, float] = (0.0, 0.0),
) -> list[Array2]:
    """The whole dashes of bars at u = ``centres`` (patch frame, mm): see :func:`pattern_local`.
    The square test is made with the dashes shifted by ``offset``; they are returned unshifted."""
    dash, gap = dashes
    period = dash + gap
    limit = patch_size_mm / 2 + _INSIDE_TOL_MM
    a = math.radians(axis_deg)
    cos_a, sin_a = math.cos(a), math.sin(a)
    k_max = math.ceil(patch_size_mm / period)  # |v| of any kept dash is below L/sqrt(2)
    rings = []
    for c in centres:
        for k in range(-k_max, k_max + 1):
            v = k * period
            if abs(v) + dash / 2 > extent / 2 + _INSIDE_TOL_MM:
                continue
            ring = _rect(c - width / 2, c + width / 2, v - dash / 2, v + dash / 2)
            # wholly inside the patch square (world frame): a clipped dash could be a sliver
            u, v_ = ring[:, 0] + offset[0], ring[:, 1] + offset[1]
            x = u * cos_a - v_ * sin_a
            y = u * sin_a + v_ * cos_a
            if max(float(np.abs(x).max()), float(np.abs(y).max())) <= limit:
                rings.append(ring)
    return rings


def frame_to_world(
    rings: Sequence[Array2], center: tuple[float, float], axis_deg: float
) -> list[Array2]:
    """Rotate patch-frame rings by the axis angle and move them to the patch centre (mm, deg)."""
    a = math.radians(axis_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    c = np.asarray(center, dtype=np.float64)
    return [r @ rot.T + c for r in rings]


def patch_pattern(
    patch: Patch, patch_size_mm: float, clip: mf.CrossSection | None = None
) -> mf.CrossSection:
    """The resin of one patch in world coordinates, clipped to its square (and ``clip``).

    Where the film outline (``clip``) cuts the pattern into a sliver narrower than the 0.5 mm
    MIP-SL minimum, the sliver is dropped (a morphological opening by half the minimum): it
    would not print, and it carries no fold. Unclipped features are never altered (their width
    is judged by the checks).
    """
    if patch.pattern is None or patch.pattern.kind == "none":
        return mf.CrossSection()
    rings = frame_to_world(
        pattern_local(patch.pattern, patch_size_mm, patch.axis_deg), patch.center_mm, patch.axis_deg
    )
    cs = mf.CrossSection([np.ascontiguousarray(r) for r in rings], mf.FillRule.NonZero)
    if patch.pattern.line_pitch_mm is not None:  # the tips an oblique cut leaves are dropped
        return _clip_to_film(_clip_to_film(cs, _line_clip(patch, patch_size_mm)), clip)
    return _clip_to_film(cs ^ square(patch.center_mm, patch_size_mm), clip)


def _line_clip(patch: Patch, patch_size_mm: float) -> mf.CrossSection:
    """Where a lines pattern is kept: its patch square less :data:`LINE_END_MM` on every edge
    its lines cross (all four at an oblique axis; the two across them along the grid), so that
    a line and its continuation in the neighbour stay 0.6 mm apart (two printable bodies the
    0.5 mm rules accept, whatever the angle the line crosses the edge at)."""
    L, e = patch_size_mm, LINE_END_MM
    if not grid_aligned(patch.axis_deg):
        return square(patch.center_mm, L - 2.0 * e)
    ring = frame_to_world([_rect(-L / 2, L / 2, -L / 2 + e, L / 2 - e)], patch.center_mm,
                          patch.axis_deg)[0]  # fmt: skip
    return mf.CrossSection([np.ascontiguousarray(ring)], mf.FillRule.NonZero)


def _clip_to_film(cs: mf.CrossSection, clip: mf.CrossSection | None) -> mf.CrossSection:
    """``cs`` clipped to ``clip`` (None: as it is), the slivers the clip makes dropped."""
    if clip is None:
        return cs
    clipped = cs ^ clip
    if abs(clipped.area() - cs.area()) > AREA_EPS_MM2 and _has_sliver(clipped):
        clipped = _drop_slivers(clipped)
    return clipped


def patch_clamp(
    patch: Patch, patch_size_mm: float, clip: mf.CrossSection | None = None
) -> mf.CrossSection:
    """The two-sided clamp square of one patch (``params.clamp_mm``) in world coordinates,
    clipped to the film like the pattern; empty without one. The same shape goes on both sides.
    """
    edge = patch.pattern.clamp_mm if patch.pattern is not None else None
    if not edge:
        return mf.CrossSection()
    h = edge / 2
    ring = frame_to_world([_rect(-h, h, -h, h)], patch.center_mm, patch.axis_deg)[0]
    return _clip_to_film(mf.CrossSection([np.ascontiguousarray(ring)], mf.FillRule.NonZero), clip)


def _has_sliver(cs: mf.CrossSection) -> bool:
    """Whether a component of ``cs`` vanishes under the 0.5 mm rule's inward probe."""
    probe = FEATURE_PROBE_MM
    return any(part.offset(-probe, mf.JoinType.Miter, 2.0).is_empty() for part in cs.decompose())


def _drop_slivers(cs: mf.CrossSection) -> mf.CrossSection:
    """``cs`` without the parts narrower than the printable minimum (opening by its half),
    kept exact where wide enough: the opened shape only selects, the original is kept."""
    opened = cs.offset(-FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0).offset(
        FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0
    )
    kept = opened ^ cs
    # a tip cut at an acute angle may leave a sub-probe remnant: open once more, conservatively
    if _has_sliver(kept):
        kept = (
            kept.offset(-FEATURE_PROBE_MM - 1e-3, mf.JoinType.Square).offset(
                FEATURE_PROBE_MM + 1e-3, mf.JoinType.Square
            )
            ^ cs
        )
    return kept


# ----------------------------------------------------------------------------------------------
# Codes -> layout


#: Lines stop this far inside their patch square (mm): see :func:`_line_clip`.
LINE_END_MM: Final = 0.3
#: An axis this close to the grid's (deg) runs lines along patch edges: :func:`grid_aligned`.
GRID_ALIGNED_DEG: Final = 0.5
#: Shifts tried by :func:`place_on_film`: fractions of the way from the patch centre to the
#: centroid of the film the outline keeps of the patch.
PLACEMENT_STEPS: Final = (0.25, 0.5, 0.75, 1.0)
#: A clipped patch's pattern is moved when the outline takes more than this share of it.
PLACEMENT_MIN_LOSS: Final = 0.1


def film_section(codes: Codes) -> mf.CrossSection:
    """The film as one CrossSection: the outline's pieces, else the union of the squares."""
    L = codes.patch_size_mm
    if codes.outline:
        return cross_section(piece_polygon(p) for p in codes.outline)
    return mf.CrossSection.batch_boolean(
        [square(p.center_mm, L) for p in codes.patches], mf.OpType.Add
    )


def _centroid(cs: mf.CrossSection) -> Array2:
    """Area centroid (2,) of a CrossSection, mm (holes subtract: signed shoelace sums)."""
    area = 0.0
    moment = np.zeros(2)
    for ring in cs.to_polygons():
        r = np.asarray(ring, dtype=np.float64)
        q = np.roll(r, -1, axis=0)
        cross = r[:, 0] * q[:, 1] - q[:, 0] * r[:, 1]
        area += 0.5 * float(cross.sum())
        moment += ((r + q) * cross[:, None]).sum(axis=0) / 6.0
    return moment / area


#: Steps (mm) a clamp edge may move, either way, to keep clear of the pattern on its side.
CLAMP_FIT_STEP_MM: Final = 0.1
CLAMP_FIT_REACH_MM: Final = 3.0


def _clamp_clears(patch: Patch, L: float, film: mf.CrossSection) -> bool:
    """Whether the clamp and the pattern on its side keep the checks' 0.5 mm rules: growing
    by just under 0.25 mm merges no components (gaps), shrinking by as much splits none and
    removes none (a feature that touches the square's edge by a narrow neck)."""
    union = patch_pattern(patch, L, film) + patch_clamp(patch, L, film)
    if union.is_empty():
        return True
    parts = union.decompose()
    grown = union.offset(FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
    if len(grown.decompose()) != len(parts):
        return False
    for part in parts:
        shrunk = part.offset(-FEATURE_PROBE_MM, mf.JoinType.Miter, 2.0)
        if shrunk.is_empty() or len(shrunk.decompose()) != 1:
            return False
    return True


def attach_clamps(codes: Codes, edges: Mapping[tuple[int, int], float]) -> Codes:
    """``codes`` with the two-sided clamp ``edges[key]`` (mm) joined to each patch's pattern.

    An edge that would leave a gap under 0.5 mm to the pattern on the same side (a bar just
    outside the square) moves by the nearest step of :data:`CLAMP_FIT_STEP_MM` that clears it,
    at most :data:`CLAMP_FIT_REACH_MM` and within [0.5 mm, L - 1 mm]; where none does, the patch
    gets no clamp. Patches not in ``edges`` keep their pattern (and any clamp it has).
    """
    L = codes.patch_size_mm
    film = film_section(codes)
    top = L - PATTERN_CLEARANCE_MM
    out: list[Patch] = []
    for patch in codes.patches:
        edge = edges.get(patch.key)
        if edge is None:
            out.append(patch)
            continue
        base = patch.pattern or Pattern()
        steps = round(CLAMP_FIT_REACH_MM / CLAMP_FIT_STEP_MM)
        trials = [edge] + [
            edge + sign * k * CLAMP_FIT_STEP_MM for k in range(1, steps + 1) for sign in (-1, 1)
        ]
        chosen = replace(patch, pattern=with_clamp(base, None))
        for e in trials:
            if MIN_FEATURE_MM - 1e-9 <= e <= top + 1e-9:
                trial = replace(patch, pattern=with_clamp(base, round(e, 3)))
                if _clamp_clears(trial, L, film):
                    chosen = trial
                    break
        out.append(chosen)
    return codes.with_patches(out)


def place_on_film(codes: Codes, keys: Iterable[tuple[int, int]] | None = None) -> Codes:
    """Move the patterns of clipped patches onto the film the outline keeps (issue 7).

    CONTRACT draws a pattern about the full square's centre; where the outline takes more than
    PLACEMENT_MIN_LOSS of it (a short bar centred on a patch the outline only grazes can fall
    off the film altogether), the pattern is shifted toward the centroid of the kept film, by
    the first of PLACEMENT_STEPS that puts it wholly on the film (the outline then cuts
    nothing: no sliver, no narrow tip) and keeps it PATTERN_CLEARANCE_MM / 2 inside the square
    (neighbouring patterns would fuse; so full-length bars never move). The shift is written
    as ``params.offset_mm``; where no step does, the pattern stays. Patterns that already
    give an offset are kept.

    Args:
        codes: resolved codes (every patch has its pattern).
        keys: the (row, col) of the patches that may move (default: all), e.g. only those whose
            pattern the codes stage chose, so explicit patterns stay as written.
    """
    movable = None if keys is None else set(keys)
    L = codes.patch_size_mm
    film: mf.CrossSection | None = None
    out: list[Patch] = []
    for patch in codes.patches:
        pattern = patch.pattern
        if (
            not patch.clipped
            or pattern is None
            or pattern.kind == "none"
            or OFFSET_PARAM in pattern.params
            or (movable is not None and patch.key not in movable)
        ):
            out.append(patch)
            continue
        if film is None:
            film = film_section(codes)
        whole = patch_pattern(patch, L).area()
        kept = patch_pattern(patch, L, film).area()
        if whole <= AREA_EPS_MM2 or kept >= (1.0 - PLACEMENT_MIN_LOSS) * whole:
            out.append(patch)
            continue
        held = square(patch.center_mm, L) ^ film
        if held.area() <= AREA_EPS_MM2:
            out.append(patch)
            continue
        a = math.radians(patch.axis_deg)
        d = _centroid(held) - np.asarray(patch.center_mm)
        shift = np.array(
            [d[0] * math.cos(a) + d[1] * math.sin(a), -d[0] * math.sin(a) + d[1] * math.cos(a)]
        )
        inset = square(patch.center_mm, L - PATTERN_CLEARANCE_MM)
        best = patch
        for f in PLACEMENT_STEPS:
            du, dv = (round(float(v), 6) for v in f * shift)
            params = {**pattern.params, OFFSET_PARAM: [du, dv]}
            moved = replace(patch, pattern=replace(pattern, params=params))
            resin = patch_pattern(moved, L)
            # wholly on the kept film (the outline cuts nothing, so no sliver or narrow tip)
            # and clear of the square's edge (it would fuse with the neighbour's pattern)
            if (resin - inset).area() <= AREA_EPS_MM2 and (resin - film).area() <= AREA_EPS_MM2:
                best = moved
                break
        out.append(best)
    return codes.with_patches(out)


def line_phase(along_mm: float, pitch_mm: float) -> float:
    """The shift du (mm, in [-p/2, p/2)) of the lines of a patch whose centre lies ``along_mm``
    along the axis from the reference point: the lines then pass through that point every p."""
    return -(((along_mm + pitch_mm / 2) % pitch_mm) - pitch_mm / 2)


def patch_line_phase(patch: Patch, patch_size_mm: float, pitch_mm: float) -> float:
    """:func:`line_phase` from the centre of patch (0, 0), which lies a whole number of patches
    from every patch's centre: the same lines for every patch of one axis and pitch, so they
    run on across the patch edges (at axis 0 and p = L, one through every patch's centre)."""
    a = math.radians(patch.axis_deg)
    along = (patch.col * math.cos(a) + patch.row * math.sin(a)) * patch_size_mm
    return line_phase(along, pitch_mm)


def phase_lines(codes: Codes, keys: Iterable[tuple[int, int]] | None = None) -> Codes:
    """Shift every lines pattern (``params.line_pitch_mm``) by its :func:`line_phase`, written
    as ``params.offset_mm`` [du, 0]. A bar that ends at a patch edge while its neighbour's goes
    on leaves a stretch of bare film there that bends as little as bare film does; the
    continued lines bend the whole part alike (docs/patterns.md, "Lines").

    Args:
        codes: resolved codes.
        keys: the (row, col) of the patches that may move (default: all), e.g. only those whose
            pattern the codes stage chose, so explicit patterns stay as written.
    """
    movable = None if keys is None else set(keys)
    out = []
    for patch in codes.patches:
        pattern = patch.pattern
        pitch = pattern.line_pitch_mm if pattern is not None else None
        if pattern is None or pitch is None or (movable is not None and patch.key not in movable):
            out.append(patch)
            continue
        du = round(patch_line_phase(patch, codes.patch_size_mm, pitch), 6)
        params = {**pattern.params, OFFSET_PARAM: [du, 0.0]}
        out.append(replace(patch, pattern=replace(pattern, params=params)))
    return codes.with_patches(out)


def layout_from_codes(codes: Codes) -> Layout:
    """Build the 2D layout of a resolved codes set (every patch has its pattern).

    The film is the outline's pieces or, without an outline, the union of the patch squares.
    """
    L = codes.patch_size_mm
    film = film_section(codes)
    pieces = polygons_of(film)
    if not pieces:
        raise ShrinkfoldError("codes: the film outline is empty")
    resin: dict[str, list[ResinRegion]] = {"top": [], "bottom": []}
    for patch in sorted(codes.patches, key=lambda q: q.key):
        if patch.pattern is None:
            continue
        clamp = patch_clamp(patch, L, film)
        drawn = patch_pattern(patch, L, film)
        for side in ("bottom", "top"):
            cs = clamp + drawn if side == (patch.pattern.side or "top") else clamp
            polys = polygons_of(cs)
            if polys:
                resin[side].append(ResinRegion(patch.key, polys))
    t, r = codes.film.thickness_mm, codes.film.resin_thickness_mm
    return Layout(
        pieces=pieces,
        resin={k: tuple(v) for k, v in resin.items()},
        z={"film": (0.0, t), "top": (t, t + r), "bottom": (-r, 0.0)},
        patch_size_mm=L,
        origin=codes.origin(),
    )


def film_areas(codes: Codes) -> dict[tuple[int, int], float]:
    """The film's area in each patch's square, mm^2 (L^2 where there is no outline)."""
    L = codes.patch_size_mm
    if not codes.outline:
        return {p.key: L * L for p in codes.patches}
    film = cross_section(piece_polygon(p) for p in codes.outline)
    return {p.key: (square(p.center_mm, L) ^ film).area() for p in codes.patches}


def is_clipped(film_area_mm2: float, patch_size_mm: float) -> bool:
    """Whether a patch whose square holds this much film is cut by the outline."""
    return film_area_mm2 < patch_size_mm * patch_size_mm - AREA_EPS_MM2


def with_outline_clipping(codes: Codes, source: str, warn: bool = True) -> Codes:
    """``codes`` with every patch's ``clipped`` flag as the outline makes it, and (``warn``) one
    warning where a flag as written said otherwise: the flag picks the patches whose fold is
    read and how their pattern is placed, so a wrong one gives wrong metrics, never an error.
    Without an outline the film is the union of the squares, and no patch is clipped. A design
    script's patches leave the flag at its default, so there it is taken silently."""
    areas = film_areas(codes)
    L = codes.patch_size_mm
    wrong = [p for p in codes.patches if p.clipped != is_clipped(areas[p.key], L)]
    if not wrong:
        return codes
    flipped = {p.key for p in wrong}
    fixed = codes.with_patches(
        replace(p, clipped=not p.clipped) if p.key in flipped else p for p in codes.patches
    )
    if not warn:
        return fixed

    def found(p: Patch) -> str:
        if p.clipped:
            return "its square is all film"
        return f"{L * L - areas[p.key]:.3g} mm^2 of its square is not film"

    shown = ", ".join(
        f"({p.row}, {p.col}) says {str(p.clipped).lower()}, {found(p)}" for p in wrong[:3]
    )
    more = f" and {len(wrong) - 3} more" if len(wrong) > 3 else ""
    warnings.warn(
        f"{source}: 'clipped' disagrees with the outline at patch {shown}{more}: "
        f"taken from the outline",
        ShrinkfoldWarning,
        stacklevel=2,
    )
    return fixed


# ----------------------------------------------------------------------------------------------
# layout.json


def _ring_json(ring: Array2) -> list[list[float]]:
    return [[round(float(x), 6), round(float(y), 6)] for x, y in ring]


def _poly_json(p: Polygon) -> dict[str, Any]:
    return {"outer": _ring_json(p.outer), "holes": [_ring_json(h) for h in p.holes]}


def layout_to_json(layout: Layout) -> dict[str, Any]:
    """The CONTRACT ``layout.json`` object (a region of several polygons: one entry each)."""
    return {
        "version": LAYOUT_VERSION,
        "units": "mm",
        "patch_size_mm": layout.patch_size_mm,
        "origin": list(layout.origin),
        "z": {k: list(v) for k, v in layout.z.items()},
        "pieces": [_poly_json(p) for p in layout.pieces],
        "resin": {
            side: [
                {"patch": list(region.patch), **_poly_json(poly)}
                for region in regions
                for poly in region.polygons
            ]
            for side, regions in layout.resin.items()
        },
        "registration": [
            {"x": h.x, "y": h.y, "diameter_mm": h.diameter_mm} for h in layout.registration
        ],
    }


def layout_from_json(doc: dict[str, Any], source: str = "layout.json") -> Layout:
    """Read back ``layout.json`` (as written by :func:`layout_to_json`)."""
    try:
        if doc.get("version") != LAYOUT_VERSION:
            raise ShrinkfoldError(f"{source}: layout version {doc.get('version')!r} not supported")

        def ring(value: Any, where: str) -> Array2:
            try:
                points = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ShrinkfoldError(
                    f"{source}: {where}: a point is not two numbers ({json.dumps(value)[:60]})"
                ) from None
            if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
                raise ShrinkfoldError(f"{source}: {where}: a ring needs 3 or more [x, y] points")
            if not np.all(np.isfinite(points)):
                raise ShrinkfoldError(f"{source}: {where}: a point is not finite")
            return points

        def poly(obj: dict[str, Any], where: str) -> Polygon:
            holes = obj.get("holes", [])
            return Polygon(
                ring(obj["outer"], f"{where}.outer"),
                tuple(ring(h, f"{where}.holes[{k}]") for k, h in enumerate(holes)),
            )

        resin: dict[str, tuple[ResinRegion, ...]] = {}
        for side in ("top", "bottom"):
            grouped: dict[tuple[int, int], list[Polygon]] = {}
            for i, item in enumerate(doc["resin"][side]):
                grouped.setdefault((int(item["patch"][0]), int(item["patch"][1])), []).append(
                    poly(item, f"resin.{side}[{i}]")
                )
            resin[side] = tuple(ResinRegion(k, tuple(v)) for k, v in grouped.items())
        z = {k: (float(v[0]), float(v[1])) for k, v in doc["z"].items()}
        for name, (low, high) in z.items():
            if not (math.isfinite(low) and math.isfinite(high) and high > low):
                raise ShrinkfoldError(
                    f"{source}: z.{name} [{low:g}, {high:g}]: its top must lie above its bottom"
                )
        return Layout(
            pieces=tuple(poly(p, f"pieces[{i}]") for i, p in enumerate(doc["pieces"])),
            resin=resin,
            z=z,
            patch_size_mm=float(doc["patch_size_mm"]),
            origin=(float(doc["origin"][0]), float(doc["origin"][1])),
            registration=tuple(
                RegistrationHole(float(h["x"]), float(h["y"]), float(h["diameter_mm"]))
                for h in doc.get("registration", [])
            ),
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ShrinkfoldError(f"{source}: malformed layout: {exc!r}") from None


def write_layout(layout: Layout, path: Path) -> None:
    atomic_write_text(path, json.dumps(layout_to_json(layout), indent=1) + "\n")


#: How far (mm) resin read back from ``layout.json`` may lie past its film: the file's points
#: are rounded to 1e-6 mm, which moves a shared edge by that much (100 x margin).
READ_BACK_SLACK_MM: Final = 1e-4


def resin_off_film(
    layout: Layout, slack_mm: float = 0.0
) -> list[tuple[str, tuple[int, int], float]]:
    """(side, patch, mm^2) of every resin region with more than a rounding's area off the film
    (grown by ``slack_mm``)."""
    film = cross_section(layout.pieces)
    if slack_mm > 0:
        film = film.offset(slack_mm, mf.JoinType.Miter, 2.0)
    out = []
    for side, regions in layout.resin.items():
        for region in regions:
            outside = (cross_section(region.polygons) - film).area()
            if outside > AREA_EPS_MM2:
                out.append((side, region.patch, float(outside)))
    return out


def read_layout(path: Path) -> Layout:
    """A build folder's ``layout.json``, refused where its resin lies off its film. A build
    never writes that unless ``--allow-failed-checks`` let its ``resin_inside_film`` check fail
    (its ``check.json`` beside the layout says so): otherwise it was edited by hand, and no
    later stage should print or fold it."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ShrinkfoldError(f"{path}: cannot read layout: {exc}") from None
    layout = layout_from_json(doc, str(path))
    off = resin_off_film(layout, READ_BACK_SLACK_MM)
    if off and not _allowed_off_film(path.parent / "check.json"):
        side, (row, col), area = off[0]
        more = f" (and {len(off) - 1} more regions)" if len(off) > 1 else ""
        raise ShrinkfoldError(
            f"{path}: {area:.3g} mm^2 of patch ({row}, {col})'s {side} resin lies off the "
            f"film{more}; a build keeps its resin on the film: was the file edited by hand?"
        )
    return layout


def _allowed_off_film(check_json: Path) -> bool:
    """Whether the build's check.json records a failed ``resin_inside_film`` (the build was run
    with ``--allow-failed-checks``)."""
    try:
        checks = json.loads(check_json.read_text(encoding="utf-8")).get("checks", [])
        return any(c.get("name") == "resin_inside_film" and not c.get("ok") for c in checks)
    except (OSError, ValueError, AttributeError, TypeError):
        return False

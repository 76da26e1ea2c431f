"""The chain target surface -> flat film -> codes, and the shrink compensation.

1. load (:mod:`.loaders`) and validate (:mod:`.validate`) the target, in mm;
2. flatten it (:mod:`.flatten`): an isometric-as-possible image ``uv`` at the target's size
   (for a clamped dome, the one within the clamps' reach), rigidly aligned with the target's xy
   projection;
3. shrink compensation: the film shrinks by R when heated, so the **cut film** is the flat image
   scaled by 1/R (1/(R g) with metric control's clamps, :mod:`.metric`) about ``c``, the
   area-weighted centroid of the target's xy projection
   (``cut = c + (uv - c) / R``). Everything downstream (outline, patch grid, L, layout) is in
   cut-film coordinates; only the scale about ``c`` separates them from the target's projection.
   R is ``film.shrink_ratio`` when the design or codes set it, else the calibration's. The
   closed loop may also stretch the cut along one direction (``cut_stretch``: ``cut = c + S (uv
   - c) / R``, S = I + (f - 1) a a^T; sim/optimize.py ``axial_stretch``).
4. the patch grid of size L on the cut film (CONTRACT), each patch read by :mod:`.measure`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shrinkfold.calibration import Calibration, load_calibration
from shrinkfold.clamp import ClampCurve
from shrinkfold.codes import Codes, FilmSettings, Patch, Piece, grid_center
from shrinkfold.errors import ShrinkfoldError, where_patch
from shrinkfold.rings import ring_crossing
from shrinkfold.rules import AREA_EPS_MM2
from shrinkfold.surface import state
from shrinkfold.surface.flatten import Flattening, flatten, flatten_within
from shrinkfold.surface.measure import PatchReading, Sampler, read_patch, stretch_matrix
from shrinkfold.surface.mesh import TriSurface, vertex_areas, vertex_normals
from shrinkfold.surface.metric import (
    MetricPlan,
    clampable,
    patch_clamps,
    patch_scales,
    plan_metric,
)


@dataclass(frozen=True)
class SaddleNote:
    """A patch of negative Gaussian curvature coded by its dominant one-axis fold."""

    patch: tuple[int, int]
    error_mm: float
    phi: float


@dataclass
class SurfaceMap:
    """Everything the mapping produced (what ``build`` writes besides the codes).

    Attributes:
        name: design name.
        codes: the codes (patterns not yet assigned).
        surface: the validated target (mm), the frame of ``target.ply``.
        flat: the flattening at target size the cut was made from: ARAP, or with clamps the
            flattening within their reach (``flat.scale_band`` > 1, :func:`.flatten_within`).
        cut_uv: (n, 2) float64 the cut-film position of every target vertex (mm).
        center: (2,) the fixed point of the shrink compensation (mm).
        shrink_ratio: R used.
        cut_stretch: (f, axis_deg) the cut was also stretched by along that direction, or
            None (the closed loop's second cut, sim/optimize.py ``axial_stretch``).
        readings: per patch (row, col) what the rule read.
        saddles: patches coded by their dominant axis only.
        seconds: time from the validated surface to the codes.
        metric: the metric-control plan (:mod:`.metric`) the layout used; None when off, without
            a clamp table, or when no patch was clamped.
        clamps: the two-sided clamp edge (mm) of each patch that has one.
        unclamped: with metric control turned off (``--no-clamps``) on a target it would have
            clamped, a dome: the plan it would have followed (what the patches need).
        fallbacks: the cuts metric control tried before the one kept and why each was
            abandoned, one line each (``"<cut>: <reason>"``), in the order tried; empty when
            the first cut was kept, and when every clamped cut was dropped only because no
            patch got a clamp (a cylinder, a saddle, a dome too small to clamp: metric control
            found nothing to clamp, the plain cut is its choice).
    """

    name: str
    codes: Codes
    surface: TriSurface
    flat: Flattening
    cut_uv: NDArray[np.float64]
    center: NDArray[np.float64]
    shrink_ratio: float
    readings: dict[tuple[int, int], PatchReading] = field(default_factory=dict)
    saddles: list[SaddleNote] = field(default_factory=list)
    seconds: float = 0.0
    metric: MetricPlan | None = None
    clamps: dict[tuple[int, int], float] = field(default_factory=dict)
    unclamped: MetricPlan | None = None
    cut_stretch: tuple[float, float] | None = None
    fallbacks: tuple[str, ...] = ()

    @property
    def kept_cut(self) -> str:
        """Which of the cuts :func:`map_surface` tries was kept (WITHIN_REACH_CUT, ...)."""
        if not self.clamps:
            return PLAIN_ARAP_CUT
        return WITHIN_REACH_CUT if self.flat.scale_band > 1.0 else CLAMPED_ARAP_CUT

    @property
    def gain(self) -> float:
        """g, the cut film's extra factor (cut = flat / (R g)); 1 without clamps."""
        return self.metric.gain if self.metric is not None else 1.0


def current() -> SurfaceMap | None:
    """The mapping made for the current source (None for a codes-only source)."""
    m: SurfaceMap | None = state.current()
    return m


def _outline(cut_uv: NDArray[np.float64], loop: NDArray[np.int64]) -> Piece:
    ring = cut_uv[loop]
    x, y = ring[:, 0], ring[:, 1]
    if float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum()) < 0:
        ring = ring[::-1]
    return Piece(outer=tuple((float(a), float(b)) for a, b in ring))


def _grid(
    piece: Piece, L: float
) -> tuple[tuple[float, float], list[tuple[int, int, bool, NDArray[np.float64]]]]:
    """Grid origin and the patches touching the film: (row, col, clipped, sample centre)."""
    from shrinkfold.layout import cross_section, is_clipped, piece_polygon, square

    film = cross_section([piece_polygon(piece)])
    ring = np.asarray(piece.outer)
    x0, y0 = ring.min(axis=0)
    x1, y1 = ring.max(axis=0)
    cols = max(1, math.ceil((x1 - x0) / L - 1e-9))
    rows = max(1, math.ceil((y1 - y0) / L - 1e-9))
    out = []
    for r in range(rows):
        for c in range(cols):
            center = grid_center((float(x0), float(y0)), L, r, c)
            part = square(center, L) ^ film
            area = part.area()
            if area <= AREA_EPS_MM2:
                continue
            clipped = is_clipped(area, L)
            sample = np.asarray(center)
            if clipped:
                pts = np.concatenate([np.asarray(p) for p in part.to_polygons()])
                sample = pts.mean(axis=0) if len(pts) else sample
            out.append((r, c, clipped, sample))
    return (float(x0), float(y0)), out


#: Longest reason :func:`map_surface` records for an abandoned cut (characters).
FALLBACK_REASON_CHARS = 240


def _one_line(message: str, limit: int = FALLBACK_REASON_CHARS) -> str:
    """``message`` on one line (whitespace runs collapsed), cut to ``limit`` characters."""
    text = " ".join(message.split())
    return text if len(text) <= limit else text[: limit - 3].rstrip() + "..."


def _fit_clamps(
    plan: MetricPlan, codes: Codes, cut_centroids: NDArray[np.float64], curve: ClampCurve
) -> tuple[MetricPlan, dict[tuple[int, int], float]]:
    """The clamp edge (mm) per patch of ``codes`` under ``plan``, and the plan with the
    patches' range of scale where any patch is clamped (``cut_centroids``: the target
    triangles' (m, 2) on the cut film, mm)."""
    L = codes.patch_size_mm
    scales = patch_scales(plan, codes.patches, L, cut_centroids)
    clamps = patch_clamps(plan, codes.patches, L, scales, curve)
    if clamps:
        plan = replace(plan, patch_need=max(scales.values()) / min(scales.values()))
    return plan, clamps


#: How :attr:`SurfaceMap.fallbacks` names the cuts :func:`map_surface` tries, in order.
WITHIN_REACH_CUT = "the cut within the clamps' reach"
CLAMPED_ARAP_CUT = "the clamped ARAP cut"
PLAIN_ARAP_CUT = "the plain ARAP cut"
#: The reason recorded for a clamped cut abandoned because :func:`_fit_clamps` clamped nothing.
NO_CLAMP_REASON = "no patch got a clamp"


def map_surface(
    surface: TriSurface,
    *,
    name: str,
    patch_size_mm: float = 10.0,
    film: FilmSettings | None = None,
    calibration: Calibration | None = None,
    record: bool = True,
    units: str | None = None,
    metric: bool | None = None,
    cut_stretch: tuple[float, float] | None = None,
    within_reach: bool = True,
) -> SurfaceMap:
    """Map a (raw) target surface in mm to codes.

    With metric control the cut within the clamps' reach is tried first, then the clamped ARAP
    cut, then the plain ARAP cut; the ones abandoned, and why, are in the result's
    ``fallbacks``.

    Args:
        surface: the target (validated here).
        name: design name.
        patch_size_mm: L on the cut film (mm).
        film: thicknesses and optional shrink ratio (default FilmSettings()).
        calibration: unscaled calibration (default: the shipped one).
        record: remember the result as the current build's mapping.
        units: the units the file was read in (for the "is the file in metres?" hint).
        metric: clamp the patches a doubly curved target needs to shrink less (:mod:`.metric`;
            needs the calibration's ``[clamp]`` table); None: as the build says
            (``--no-clamps`` turns it off).
        cut_stretch: (f, axis_deg): the cut film also f times longer along that direction of
            the cut (the closed loop's compensation of a one-axis part's shrink along its
            axis, sim/optimize.py); None: the flat image scaled by 1 / R alone.
        within_reach: with metric control, cut the film from the flattening within the clamps'
            reach (:func:`.flatten.flatten_within`); False: from the ARAP one (the closed
            loop's second cut of a dome).

    Raises:
        ShrinkfoldError: invalid surface, flattening beyond tolerance, patch larger than the
            part, phi beyond the calibration (how many, the worst, the largest L that works).
    """
    from shrinkfold.surface.validate import boundary_loop, validate_surface

    film = film or FilmSettings()
    calibration = calibration or load_calibration(state.calibration_spec())
    surface = validate_surface(surface, units or state.units())
    started = time.monotonic()
    flat = flatten(surface)
    R = film.shrink_ratio if film.shrink_ratio is not None else calibration.shrink_ratio
    V, F = surface.vertices, surface.faces
    w = vertex_areas(V, F)
    center = (V[:, :2] * w[:, None]).sum(0) / w.sum()
    if metric is None:
        metric = state.clamps()
    curve = None if calibration.clamp is None else calibration.clamp.for_patch_size(patch_size_mm)
    plan = None if curve is None else plan_metric(V, F, flat.uv, curve)
    clamps: dict[tuple[int, int], float] = {}
    normals = vertex_normals(V, F)
    # with metric control the cut is the flattening within the clamps' reach (flatten_within)
    # scaled by 1 / (R g): tried first, kept if any patch is clamped (else the ARAP one over
    # R g, then the plain ARAP flattening over R, unchanged for developable targets). Each cut
    # abandoned is recorded, (cut, reason), for the cut_fallback warning: the cut kept gives
    # less of the target's metric than the one tried before it.
    attempts: list[tuple[str, Flattening, MetricPlan | None]] = []
    fallbacks: list[tuple[str, str]] = []
    if metric and plan is not None and curve is not None and plan.gain > 1:
        if within_reach:
            try:
                within = flatten_within(surface, flat, plan.gain_max)
                attempts.append((WITHIN_REACH_CUT, within, plan_metric(V, F, within.uv, curve)))
            except ShrinkfoldError as e:
                # beyond the flattening's tolerance: the ARAP cut, clamped as it allows
                fallbacks.append((WITHIN_REACH_CUT, _one_line(str(e))))
        attempts.append((CLAMPED_ARAP_CUT, flat, plan))
    attempts.append((PLAIN_ARAP_CUT, flat, None))
    stretch_t, loop = stretch_matrix(cut_stretch).T, boundary_loop(F)
    for label, used, used_plan in attempts:
        gain = 1.0 if used_plan is None else used_plan.gain
        cut_uv = center + (used.uv - center) @ stretch_t / (R * gain)
        piece = _outline(cut_uv, loop)
        crossing = ring_crossing(piece.outer)
        if crossing is not None:  # a codes file could not hold this outline
            overlap = ShrinkfoldError(
                f"{surface.source}: its flattened outline crosses itself (boundary edges "
                f"{crossing[0]} and {crossing[1]}): the surface overlaps itself laid flat; split "
                f"it into pieces that do not"
            )
            if used_plan is None:
                raise overlap
            fallbacks.append((label, _one_line(str(overlap))))
            continue
        sampler = Sampler(used.uv, V, F, normals, center, R * gain, cut_stretch)
        try:
            codes, readings, saddles = _codes(
                surface.source, sampler, piece, patch_size_mm, film, calibration, R
            )
        except ShrinkfoldError as e:
            if used_plan is None:
                raise
            # e.g. a phi beyond the calibration read over L R g: the plain layout
            fallbacks.append((label, _one_line(str(e))))
            continue
        if used_plan is None:
            break
        assert curve is not None
        fitted, clamps = _fit_clamps(used_plan, codes, cut_uv[F].mean(axis=1), curve)
        if clamps:
            plan, flat = fitted, used
            break
        fallbacks.append((label, NO_CLAMP_REASON))
    if not clamps and (
        all(reason == NO_CLAMP_REASON for _, reason in fallbacks) or not clampable(codes.patches)
    ):
        # nothing to clamp (not a dome, or too small a one, whatever the cut): the plain cut is
        # metric control's choice, not a fallback (the cylinder, the saddle, the flower)
        fallbacks = []
    unclamped = None
    if not metric and plan is not None and curve is not None and plan.gain > 1:
        # metric control turned off: what a dome's patches would have needed of it
        off, would = _fit_clamps(plan, codes, cut_uv[F].mean(axis=1), curve)
        unclamped = off if would else None
    result = SurfaceMap(
        name=name,
        codes=codes,
        surface=surface,
        flat=flat,
        cut_uv=cut_uv,
        center=center,
        shrink_ratio=R,
        readings=readings,
        saddles=saddles,
        seconds=time.monotonic() - started,
        metric=plan if clamps else None,
        clamps=clamps,
        unclamped=unclamped,
        cut_stretch=cut_stretch,
        fallbacks=tuple(f"{cut}: {reason}" for cut, reason in fallbacks),
    )
    if record:
        state.record(result)
    return result


def _read_all(
    sampler: Sampler,
    piece: Piece,
    L: float,
    film: FilmSettings,
    scaled: Calibration,
) -> tuple[tuple[float, float], dict[tuple[int, int], tuple[bool, PatchReading | None]]]:
    origin, cells = _grid(piece, L)
    uncoated = {t: scaled.curve(t).phi_min for t in ("one_axis", "dual_axis")}
    out: dict[tuple[int, int], tuple[bool, PatchReading | None]] = {}
    for r, c, clipped, sample in cells:
        reading = read_patch(
            sampler, sample, L, film.thickness_mm, film.resin_thickness_mm, uncoated
        )
        if reading is None and clipped:
            reading = read_patch(
                sampler,
                np.asarray(grid_center(origin, L, r, c)),
                L,
                film.thickness_mm,
                film.resin_thickness_mm,
                uncoated,
            )
        out[(r, c)] = (clipped, reading)
    # slivers no direction could read take the code of the nearest read patch
    read = {k: v[1] for k, v in out.items() if v[1] is not None}
    if not read:
        raise ShrinkfoldError("no patch could be read: the part is smaller than one patch")
    for key, (clipped, reading) in out.items():
        if reading is None:
            near = min(read, key=lambda k: (k[0] - key[0]) ** 2 + (k[1] - key[1]) ** 2)
            out[key] = (clipped, read[near])
    return origin, out


def _beyond(
    readings: dict[tuple[int, int], tuple[bool, PatchReading | None]], scaled: Calibration
) -> list[tuple[tuple[int, int], PatchReading]]:
    bad = []
    for key, (_, rd) in readings.items():
        if rd is not None and rd.type != "flat" and rd.phi > scaled.curve(rd.type).phi_max + 1e-12:
            bad.append((key, rd))
    return bad


#: Neighbouring one-axis patches whose axes agree within this (deg) share one axis.
AXIS_SNAP_DEG = 3.0
#: A shared axis this close (deg) to a grid direction (0 or 90) is put on it: only there do
#: bars run on into the neighbouring patch (CONTRACT: bars through the whole patch).
AXIS_GRID_SNAP_DEG = 1.0


def _snap_axes(
    readings: dict[tuple[int, int], tuple[bool, PatchReading | None]],
) -> dict[tuple[int, int], float]:
    """One axis per group of edge-neighbouring one-axis patches of the same orientation whose
    read axes all lie within :data:`AXIS_SNAP_DEG` of the group's mean (mod 180).

    The reading carries a few tenths of a degree of sampling noise; without this a cylinder's
    collinear bars (which run on into the next patch on purpose) would differ by that noise and
    count as unintended fusion. A group that spreads wider (a gently turning axis) keeps its
    readings. A shared axis within :data:`AXIS_GRID_SNAP_DEG` of the grid is put on the grid.
    """
    one = {k: rd for k, (_, rd) in readings.items() if rd is not None and rd.type == "one_axis"}
    parent = {k: k for k in one}

    def find(k: tuple[int, int]) -> tuple[int, int]:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for (r, c), rd in one.items():
        for other in ((r + 1, c), (r, c + 1)):
            od = one.get(other)
            if (
                od is not None
                and od.orientation == rd.orientation
                and abs(math.remainder(od.axis_deg - rd.axis_deg, 180.0)) <= AXIS_SNAP_DEG
            ):
                parent[find(other)] = find((r, c))
    groups: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for k in one:
        groups.setdefault(find(k), []).append(k)
    out: dict[tuple[int, int], float] = {}
    for members in groups.values():
        if len(members) < 2:
            continue
        doubled = np.radians([2.0 * one[k].axis_deg for k in members])
        mean = (
            math.degrees(math.atan2(np.sin(doubled).mean(), np.cos(doubled).mean())) / 2.0
        ) % 180.0
        if all(
            abs(math.remainder(one[k].axis_deg - mean, 180.0)) <= AXIS_SNAP_DEG for k in members
        ):
            for grid in (0.0, 90.0, 180.0):
                if abs(mean - grid) <= AXIS_GRID_SNAP_DEG:
                    mean = grid
            out.update({k: mean % 180.0 for k in members})
    return out


def _codes(
    source: str,
    sampler: Sampler,
    piece: Piece,
    L: float,
    film: FilmSettings,
    calibration: Calibration,
    R: float,
) -> tuple[Codes, dict[tuple[int, int], PatchReading], list[SaddleNote]]:
    ring = np.asarray(piece.outer)
    extent = ring.max(axis=0) - ring.min(axis=0)
    if extent.max() < L:
        raise ShrinkfoldError(
            f"{source}: patch size {L:g} mm is larger than the part ({extent[0]:.1f} x "
            f"{extent[1]:.1f} mm on the cut film); choose a smaller --patch-size"
        )
    try:
        scaled = calibration.for_patch_size(L)
    except ShrinkfoldError as exc:
        raise ShrinkfoldError(f"{source}: {exc}") from None
    origin, readings = _read_all(sampler, piece, L, film, scaled)
    bad = _beyond(readings, scaled)
    if bad:
        key, worst = max(bad, key=lambda kr: kr[1].phi / scaled.curve(kr[1].type).phi_max)
        fits = None
        lo = calibration.measured_patch_mm * 0.5
        trial = math.floor((L - 0.5) * 2) / 2
        while trial >= lo - 1e-9:
            sc = calibration.for_patch_size(trial)
            if not _beyond(_read_all(sampler, piece, trial, film, sc)[1], sc):
                fits = trial
                break
            trial -= 0.5
        advice = (
            f"the largest patch size that works is {fits:g} mm (--patch-size {fits:g})"
            if fits
            else f"no patch size down to {lo:g} mm works: the surface is too curved for "
            f"calibration '{calibration.name}'"
        )
        raise ShrinkfoldError(
            f"{source}: {len(bad)} patch{'es' if len(bad) > 1 else ''} curve beyond calibration "
            f"'{calibration.name}' at {L:g} mm patches (worst {where_patch(*key)}: {worst.type} "
            f"phi {worst.phi:.3f} > {scaled.curve(worst.type).phi_max:.3f}); {advice}"
        )
    patches, final, saddles = [], {}, []
    snapped = _snap_axes(readings)
    for (r, c), (clipped, rd) in sorted(readings.items()):
        assert rd is not None
        final[(r, c)] = rd
        axis = snapped.get((r, c), rd.axis_deg)
        patches.append(
            Patch(
                row=r,
                col=c,
                center_mm=grid_center(origin, L, r, c),
                type=rd.type,
                axis_deg=round(axis, 6) % (90.0 if rd.type == "dual_axis" else 180.0),
                phi=rd.phi,
                orientation=rd.orientation,
                clipped=clipped,
            )
        )
        if rd.saddle_error_mm is not None:
            saddles.append(SaddleNote((r, c), rd.saddle_error_mm, rd.phi))
    codes = Codes(patch_size_mm=L, patches=tuple(patches), film=film, outline=(piece,))
    return codes, final, saddles


def map_file(path: Path, *, patch_size_mm: float | None, units: str = "mm") -> SurfaceMap:
    """Load, validate and map a surface file (the design name is the file's stem)."""
    from shrinkfold.surface.loaders import load_file

    surface = load_file(path, units)
    return map_surface(surface, name=path.stem, patch_size_mm=patch_size_mm or 10.0, units=units)


def map_design(name: str, target: Any, patch_size_mm: float, film: FilmSettings) -> SurfaceMap:
    """Map a design's ``target`` (see :func:`.loaders.load_object`)."""
    from shrinkfold.surface.loaders import load_object

    surface = load_object(target, f"design {name!r} target")
    return map_surface(surface, name=name, patch_size_mm=patch_size_mm, film=film)

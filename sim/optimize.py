"""Closed-loop inverse design (issue 7): adjust each patch's pattern so the simulated fold of the
whole part comes closer to the target surface.

The open-loop codes give each patch the pattern the lookup predicts for its phi as if it were a
lone coupon; in the part, neighbours pull on each other at the seams. Each patch p therefore gets
a *requested* phi psi_p (start: its designed phi), its pattern is the lookup's pattern for psi_p,
and the loop is a damped Gauss-Newton (Levenberg-Marquardt) iteration on the residuals
r_p = phi_p(fold) - phi_design_p read by the caliper on the folded part:

* family: the lookup's choice of family per patch is discrete, so the loop first folds the
  open-loop codes once with each other covering family put first, and starts from the closest;
* Jacobian: starts diagonal, d phi_p / d psi_p from the lookup family's own simulated curve
  (phi_sim against the mapped phi it was chosen by: what one coupon already measured), then
  Broyden rank-one updates from every solve of the loop bring in the seam couplings, without
  a solve per patch (no finite differences);
* step: Levenberg-Marquardt on that Jacobian, scaled by alpha, halved until the fold's rms
  distance to the target falls (each trial one warm-started solve of the new layout's model),
  psi clamped to what the calibration covers. The rms, not the max: a max is set by one corner
  and jumps between corners from step to step; the rms follows the whole shape;
* distance phase: then the fold's distances to the target themselves, linearised with the
  fold's own sensitivities (sim/sensitivity.py), their max minimised by a linear programme in a
  trust region (box) over each two-sided clamp's edge (the metric control the mapper set;
  docs/patterns.md) and the requested phi of each patch without one; a step kept only if it
  lowers the max distance, the box halved (and the programme solved again) when none does;
* stop: the tolerance on the max distance, the iteration cap, or no step that helps -- and the
  result says which, with the figure reached. Every trial is a full fold, so the result is the
  one of all folds the loop made that is closest to the target by the max distance.

Every solve is at the folding temperature, warm-started from the last accepted fold (positions
moved to the new mesh by their rest position); the open loop is folded both from flat and over
the build's heating ramp (:func:`ramp_start`), the ramp's fold being the open loop reported, and
the build then folds the chosen codes over the whole heating ramp, as for any design. A loop
short of its tolerance may run again from a second cut (:func:`optimize`).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.mesh import Coverage, HexMesh, build_mesh
from shrinkfold.sim.metrics import (
    Distance,
    _rigid_rows,
    closest_points,
    fold_distance,
    realignment,
)
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.output import mid_surface
from shrinkfold.sim.sensitivity import (
    clamp_weight_derivatives,
    fold_sensitivities,
    weight_derivatives,
)
from shrinkfold.sim.solver import (
    HESSIAN_AUTO,
    WARM_REFRESH_EVALUATIONS,
    ShapeMatchingSolver,
    State,
)
from shrinkfold.sim.stage import (
    SimSettings,
    align_rigid,
    error_map_png,
    hausdorff_json,
    heating_ramp,
    material_from_calibration,
    part_arc,
    rounded_reading,
)

from shrinkfold.calibration import Calibration
from shrinkfold.checks import (
    Check,
    check_feature_geometry,
    check_neighbour_fusion,
    check_resin_inside,
)
from shrinkfold.clamp import max_clamp_mm
from shrinkfold.codes import NO_PATTERN, Codes, Patch, pattern_json
from shrinkfold.errors import ShrinkfoldError, atomic_write_bytes, atomic_write_text
from shrinkfold.layout import attach_clamps, layout_from_codes, phase_lines, place_on_film
from shrinkfold.lookup import reads_as_part
from shrinkfold.profile_data import shrink_profile
from shrinkfold.rules import MIN_FEATURE_MM

Array = NDArray[np.float64]
Key = tuple[int, int]
Progress = Callable[[str], None]


#: A clamp's edge enters the distance phase in this unit (mm): the phi trust region of 0.02
#: then lets an edge move by up to 0.5 mm a step. In 8 steps the bowl reached 1.629 mm with
#: 25 mm, and stopped at 1.750 after 3 with 50 mm (1.834 with the phi alone).
CLAMP_UNIT_MM = 25.0


@dataclass(frozen=True)
class OptimizeSettings:
    """Loop and solver settings (mm).

    Attributes:
        max_iterations: Gauss-Newton steps at most.
        tolerance_mm: stop when the max Hausdorff distance is at or below it (None: 2 % of the
            target's diameter seen from above, issue 7's target).
        element_mm: hex edge of the solves.
        solver_iterations: cap of each warm-started solve.
        min_step: smallest damping factor tried before giving up on a step.
        hessian_every: the solves' L-BFGS preconditioner (ShapeMatchingSolver.solve; default
            the two-level Newton-type inverse, refreshed when the steps cost twice as much).
        distance_steps: steps on the fold's distance to the target at most, after the
            caliper-phi loop (sim/sensitivity.py, :func:`minimax_step`; 0 = none). The bowl's
            max went 1.834 -> 1.551 mm in 5 steps (docs/inverse-design.md).
        distance_trust: the largest box of such a step: the change of any patch's requested
            phi (or clamp edge over CLAMP_UNIT_MM); halved down to an eighth of it when no step
            lowers the max, doubled back when a step gives over 3/4 of the modelled decrease.
        family_trials: fold the open loop once with each other lookup family first and
            start from the closest (False: keep the open loop's families).
        trial_tol: the solves' gradient tolerance for the trial folds. 1e-4 moves a fold's
            distances by under 0.01 mm and its caliper phi by under 0.0003 against 1e-6 and
            takes the gentle bowl's loop 123 -> 80 s; the fold the loop keeps, the open-loop
            fold it reports and the fold the sensitivities are taken at are converged to
            ``tol`` (polished) first.
        tol: the gradient tolerance of the kept fold (relative, as every solve's).
        coverage: the meshes' resin coverage rule (sim/mesh.py build_mesh): the builds'
            sampled ``area`` rule, or ``exact``, whose folds the sensitivities are the
            derivatives of.
    """

    max_iterations: int = 6
    tolerance_mm: float | None = None
    element_mm: float = 0.5
    solver_iterations: int = 3000
    min_step: float = 0.25
    hessian_every: int = HESSIAN_AUTO
    distance_steps: int = 12
    distance_trust: float = 0.02
    family_trials: bool = True
    trial_tol: float = 1e-4
    tol: float = 1e-6
    coverage: Coverage = "area"


@dataclass(frozen=True)
class FoldEval:
    """One solve of the whole part: its mesh, fold, caliper phi per patch and target distance."""

    codes: Codes
    mesh: HexMesh
    positions: Array
    phi: Mapping[Key, float]
    distance: Distance
    iterations: int
    converged: bool
    #: the solver of this fold (its factorisations serve the sensitivities)
    solver: ShapeMatchingSolver | None = field(default=None, compare=False, repr=False)
    #: the requested phi of the tunable patches this fold was made with
    psi: Array | None = field(default=None, compare=False, repr=False)
    #: the requested clamp edges (mm) of the clamped curved patches, None: the mapper's (every
    #: fold of the phi phase)
    clamps: Array | None = field(default=None, compare=False, repr=False)
    #: the lookup family put first where it covers (None: the lookup's own choice)
    family: str | None = field(default=None, compare=False, repr=False)
    #: the gradient tolerance it was solved to
    tol: float = 1e-6
    #: the first printing check its layout fails (resin on the film, features and gaps of
    #: 0.5 mm, no fusion with a neighbour), None when it passes: such a fold is never chosen
    unprintable: str | None = None
    #: the caliper's phi (CONTRACT) of the patches ``phi`` reads as the arc they bend
    #: (``reads_as_part``): what metrics.json's ``phi_predicted`` means everywhere
    caliper: Mapping[Key, float] = field(default_factory=dict, compare=False, repr=False)

    @property
    def printable(self) -> bool:
        return self.unprintable is None

    def summary(self) -> dict[str, Any]:
        return {
            "hausdorff_mm": hausdorff_json(self.distance),
            "alignment_rms_mm": round(self.distance.alignment_rms_mm, 4),
            "patches": [
                {
                    "row": p.row,
                    "col": p.col,
                    "phi_design": round(p.phi, 4),
                    "phi_predicted": rounded_reading(self.caliper.get(p.key, self.phi[p.key])),
                    **(
                        {"phi_arc": rounded_reading(self.phi[p.key])}
                        if p.key in self.caliper
                        else {}
                    ),
                    "pattern": pattern_json(p.pattern or NO_PATTERN),
                }
                for p in self.codes.patches
                if p.key in self.phi
            ],
        }


@dataclass
class OptimizeResult:
    """The optimised codes, the open-loop and final evaluations, and the history."""

    codes: Codes
    open_loop: FoldEval
    best: FoldEval
    tolerance_mm: float
    reached: bool
    stop_reason: str
    seconds: float
    history: list[dict[str, Any]] = field(default_factory=list)
    start_family: str | None = None
    families_tried: list[dict[str, Any]] = field(default_factory=list)
    #: the other cut these codes were mapped with, None: the mapper's own cut
    cut: Cut | None = None
    #: the loops run on other cuts than the one kept: the cut and the max / mean they reached
    #: (or why the cut was not mapped); ``history``, ``start_family`` and ``families_tried``
    #: are the kept cut's loop's, ``open_loop`` the mapper's own cut's
    cuts_tried: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "method": "Levenberg-Marquardt on per-patch caliper phi, Jacobian from the lookup's "
            "transfer map with Broyden updates, steps accepted on the rms distance to the target; "
            "then the max distance minimised by a linear programme in a trust region over the "
            "clamps' edges and the unclamped patches' requested phi, with the fold's own "
            "sensitivities, steps accepted on the max distance",
            "tolerance_mm": round(self.tolerance_mm, 4),
            "reached_tolerance": self.reached,
            "stop": self.stop_reason,
            "seconds": round(self.seconds, 2),
            "families_tried": self.families_tried,
            "start_family": self.start_family,
            "cut_stretch": _stretch_json(None if self.cut is None else self.cut.stretch),
            "cut_flattening": None if self.cut is None else self.cut.flattening,
            "cuts_tried": self.cuts_tried,
            "open_loop": self.open_loop.summary(),
            "optimized": self.best.summary(),
            "history": self.history,
        }


@dataclass(frozen=True)
class Cut:
    """A cut of the target the loop also runs from, besides the mapper's own.

    Attributes:
        stretch: (factor, axis_deg): the cut also stretched along that direction
            (:func:`axial_stretch`), None: not.
        within_reach: a dome's cut from the flattening within the clamps' reach (the mapper's,
            shrinkfold/surface/flatten.py ``flatten_within``); False: from the ARAP one.
    """

    stretch: tuple[float, float] | None = None
    within_reach: bool = True

    @property
    def flattening(self) -> str:
        return "within the clamps' reach" if self.within_reach else "ARAP"

    def describe(self) -> str:
        if self.stretch is not None:
            return f"the cut {self.stretch[0]:.4f} x along {self.stretch[1]:.1f} deg"
        return f"the cut from the {self.flattening} flattening"

    def to_json(self) -> dict[str, Any]:
        return {"cut_stretch": _stretch_json(self.stretch), "flattening": self.flattening}


def _stretch_json(stretch: tuple[float, float] | None) -> dict[str, float] | None:
    if stretch is None:
        return None
    return {"factor": round(stretch[0], 5), "axis_deg": round(stretch[1], 3)}


#: A part's one-axis patches share an axis when the mean of exp(2 i axis) over them is at
#: least this long (cos 20 deg: the axes within about 10 deg of their mean), and they are at
#: least this share of its curved patches.
COMMON_AXIS_RESULTANT = 0.94
COMMON_AXIS_SHARE = 0.75
#: The stretch is tried only when it moves the cut by more than this share.
MIN_STRETCH = 0.002
#: A dome's loop that lowered the max distance by less than this factor also runs from the
#: ARAP cut (:func:`optimize`).
STUCK_GAIN = 1.1


def axial_stretch(codes: Codes, calibration: Calibration) -> tuple[float, float] | None:
    """(factor, axis_deg) of the cut stretch a one-axis part's loop also tries, or None.

    Between its bars a one-axis pattern leaves the film bare along the folding axis, and the
    simulator's bare film shrinks by its own fitted R (the ``[sim]`` table), while the mapper
    sizes the cut with the calibration's R (the uncoated coupons' arc lengths): 0.9494 against
    0.972 for the shipped calibration, so a part folds 2.3 % short along its axis. The factor
    is their ratio, along the axis the part's one-axis patches share (None when they do not
    share one, when they are not most of its curved patches, when a patch carries a clamp, or
    when the two R agree)."""
    curved = [p for p in codes.patches if p.type != "flat"]
    axes = np.radians([p.axis_deg for p in curved if p.type == "one_axis"])
    if not curved or len(axes) < COMMON_AXIS_SHARE * len(curved):
        return None
    if any(p.pattern is not None and p.pattern.clamp_mm for p in codes.patches):
        return None  # metric control's clamps belong to the mapper's own cut and grid
    mean = complex(np.mean(np.exp(2j * axes)))
    if abs(mean) < COMMON_AXIS_RESULTANT:
        return None
    mapper_r = (
        codes.film.shrink_ratio if codes.film.shrink_ratio is not None else calibration.shrink_ratio
    )
    factor = mapper_r / material_from_calibration(calibration, codes).shrink_ratio
    if abs(factor - 1.0) <= MIN_STRETCH:
        return None
    return factor, float(np.degrees(np.angle(mean)) / 2.0) % 180.0


def tunable(codes: Codes) -> list[Patch]:
    """The patches the loop adjusts: every curved one (a clipped patch's caliper reads the part
    of it the outline keeps, as the mapper read its target there)."""
    return [p for p in codes.patches if p.type != "flat"]


def codes_for(
    codes: Codes,
    calibration: Calibration,
    psi: Mapping[Key, float],
    prefer: str | None = None,
    clamps: Mapping[Key, float] | None = None,
) -> Codes:
    """``codes`` with each tunable patch's pattern chosen for its requested phi ``psi`` (the
    family ``prefer`` first where it covers), and each two-sided clamp at its edge in
    ``clamps`` (mm; default: the edge ``codes`` gives it)."""
    if calibration.lookup is None:
        raise ShrinkfoldError(
            f"--optimize: calibration '{calibration.name}' has no pattern lookup; "
            f"make one with shrinkfold calibrate --synthesize"
        )
    out = []
    edges: dict[Key, float] = {}
    for p in codes.patches:
        if p.key in psi:
            edge = p.pattern.clamp_mm if p.pattern is not None else None
            if clamps is not None and p.key in clamps:
                edge = clamps[p.key]
            if edge:  # the metric control's clamp stays; refitted to the new pattern's gaps
                edges[p.key] = edge
            p = replace(p, pattern=calibration.lookup_pattern(p, psi[p.key], prefer)[0])
        out.append(p)
    lined = phase_lines(codes.with_patches(out), psi.keys())
    return attach_clamps(place_on_film(lined, psi.keys()), edges)


def sensitivity(calibration: Calibration, patch: Patch, psi: float) -> float:
    """d phi (simulated) / d psi at ``psi``: the lookup's transfer map between the simulator's
    phi and the (measurement-mapped) phi the patterns are chosen by."""
    assert calibration.lookup is not None
    return calibration.lookup.sim_slope(patch.type, psi, reads_as_part(patch.type, patch.pattern))


def alternative_families(calibration: Calibration, patches: list[Patch]) -> list[str]:
    """Labels of the lookup families that cover some patch's designed phi but are not what
    the open-loop rule picks there (the alternatives worth one fold each)."""
    assert calibration.lookup is not None
    out: list[str] = []
    for p in patches:
        _, picked = calibration.lookup_pattern(p, p.phi)
        for fam in calibration.lookup.families[p.type]:
            if fam.covers(p.phi) and fam is not picked and fam.label not in out:
                out.append(fam.label)
    return out


def _distance_json(ev: FoldEval) -> dict[str, float]:
    """The history's flat figures: ``hausdorff_max_mm``, ``_mean_mm``, ``_rms_mm``."""
    return {f"hausdorff_{k}_mm": v for k, v in hausdorff_json(ev.distance).items()}


def target_diameter(vertices: Array) -> float:
    """The target's diameter: its largest extent seen from above (mm), over its convex hull."""
    from scipy.spatial import ConvexHull

    xy = vertices[:, :2]
    hull = xy[ConvexHull(xy).vertices]
    return float(np.max(np.linalg.norm(hull[:, None, :] - hull[None, :, :], axis=2)))


def transfer_positions(old_mesh: HexMesh, old_positions: Array, new_mesh: HexMesh) -> Array:
    """Warm start on a new mesh: each new vertex moves as the old vertex nearest at rest."""
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(old_mesh.vertices).query(new_mesh.vertices)
    moved = old_positions[nearest] - old_mesh.vertices[nearest]
    return np.asarray(new_mesh.vertices + moved, dtype=np.float64)


def fold_part(
    codes: Codes,
    calibration: Calibration,
    material: Material,
    target: tuple[Array, NDArray[np.int64]],
    settings: OptimizeSettings,
    warm: FoldEval | None,
    tol: float | None = None,
    ramp: bool = False,
) -> FoldEval:
    """Solve the whole part at the folding temperature and measure it against the target
    (to ``tol``, default the settings' ``trial_tol``): from ``warm``'s fold, else from flat,
    or with ``ramp`` from the build's heating ramp (:func:`ramp_start`)."""
    tol = settings.trial_tol if tol is None else tol
    from shrinkfold.sim.caliper import read_patch

    layout = layout_from_codes(codes)
    failed = [
        c
        for c in (
            *check_resin_inside(layout),
            *check_feature_geometry(layout),
            *check_neighbour_fusion(codes, layout),
        )
        if c.failed
    ]
    mesh = build_mesh(layout, settings.element_mm, coverage=settings.coverage)
    if warm is None:
        start = ramp_start(mesh, material, calibration, settings) if ramp else mesh.vertices
    else:
        start = transfer_positions(warm.mesh, warm.positions, mesh)
    solver = ShapeMatchingSolver(build_model(mesh, material))
    reference = solver.gradient_norm(mesh.vertices)
    result = solver.solve(
        State(start),
        max_iterations=settings.solver_iterations,
        tol=tol,
        grad_reference=reference,
        hessian_every=settings.hessian_every,
        refresh_evaluations=None if warm is None else WARM_REFRESH_EVALUATIONS,
    )
    positions = result.state.positions
    L = codes.patch_size_mm
    # each patch read as the lookup gives its pattern's phi: the arc it bends or the caliper;
    # the arcs' caliper readings too, for the summary (metrics.json's phi_predicted)
    phi, caliper = {}, {}
    for p in tunable(codes):
        reading = read_patch(mesh, positions, p.center_mm, L, p.axis_deg, p.type == "dual_axis")
        arc = part_arc(mesh, positions, codes, p)
        phi[p.key] = reading.phi if arc is None else arc
        if arc is not None:
            caliper[p.key] = reading.phi
    used, tris = mid_surface(mesh)
    distance = fold_distance(positions[used], tris, target[0], target[1])
    return FoldEval(
        codes,
        mesh,
        positions,
        phi,
        distance,
        result.iterations,
        bool(result.converged),
        solver,
        tol=tol,
        unprintable=failed[0].detail if failed else None,
        caliper=caliper,
    )


def ramp_start(
    mesh: HexMesh, material: Material, calibration: Calibration, settings: OptimizeSettings
) -> Array:
    """(n, 3) mm: a cold fold's start, the build's heating ramp up to its last temperature
    (sim/stage.py :func:`heating_ramp`, each step to the ramp's loose tolerance, capped at the
    loop's ``solver_iterations``). Solved at the folding temperature from flat, the gentle
    bowl's open loop (its cut within the clamps' reach) found another equilibrium, 6.68 mm from
    the target against the ramp's 1.87."""
    # the ramp's method, history and Newton-type H0 are SimSettings' (solve()'s defaults, which
    # the loop's own solves use too)
    ramp = replace(
        SimSettings(),
        max_iterations=settings.solver_iterations,
        hessian_every=settings.hessian_every,
    )
    positions = mesh.vertices.copy()
    # the last temperature is the caller's solve (to its own tolerance), so not in the ramp
    steps = ramp.ramp_steps - 1
    profile = shrink_profile(calibration)
    for done in heating_ramp(mesh, material, profile, ramp, steps, solver_per_step=True):
        positions = done.result.state.positions
    return positions


def optimize(
    codes: Codes,
    calibration: Calibration,
    target: tuple[Array, NDArray[np.int64]],
    settings: OptimizeSettings,
    progress: Progress,
    remap: Callable[[Cut], Codes] | None = None,
    dome_within_reach: bool = False,
) -> OptimizeResult:
    """Run the loop from ``codes`` (patterns assigned open-loop) against ``target`` (V, F) mm.

    ``remap`` maps the target again with another :class:`Cut` and assigns its patterns as the
    build does. Given it, a loop that ends short of the tolerance runs again from a second cut,
    and the loop closer to the target by the max distance is kept:

    * a one-axis part: the cut stretched along its axis (:func:`axial_stretch`);
    * a dome whose cut is the flattening within the clamps' reach (``dome_within_reach``) and
      whose loop lowered the max by less than :data:`STUCK_GAIN`: the cut from the ARAP
      flattening. The bowl's loop from the first stopped at 2.006 mm (its phi steps left a
      clipped corner arm under 0.5 mm), from the second at 1.549; the gentle bowl's ended at
      1.527 mm from the first, 1.676 from the second.

    The open loop reported stays the mapper's own cut's.

    Raises:
        ShrinkfoldError: no tunable patch, or a calibration without a lookup.
    """
    started = time.monotonic()
    result = _loop(codes, calibration, target, settings, progress)
    if remap is None or result.reached:
        return result
    stretch = axial_stretch(codes, calibration)
    gain = result.open_loop.distance.max_mm / max(result.best.distance.max_mm, 1e-9)
    if stretch is not None:
        cut = Cut(stretch=stretch, within_reach=False)  # (never clamped: axial_stretch)
        why = "the simulator's film shrink along the one-axis patches' axis"
    elif dome_within_reach and gain < STUCK_GAIN:
        cut = Cut(within_reach=False)
        why = f"the loop lowered the max by {100 * (gain - 1):.0f} % only"
    else:
        return result
    progress(f"optimize: {cut.describe()} ({why}): the loop again")
    try:
        other = _loop(remap(cut), calibration, target, settings, progress)
    except ShrinkfoldError as exc:  # e.g. a stretched patch beyond the calibration
        progress(f"optimize: {cut.describe()} not taken: {exc}")
        failed = {**cut.to_json(), "error": str(exc)}
        return replace(result, seconds=time.monotonic() - started, cuts_tried=[failed])
    own = Cut(within_reach=dome_within_reach)  # the mapper's: ARAP unless a clamped dome
    mine: dict[str, Any] = {**own.to_json(), **_distance_json(result.best)}
    theirs: dict[str, Any] = {**cut.to_json(), **_distance_json(other.best)}
    if other.best.distance.max_mm < result.best.distance.max_mm:
        keep, tried = replace(other, cut=cut), [mine]
    else:
        keep, tried = result, [theirs]
    return replace(
        keep, open_loop=result.open_loop, seconds=time.monotonic() - started, cuts_tried=tried
    )


def _loop(
    codes: Codes,
    calibration: Calibration,
    target: tuple[Array, NDArray[np.int64]],
    settings: OptimizeSettings,
    progress: Progress,
) -> OptimizeResult:
    """The loop of :func:`optimize` on the cut ``codes`` was mapped with."""
    started = time.monotonic()
    patches = tunable(codes)
    if not patches:
        raise ShrinkfoldError("--optimize: the design has no curved patch to adjust")
    V, _ = target
    diameter = target_diameter(V)
    tol = settings.tolerance_mm if settings.tolerance_mm is not None else 0.02 * diameter
    material = material_from_calibration(calibration, codes)
    keys = [p.key for p in patches]
    design = np.array([p.phi for p in patches])
    lo = np.array([calibration.curve(p.type).phi_min for p in patches])
    hi = np.array([calibration.curve(p.type).phi_max for p in patches])

    prefer: str | None = None

    # the two-sided clamps the mapper set for the metric: the distance phase moves their edges
    clamp_keys = [p.key for p in patches if _clamp_of(codes, p.key)]
    clamp_start = np.array([float(_clamp_of(codes, k) or 0.0) for k in clamp_keys])
    clamp_lo = np.full(len(clamp_keys), MIN_FEATURE_MM)
    clamp_hi = np.full(len(clamp_keys), max_clamp_mm(codes.patch_size_mm))

    def codes_with(psi: Array, edges: Array | None, family: str | None) -> Codes:
        return codes_for(
            codes,
            calibration,
            dict(zip(keys, psi.tolist(), strict=True)),
            family,
            None if edges is None else dict(zip(clamp_keys, edges.tolist(), strict=True)),
        )

    def evaluate(
        psi: Array,
        warm: FoldEval | None,
        edges: Array | None = None,
        *,
        family: str | None,
        ramp: bool = False,
    ) -> tuple[FoldEval, Array]:
        """The fold at ``psi`` (and clamp ``edges``) with the lookup's ``family`` first (cold:
        from flat, or over the heating ramp)."""
        made = codes_with(psi, edges, family)
        ev = fold_part(made, calibration, material, target, settings, warm, ramp=ramp)
        ev = replace(
            ev, psi=psi.copy(), clamps=None if edges is None else edges.copy(), family=family
        )
        return ev, np.array([ev.phi[k] for k in keys]) - design

    def polished(ev: FoldEval) -> FoldEval:
        """``ev`` converged to the settings' tol (warm from itself: a few dozen steps)."""
        if ev.tol <= settings.tol:
            return ev
        fine = fold_part(ev.codes, calibration, material, target, settings, ev, settings.tol)
        return replace(fine, psi=ev.psi, clamps=ev.clamps, family=ev.family)

    psi = design.copy()
    # the open loop as the build folds it, over the heating ramp: the figure reported beside
    # the loop's; and folded straight at the folding temperature from flat, which may find
    # another equilibrium (the gentle bowl: 6.68 mm against the ramp's 1.87) or one the loop
    # gets further from (the flower's loop from the ramp's ended at 0.614 mm against 0.512)
    open_loop, open_residual = evaluate(psi, None, family=None, ramp=True)
    chosen = open_loop
    start: tuple[str | None, FoldEval, Array] = (None, open_loop, open_residual)
    within = open_loop.distance.max_mm <= tol  # the result as it is: nothing else is folded
    if not within:
        flat, flat_residual = evaluate(psi, None, family=None)
        if flat.distance.max_mm < chosen.distance.max_mm:
            chosen = flat
        if flat.distance.rms_mm < open_loop.distance.rms_mm:
            start = (None, flat, flat_residual)
    # the family is a discrete choice the phi loop cannot make: fold the open-loop codes once
    # with each other family first where it covers, and start from the closest (by rms)
    fold = "heating ramp" if start[1] is open_loop else "from flat"
    tried: list[dict[str, Any]] = [{"family": None, "fold": fold, **_distance_json(start[1])}]
    current, residual = start[1], start[2]
    others = (
        alternative_families(calibration, patches) if settings.family_trials and not within else []
    )
    for label in others:  # (an open loop within the tolerance stops at once)
        prefer = label
        alt, alt_residual = evaluate(psi, None, family=label)
        tried.append({"family": label, **_distance_json(alt)})
        progress(
            f"optimize 0: '{label}' first: max {alt.distance.max_mm:.3f} mm, "
            f"mean {alt.distance.mean_mm:.3f} mm ({alt.iterations} iterations)"
        )
        if alt.printable and alt.distance.max_mm < chosen.distance.max_mm:
            chosen = alt
        if alt.printable and alt.distance.rms_mm < start[1].distance.rms_mm:
            start = (label, alt, alt_residual)
    prefer, current, residual = start
    if prefer is None:
        # the open loop's most used one-axis family goes first where it covers: a step that
        # moved some patches to another family would set patterns of two families side by
        # side, whose ends need not keep 0.5 mm apart at the patch edge (lines stop 0.3 mm
        # short of it, bars through the patch do not); only where that leaves the open loop's
        # own codes, the fold every step is compared with
        most = _most_used_family(calibration, patches)
        if most is not None and codes_for(codes, calibration, dict(zip(keys, design.tolist(),
                                          strict=True)), most) == current.codes:  # fmt: skip
            prefer = most
    # and the patches of that family stay within its reach
    lo_all, hi_all = lo, hi
    lo, hi = _family_bounds(calibration, patches, prefer, lo, hi)
    # a rim patch the outline leaves too little of has no caliper reading: it keeps its pattern
    readable = np.isfinite(residual)
    residual = np.where(readable, residual, 0.0)
    # Jacobian d residual / d psi: the lookup's own slopes to start, then Broyden rank-one
    # updates from every solve, which is how the seam couplings enter
    jac = np.diag(
        [sensitivity(calibration, p, float(v)) for p, v in zip(patches, psi, strict=True)]
    )
    history = [_record(0, current, 1.0, started)]
    progress(_line(0, current, settings.max_iterations))
    reason = "iteration cap"
    for it in range(1, settings.max_iterations + 1):
        if chosen.distance.max_mm <= tol:
            break
        normal = jac.T @ jac
        damping = 1e-3 * np.diag(np.diag(normal)) + 1e-9 * np.eye(len(psi))
        step = np.where(readable, -np.linalg.solve(normal + damping, jac.T @ residual), 0.0)
        alpha, accepted = 1.0, None
        while alpha >= settings.min_step:
            trial = np.clip(psi + alpha * step, lo, hi)
            if readable.any() and not readable.all():
                # patches the caliper cannot read follow the readable ones' mean correction
                ratio = float(np.median(trial[readable] / design[readable]))
                trial = np.where(readable, trial, np.clip(design * ratio, lo, hi))
            candidate, trial_residual = evaluate(trial, current, family=prefer)
            trial_residual = np.where(readable & np.isfinite(trial_residual), trial_residual, 0.0)
            dpsi = trial - psi
            if float(dpsi @ dpsi) > 1e-12:
                jac += np.outer(trial_residual - residual - jac @ dpsi, dpsi) / float(dpsi @ dpsi)
            progress(
                f"optimize {it}: step {alpha:g}: max {candidate.distance.max_mm:.3f} mm, "
                f"mean {candidate.distance.mean_mm:.3f} mm, phi error rms "
                f"{float(np.sqrt(np.mean(trial_residual**2))):.4f} "
                f"({candidate.iterations} iterations)"
            )
            # every trial is a full fold: the result is the one closest by the max distance
            if not candidate.printable:
                progress(f"optimize {it}: step {alpha:g}: not printable: {candidate.unprintable}")
            elif candidate.distance.max_mm < chosen.distance.max_mm:
                chosen = candidate
            if candidate.printable and candidate.distance.rms_mm < current.distance.rms_mm:
                accepted = (trial, candidate, trial_residual)
                break
            alpha /= 2
        if accepted is None:
            reason = "no step lowers the rms distance"
            break
        psi, current, residual = accepted
        history.append(_record(it, current, alpha, started))
        progress(_line(it, current, settings.max_iterations))

    # phase 2: the distances themselves, with the fold's own sensitivities, over each clamp's
    # edge (in units of CLAMP_UNIT_MM, so one box bounds it and the phi) and the requested phi
    # of each patch without a clamp. A clamped patch's phi stays: on the bowl, with it the
    # phase ended at 1.721 mm (least squares) or 1.571 mm (this programme, its step shortened),
    # without it at 1.539 / 1.551 mm (with the exact-area derivatives of sim/sensitivity.py)
    n_psi = len(keys)
    trust = settings.distance_trust
    smallest = settings.distance_trust / 8  # three halvings
    live = np.array([key not in clamp_keys for key in keys])  # the phi the phase moves
    for it in range(1, settings.distance_steps + 1):
        if chosen.distance.max_mm <= tol:
            break
        # from the fold closest by the max: the phase aims at the max (a minimax programme);
        # the sensitivities hold at a converged fold
        base = chosen = polished(chosen)
        assert base.psi is not None
        base_edges = clamp_start if base.clamps is None else base.clamps
        base_psi, family = base.psi, base.family
        # the fold kept may be of another family than the phi phase's (one of the family
        # trials, closest by the max): its derivatives, trials and bounds are that family's
        f_lo, f_hi = _family_bounds(calibration, patches, family, lo_all, hi_all)
        v_lo = np.concatenate([f_lo, clamp_lo / CLAMP_UNIT_MM])
        v_hi = np.concatenate([f_hi, clamp_hi / CLAMP_UNIT_MM])

        def codes_at(values: Array, edges: Array = base_edges, f: str | None = family) -> Codes:
            return codes_with(values, edges, f)

        def codes_at_edges(edges: Array, psi: Array = base_psi, f: str | None = family) -> Codes:
            return codes_with(psi, edges, f)

        assert base.solver is not None
        extra = clamp_weight_derivatives(
            base.mesh, base.solver.weights, codes_at_edges, base_edges, clamp_keys
        )
        d, J = distance_jacobian(base, codes_at, base.psi, keys, target, extra, live)
        J[:, n_psi:] *= CLAMP_UNIT_MM
        base_v = np.concatenate([base.psi, base_edges / CLAMP_UNIT_MM])
        improved = False
        while trust >= smallest - 1e-12:
            lower = np.maximum(v_lo - base_v, -trust)
            upper = np.minimum(v_hi - base_v, trust)
            lower[:n_psi][~live] = upper[:n_psi][~live] = 0.0  # a clamped patch: its clamp alone
            step, predicted = minimax_step(d, J, lower, upper)
            if predicted > float(d.max()) - DISTANCE_DECREASE_MM:
                # the model sees no decrease in this box, nor will it in a smaller one
                progress(f"optimize distance {it}: the linear model lowers the max by nothing")
                break
            trial = np.clip(base_v + step, v_lo, v_hi)
            trial_edges = trial[n_psi:] * CLAMP_UNIT_MM if clamp_keys else None
            candidate, _ = evaluate(trial[:n_psi], base, trial_edges, family=family)
            progress(
                f"optimize distance {it}: trust {trust:.4f}: max {float(d.max()):.3f} -> "
                f"{candidate.distance.max_mm:.3f} mm (the linear model {predicted:.3f}), mean "
                f"{candidate.distance.mean_mm:.3f} mm ({candidate.iterations} iterations)"
            )
            # a clamp attach_clamps could not fit near its request is dropped: never taken
            lost = [k for k in clamp_keys if not _clamp_of(candidate.codes, k)]
            if lost:
                progress(f"optimize distance {it}: loses the clamp of {lost[0]}")
            elif (
                candidate.printable
                and candidate.distance.max_mm < chosen.distance.max_mm - DISTANCE_DECREASE_MM
            ):
                # the box follows the gain: the share of the modelled decrease the fold gave
                gain = (base.distance.max_mm - candidate.distance.max_mm) / max(
                    base.distance.max_mm - predicted, 1e-9
                )
                chosen = candidate
                improved = True
                history.append(_record(len(history), chosen, trust, started, "distance"))
                trust = next_trust(trust, gain, smallest, settings.distance_trust)
                break
            # the trial fold corrects the linearisation along the step it took, then a smaller
            # box: the sensitivities are the smooth model's, and the re-fold's sampled resin
            # fills answer a clamp's edge in steps ("a staircase", docs/inverse-design.md)
            made = None if lost else trial_distances(candidate, base, target)
            if made is not None:  # (a fold that lost a clamp is another layout, not the step)
                J = broyden_update(J, d, trial - base_v, made)
            trust /= 2
        if not improved:
            reason = "no distance step lowers the max distance"
            break
    else:
        if settings.distance_steps:
            reason = "iteration cap"
    # the figures reported side by side are both of converged folds
    same = chosen is open_loop
    chosen = polished(chosen)
    open_loop = chosen if same else polished(open_loop)
    reached = chosen.distance.max_mm <= tol
    return OptimizeResult(
        codes=chosen.codes,
        open_loop=open_loop,
        best=chosen,
        tolerance_mm=tol,
        reached=reached,
        stop_reason="tolerance reached" if reached else reason,
        seconds=time.monotonic() - started,
        history=history,
        start_family=start[0],
        families_tried=tried,
    )


#: The least fall of the max distance (mm) that counts as one: a step is kept, or tried, only
#: for more (a zero step re-folds the same layout to within rounding).
DISTANCE_DECREASE_MM: float = 1e-4
#: mm per unit of a step's |component| that :func:`minimax_step` charges, to break ties.
MINIMAX_TIE: float = 1e-6


def minimax_step(d: Array, J: Array, lower: Array, upper: Array) -> tuple[Array, float]:
    """(step, predicted max): the step within the box ``lower`` <= step <= ``upper`` (n,) that
    minimises the largest linearised distance max_k d_k + J_k step, a linear programme (HiGHS)
    over the distances (k,) that could be the largest (mm; J: (k, n) mm per unit). A least-
    squares step on the distances lowers the many middling ones the fold can move most and
    lets the few largest, which set the Hausdorff max, move the other way.

    A tie-break of MINIMAX_TIE mm per unit of |step| keeps a variable the max does not depend
    on at 0 (or at the bound nearest 0), where a bare programme may put it anywhere in its box.
    A programme HiGHS cannot solve gives the zero step clipped to the box."""
    from scipy.optimize import linprog

    reach = np.abs(J) @ np.maximum(np.abs(lower), np.abs(upper))
    rows = np.flatnonzero(d + reach >= float((d - reach).max()))
    n, k = J.shape[1], len(rows)
    eye = np.eye(n)
    # variables: the step (n), its magnitudes u >= |step| (n), then the max t
    cost = np.concatenate([np.zeros(n), np.full(n, MINIMAX_TIE), [1.0]])
    a_ub = np.block(
        [
            [J[rows], np.zeros((k, n)), -np.ones((k, 1))],
            [eye, -eye, np.zeros((n, 1))],
            [-eye, -eye, np.zeros((n, 1))],
        ]
    )
    b_ub = np.concatenate([-d[rows], np.zeros(2 * n)])
    bounds = (
        [(float(a), float(b)) for a, b in zip(lower, upper, strict=True)]
        + [(0.0, None)] * n
        + [(None, None)]
    )
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    step = np.asarray(result.x[:n]) if result.status == 0 else np.clip(np.zeros(n), lower, upper)
    return step, float((d + J @ step).max())


def next_trust(trust: float, gain: float, smallest: float, largest: float) -> float:
    """The distance phase's box after a step that gave ``gain`` of its modelled decrease: twice
    as large over 3/4 (up to ``largest``), half as large under 1/4, never under twice the
    ``smallest``, so that the next linearisation tries two boxes at least."""
    if gain > 0.75:
        trust = 2 * trust
    elif gain < 0.25:
        trust = trust / 2
    return min(largest, max(trust, 2 * smallest))


def _clamp_of(codes: Codes, key: Key) -> float | None:
    """The clamp edge (mm) of patch ``key`` in ``codes``, None without one."""
    pattern = codes.patch(*key).pattern
    return pattern.clamp_mm if pattern is not None else None


def _family_bounds(
    calibration: Calibration, patches: list[Patch], label: str | None, lo: Array, hi: Array
) -> tuple[Array, Array]:
    """``lo``, ``hi`` (requested phi per patch) narrowed to the reach of the one-axis family
    ``label`` for the patches it covers at their designed phi. (One-axis only: that is where
    lines, which stop short of the patch edge, meet bars that do not.)"""
    if label is None or calibration.lookup is None:
        return lo, hi
    lo, hi = lo.copy(), hi.copy()
    for i, p in enumerate(patches):
        if p.type != "one_axis":
            continue
        fams = calibration.lookup.families.get(p.type, ())
        fam = next((f for f in fams if f.label == label), None)
        if fam is not None and fam.covers(p.phi):
            lo[i], hi[i] = max(lo[i], fam.phi_range[0]), min(hi[i], fam.phi_range[1])
    return lo, hi


def _most_used_family(calibration: Calibration, patches: list[Patch]) -> str | None:
    """The label of the lookup family most of the one-axis ``patches`` take at their designed
    phi (ties: the first label in sorted order)."""
    labels = [
        fam.label
        for p in patches
        if p.type == "one_axis" and (fam := calibration.lookup_pattern(p, p.phi)[1]) is not None
    ]
    if not labels:
        return None
    counts = Counter(labels)
    return min(counts, key=lambda label: (-counts[label], label))


def _record(
    it: int, ev: FoldEval, alpha: float, started: float, phase: str = "phi"
) -> dict[str, Any]:
    errors = [ev.phi[p.key] - p.phi for p in tunable(ev.codes) if np.isfinite(ev.phi[p.key])]
    return {
        "iteration": it,
        "phase": phase,
        "step": alpha,
        **_distance_json(ev),
        "phi_rms_error": round(float(np.sqrt(np.mean(np.square(errors)))), 4),
        "solver_iterations": ev.iterations,
        "converged": ev.converged,
        "seconds": round(time.monotonic() - started, 2),
    }


def distance_jacobian(
    ev: FoldEval,
    codes_at: Callable[[Array], Codes],
    psi: Array,
    keys: list[Key],
    target: tuple[Array, NDArray[np.int64]],
    extra: Sequence[tuple[NDArray[np.int64], Array]] = (),
    live: NDArray[np.bool_] | None = None,
) -> tuple[Array, Array]:
    """(d, J): both sides of the distance between the aligned fold and the target -- every
    mid-surface vertex's distance to the target, then every target vertex's to the fold (mm),
    as the Hausdorff figures are two-sided -- and their derivatives (k, P + Q) with respect to
    each patch's requested phi and to the Q parameters whose weight derivatives are ``extra``
    (a clamp's edge: per mm), from the fold's own sensitivities (sim/sensitivity.py: one solve
    with the prefactored Hessian per parameter; a phi not ``live`` gets a zero column and no
    solve). Closest points slide (a target vertex follows its nearest fold vertex), and the
    alignment follows the shape: :func:`realignment` adds the rigid motion with which the
    re-fold's least-squares alignment answers it."""
    assert ev.solver is not None
    used, tris = mid_surface(ev.mesh)
    aligned = ev.distance.aligned
    R, _ = align_rigid(ev.positions[used], aligned)
    only = None if live is None else np.flatnonzero(live)
    dweights = weight_derivatives(ev.mesh, ev.solver.weights, codes_at, psi, keys, only)
    dweights += list(extra)
    dx = np.einsum("ij,pkj->pki", R, fold_sensitivities(ev.solver, ev.positions, dweights)[:, used])
    return distance_rates(aligned, tris, dx, target)


def broyden_update(J: Array, d: Array, step: Array, made: Array) -> Array:
    """``J`` (k, n) corrected so that ``d + J step`` gives the distances ``made`` (k,) that a
    fold made with ``step`` (n,): the Broyden rank-one update, which leaves J unchanged across
    the step (``J`` itself for a zero step)."""
    size = float(step @ step)
    if size < 1e-16:
        return J
    return J + np.outer(made - d - J @ step, step) / size


def trial_distances(
    trial: FoldEval, base: FoldEval, target: tuple[Array, NDArray[np.int64]]
) -> Array | None:
    """The distances of :func:`two_sided_distances` of a ``trial`` fold, in the order of
    ``base``'s (:func:`distance_jacobian`), or None when its mid-surface's vertices are not
    ``base``'s (at rest)."""
    used, tris = mid_surface(trial.mesh)
    used_base, _ = mid_surface(base.mesh)
    if not np.array_equal(trial.mesh.vertices[used], base.mesh.vertices[used_base]):
        return None
    return two_sided_distances(trial.distance.aligned, tris, target)


def two_sided_distances(
    aligned: Array, tris: NDArray[np.int64], target: tuple[Array, NDArray[np.int64]]
) -> Array:
    """(k,) mm: every vertex of the aligned fold surface to the target, then every target
    vertex to the fold (the d of :func:`distance_rates`)."""
    _, d_fold = closest_points(target[0], target[1], aligned)
    _, d_target = closest_points(aligned, tris, target[0])
    return np.concatenate([d_fold, d_target])


def distance_rates(
    aligned: Array, tris: NDArray[np.int64], dx: Array, target: tuple[Array, NDArray[np.int64]]
) -> tuple[Array, Array]:
    """(d, J) of :func:`distance_jacobian` for an aligned fold surface (``aligned`` (n, 3) mm,
    its triangles ``tris``) whose vertices move by ``dx`` (P, n, 3) per unit of P parameters:
    d (k,) mm, J (k, P) mm per unit, k = n + the target's vertices."""
    from scipy.spatial import cKDTree

    closest, d_fold = closest_points(target[0], target[1], aligned)
    normal = (aligned - closest) / np.maximum(d_fold, 1e-12)[:, None]
    J_fold = np.einsum("ki,pki->kp", normal, dx)
    _, d_target = closest_points(aligned, tris, target[0])
    _, nearest = cKDTree(aligned).query(target[0])
    away = aligned[nearest] - target[0]
    away /= np.maximum(np.linalg.norm(away, axis=1), 1e-12)[:, None]
    J_target = np.einsum("ki,pki->kp", away, dx[:, nearest])
    # the re-fold's alignment answers the change with a small rigid motion (w, t) about the
    # centroid c; it moves a point a along u by w . ((a - c) x u) + t . u
    motion = realignment(aligned, dx, target)
    centre = aligned.mean(axis=0)
    J_fold += _rigid_rows(aligned - centre, normal) @ motion
    J_target += _rigid_rows(aligned[nearest] - centre, away) @ motion
    return np.concatenate([d_fold, d_target]), np.concatenate([J_fold, J_target])


def _line(it: int, ev: FoldEval, cap: int) -> str:
    return (
        f"optimize {it}/{cap}: max {ev.distance.max_mm:.3f} mm, mean {ev.distance.mean_mm:.3f} mm"
        f" ({'converged' if ev.converged else 'NOT converged'} in {ev.iterations} iterations)"
    )


def _error_map(ev: FoldEval, title: str) -> bytes:
    _, tris = mid_surface(ev.mesh)
    return error_map_png(ev.distance, tris, title)


def write_optimization(folder: Path, result: OptimizeResult, name: str) -> list[Check]:
    """Put the loop's figures into ``metrics.json`` (open-loop and optimised side by side),
    write both error maps of the loop's solves, and say whether the tolerance was reached."""
    atomic_write_bytes(
        folder / "error_map_open_loop.png", _error_map(result.open_loop, f"{name} open loop")
    )
    atomic_write_bytes(
        folder / "error_map_optimized.png", _error_map(result.best, f"{name} optimised")
    )
    path = folder / "metrics.json"
    metrics = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    metrics["optimization"] = result.to_json()
    atomic_write_text(path, json.dumps(metrics, indent=1) + "\n")
    before, after = result.open_loop.distance, result.best.distance
    # the loop's figures are its own solves'; the build folds the chosen codes once more, and
    # that fold's figures (metrics.json's hausdorff_mm) differ by the solves' tolerances
    final = metrics.get("hausdorff_mm")
    build_fold = (
        f"; the build's fold of them: max {final['max']:.3f} mm, mean {final['mean']:.3f} mm"
        if isinstance(final, dict) and "max" in final and "mean" in final
        else ""
    )
    detail = (
        f"the loop's folds: max distance {before.max_mm:.3f} -> {after.max_mm:.3f} mm, mean "
        f"{before.mean_mm:.3f} -> {after.mean_mm:.3f} mm in {len(result.history) - 1} steps, "
        f"{result.seconds:.0f} s ({result.stop_reason}){build_fold}"
    )
    if result.reached:
        return [Check("optimize", True, f"{detail}; tolerance {result.tolerance_mm:.3f} mm")]
    return [
        Check(
            "optimize",
            False,
            f"tolerance {result.tolerance_mm:.3f} mm not reached: {detail}",
            severity="warning",
        )
    ]

"""The simulation stage of a build: layout -> hex model -> heating ramp -> folded outputs.

Writes ``folded.ply`` (closed boundary of film + resin), ``folded_mid.ply`` (film mid-surface),
``fold.gif`` (the fold over the heating ramp) and ``metrics.json`` into a build folder. The ramp
follows the calibration's shrink-vs-temperature profile (Fig. 6, ``shrinkfold.profile_data``):
one frame at room temperature, then ``ramp_steps`` quasi-static steps from the onset of the
shrink to the folding temperature.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.caliper import in_coupon_square, read_arc, read_patch
from shrinkfold.sim.mesh import HexMesh, build_mesh, estimate_size
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.output import (
    boundary_colors,
    boundary_quads,
    gif_bytes,
    mid_surface,
    mid_surface_areas,
    quads_to_triangles,
    render,
    screen_bounds,
    write_ply,
)
from shrinkfold.sim.solver import (
    HESSIAN_AUTO,
    Method,
    Newton,
    ShapeMatchingSolver,
    SolveResult,
    State,
)

from shrinkfold.calibration import Calibration
from shrinkfold.clamp import ClampCurve
from shrinkfold.codes import Codes, Patch
from shrinkfold.errors import ShrinkfoldError, atomic_write_bytes, atomic_write_text
from shrinkfold.layout import Layout, film_areas
from shrinkfold.lookup import reads_as_part
from shrinkfold.profile_data import (
    FOLDING_TEMPERATURE_C,
    ShrinkProfile,
    linear_profile,
    shrink_profile,
)
from shrinkfold.rules import MEASURED_FILM_SHARE

if TYPE_CHECKING:  # metrics imports this module (align_rigid)
    from shrinkfold.sim.metrics import Distance

Array = NDArray[np.float64]
Progress = Callable[[str], None]

#: Bytes per element the solver needs (targets, rotations, L's factor fill, which only its
#: local/global fallback and H0 = L^-1 still make), measured on the bench.
BYTES_PER_ELEMENT = 6000
#: What the full projected Hessian's factor adds (3n x 3n with 3 x 3 blocks), measured on the
#: 50 mm benchmark film (23k elements, 900 MB peak).
HESSIAN_BYTES_PER_ELEMENT = 35000
#: What the two-level H0 adds: its assembly's block temporaries (a fixed size) and the coarse
#: factor (measured: 50 mm benchmark film 190 -> 376 MB peak).
TWO_LEVEL_BYTES = 250 * 2**20


@dataclass(frozen=True)
class SimSettings:
    """Discretisation and solver settings (mm)."""

    element_mm: float = 0.5
    film_layers: int = 2
    ramp_steps: int = 5
    ramp_tol: float = 1e-2
    max_iterations: int = 1500
    tol: float = 1e-6
    #: "lbfgs" (L-BFGS, the default) or "anderson" (Anderson-accelerated local/global)
    method: Method = "lbfgs"
    history: int = 8
    anderson: int = 6
    #: L-BFGS's H0 on every heating step: 0 = L^-1, k = a Newton-type inverse refreshed every
    #: k steps, -1 = refreshed when the steps since cost twice the refresh (the two-level
    #: inverse pays on the early, loosely converged steps too: bowl 388 -> 175 iterations)
    hessian_every: int = HESSIAN_AUTO
    #: which Newton-type inverse: "two-level" (shrinkfold.sim.coarse) or "full"
    #: (shrinkfold.sim.hessian)
    newton: Newton = "two-level"


def material_from_calibration(calibration: Calibration, codes: Codes | None = None) -> Material:
    """The simulator's material: the calibration's fitted ``[sim]`` parameters."""
    sim = calibration.sim
    material = Material(
        shrink_ratio=sim.get("shrink_ratio", 0.9),
        side_difference=sim.get("side_difference", 0.0),
        resin_stiffness=sim.get("resin_stiffness", 1.0),
        resin_shrink=sim.get("resin_shrink", 1.0),
        poisson=sim.get("poisson", 0.0),
    )
    if codes is not None and codes.film.shrink_ratio is not None:
        # codes.json's film.shrink_ratio overrides the calibration's (CONTRACT), for experiments
        material = replace(material, shrink_ratio=codes.film.shrink_ratio)
    return material


def _available_bytes() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def check_memory(layout: Layout, settings: SimSettings) -> bool:
    """Refuse, before building, a mesh that would not fit in memory; False when it fits but
    the Newton-type inverse would not (the solver then keeps H0 = L^-1)."""
    _, elements = estimate_size(layout, settings.element_mm, settings.film_layers)
    need = elements * BYTES_PER_ELEMENT
    have = _available_bytes() // 2
    if need > have:
        coarser = settings.element_mm * math.sqrt(need / have) * 1.05
        raise ShrinkfoldError(
            f"simulation: {elements} elements at {settings.element_mm:g} mm need about "
            f"{need / 2**30:.1f} GiB, {have / 2**30:.1f} GiB is free; use --element-mm "
            f"{math.ceil(coarser * 100) / 100:g} or coarser"
        )
    extra = elements * HESSIAN_BYTES_PER_ELEMENT if settings.newton == "full" else TWO_LEVEL_BYTES
    return need + extra <= have


def align_rigid(moving: Array, fixed: Array) -> tuple[Array, Array]:
    """Best-fit rotation R (3, 3) and translation t (3,) with R @ moving + t ~ fixed (Kabsch)."""
    mc, fc = moving.mean(axis=0), fixed.mean(axis=0)
    H = (moving - mc).T @ (fixed - fc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, fc - R @ mc


def centre_frame(mesh: HexMesh, positions: Array, radius: float) -> Array:
    """Move each piece of the fold so the film around its centre keeps its flat pose."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    rest = mesh.vertices
    n = mesh.n_vertices
    edges = mesh.hexes[:, [0, 1, 2, 3, 4, 5, 6, 7]]
    graph = sp.coo_matrix(
        (np.ones(edges.size - len(edges)), (edges[:, :-1].reshape(-1), edges[:, 1:].reshape(-1))),
        shape=(n, n),
    )
    count, labels = connected_components(graph, directed=False)
    out = positions.copy()
    for c in range(count):
        members = np.flatnonzero(labels == c)
        centre = rest[members, :2].mean(axis=0)
        near = members[np.linalg.norm(rest[members, :2] - centre, axis=1) <= radius]
        if len(near) < 4:
            near = members
        R, t = align_rigid(positions[near], rest[near])
        out[members] = positions[members] @ R.T + t
    return out


@dataclass
class Fold:
    """A simulated fold: the last frame's positions (mm) and every frame of the heating ramp.

    ``temperatures_c`` and ``fractions`` give each frame's temperature (degrees C) and the
    fraction of the final shrink reached there; frame 0 is the flat film at room temperature.
    """

    mesh: HexMesh
    positions: Array
    frames: list[Array]
    result: SolveResult
    iterations: int
    temperatures_c: list[float] = field(default_factory=list)
    fractions: list[float] = field(default_factory=list)


def material_at(material: Material, profile: ShrinkProfile, temperature_c: float) -> Material:
    """``material`` at ``temperature_c`` (degrees C) on the way to the folding temperature: its
    shrink ratios moved by the profile's fraction, its side difference by the side fraction."""
    heated = material.at(profile.fraction_at(temperature_c))
    return replace(
        heated, side_difference=profile.side_fraction_at(temperature_c) * material.side_difference
    )


@dataclass(frozen=True)
class RampStep:
    """One solved step of the heating ramp (:func:`heating_ramp`): ``step`` counts from 1, at
    ``temperature_c`` (degrees C); ``result.state.positions`` (n, 3) mm is the fold there."""

    step: int
    temperature_c: float
    result: SolveResult


def heating_ramp(
    mesh: HexMesh,
    material: Material,
    profile: ShrinkProfile,
    settings: SimSettings,
    steps: int | None = None,
    solver_per_step: bool = False,
) -> Iterator[RampStep]:
    """Solve ``mesh`` over the quasi-static heating ramp, yielding each step as it is solved.

    The first ``steps`` (None: all) of the ``settings.ramp_steps`` temperatures of
    ``profile.ramp``, each under ``material_at`` that temperature, warm from the previous
    step's positions (the first from flat), to ``settings.ramp_tol``; the ramp's last step
    (the folding temperature) to ``settings.tol``. ``solver_per_step``: a solver of its own per
    temperature (L assembled from that step's model) instead of one made at the first and
    retargeted (:meth:`ShapeMatchingSolver.retarget`, L kept).
    """
    if steps is not None and not 0 <= steps <= settings.ramp_steps:
        raise ValueError(f"heating_ramp: steps {steps} not within 0..{settings.ramp_steps}")
    temperatures = profile.ramp(settings.ramp_steps)[:steps]
    positions = mesh.vertices.copy()
    solver: ShapeMatchingSolver | None = None
    for step, temperature in enumerate(temperatures, start=1):
        model = build_model(mesh, material_at(material, profile, temperature))
        if solver is None or solver_per_step:
            solver = ShapeMatchingSolver(model)
        else:
            solver.retarget(model)
        last = step == settings.ramp_steps
        # tolerances are relative to the gradient of the flat sheet under this step's targets,
        # as for a cold solve: the warm start must not make the criterion stricter
        reference = solver.gradient_norm(mesh.vertices)
        result = solver.solve(
            State(positions),
            max_iterations=settings.max_iterations,
            tol=settings.tol if last else settings.ramp_tol,
            anderson=settings.anderson,
            grad_reference=reference,
            method=settings.method,
            history=settings.history,
            hessian_every=settings.hessian_every,
            newton=settings.newton,
        )
        positions = result.state.positions
        yield RampStep(step, temperature, result)


def simulate_layout(
    layout: Layout,
    material: Material,
    settings: SimSettings,
    progress: Progress,
    profile: ShrinkProfile | None = None,
) -> Fold:
    """Fold ``layout`` over a quasi-static heating ramp: ``ramp_steps`` temperatures along
    ``profile`` from the onset of the shrink to the folding temperature (default profile: a
    linear ramp from room temperature to 108 C)."""
    if profile is None:
        profile = linear_profile(FOLDING_TEMPERATURE_C, "no calibration")
    if not check_memory(layout, settings) and settings.hessian_every:
        progress("simulation: not enough memory for the Newton-type preconditioner; using L^-1")
        settings = replace(settings, hessian_every=0)
    mesh = build_mesh(layout, settings.element_mm, settings.film_layers)
    progress(
        f"simulation: {mesh.n_elements} hexes, {mesh.n_vertices} vertices "
        f"({settings.element_mm:g} mm elements)"
    )
    frames = [mesh.vertices.copy()]
    temperatures: list[float] = []
    total = 0
    result: SolveResult | None = None
    for done in heating_ramp(mesh, material, profile, settings):
        result, temperature = done.result, done.temperature_c
        temperatures.append(temperature)
        total += result.iterations
        frames.append(result.state.positions.copy())
        status = (
            "converged" if result.converged else "stalled" if result.stalled else "NOT converged"
        )
        progress(
            f"heating {done.step}/{settings.ramp_steps} ({temperature:.1f} C, "
            f"{100 * profile.fraction_at(temperature):.0f} % of the shrink): "
            f"{result.iterations} iterations, {status}"
        )
    assert result is not None
    radius = layout.patch_size_mm / 2
    frames = [centre_frame(mesh, f, radius) for f in frames]
    frame_temperatures = [profile.room_c, *temperatures]
    return Fold(
        mesh=mesh,
        positions=frames[-1],
        frames=frames,
        result=result,
        iterations=total,
        temperatures_c=frame_temperatures,
        fractions=[profile.fraction_at(t) for t in frame_temperatures],
    )


def patch_shrinks(fold: Fold, patches: list[Patch], patch_size_mm: float) -> list[float]:
    """The linear in-plane shrink of each patch in the fold: sqrt(folded / flat area) of the
    film mid-surface triangles whose rest centroid lies in the coupon square the caliper lays
    on the patch; nan for a patch the film does not reach."""
    centroids, flat, folded = mid_surface_areas(fold.mesh, fold.positions)
    out = []
    for p in patches:
        inside = in_coupon_square(centroids, p.center_mm, patch_size_mm, p.axis_deg)
        area = float(flat[inside].sum())
        out.append(math.sqrt(float(folded[inside].sum()) / area) if area > 0 else math.nan)
    return out


def rounded_reading(value: float, digits: int = 4) -> float | None:
    """``value`` rounded, or None (JSON null) where the reading failed (NaN)."""
    return round(value, digits) if math.isfinite(value) else None


def part_arc(mesh: HexMesh, positions: Array, codes: Codes, patch: Patch) -> float | None:
    """The arc ``patch`` bends (its phi, sim/caliper.py ``read_arc``) where the lookup gives
    its pattern's phi as the bend in a part (``reads_as_part``: the synthesized one-axis
    families), else None: the figure the loop matches and the design's arc compares with, where
    a bend gathered under one bar reads deeper on the caliper than the same turning spread."""
    if not reads_as_part(patch.type, patch.pattern):
        return None
    thickness = codes.film.thickness_mm + codes.film.resin_thickness_mm
    return read_arc(
        mesh, positions, patch.center_mm, codes.patch_size_mm, patch.axis_deg, thickness
    )


def patch_metrics(
    codes: Codes, fold: Fold, clamp: ClampCurve | None = None
) -> list[dict[str, Any]]:
    """Designed vs predicted caliper phi of every curved patch (one the outline clips where
    film covers MEASURED_FILM_SHARE of its square, marked ``clipped`` with its ``film_share``),
    and its in-plane shrink:
    ``shrink_predicted`` in the fold, ``shrink_design`` what the layout assumed (the clamp
    table's lone coupon for the patch's clamp, the bare film's without one; only with a
    ``[clamp]`` table and no ``film.shrink_ratio`` override). A reading that fails is None.
    A one-axis pattern the lookup gives as the bend in a part (``reads_as_part``) also gets
    ``phi_arc``, the arc the patch bends (sim/caliper.py ``read_arc``).
    A bending pattern's own shrink and the neighbours' pull are what separate the two
    (docs/patterns.md, "What limits the domes")."""
    L = codes.patch_size_mm
    share = {k: area / (L * L) for k, area in film_areas(codes).items()}
    listed = [
        p
        for p in sorted(codes.patches, key=lambda q: q.key)
        if p.type != "flat" and (not p.clipped or share[p.key] >= MEASURED_FILM_SHARE)
    ]
    shrinks = patch_shrinks(fold, listed, codes.patch_size_mm)
    out = []
    for p, shrink in zip(listed, shrinks, strict=True):
        reading = read_patch(
            fold.mesh,
            fold.positions,
            p.center_mm,
            codes.patch_size_mm,
            p.axis_deg,
            p.type == "dual_axis",
        )
        row: dict[str, Any] = {
            "row": p.row,
            "col": p.col,
            **({"clipped": True, "film_share": round(share[p.key], 4)} if p.clipped else {}),
            "type": p.type,
            "phi_design": round(p.phi, 4),
            "phi_predicted": rounded_reading(reading.phi, 4),
            "depth_mm": rounded_reading(reading.depth_mm, 4),
            "width_mm": rounded_reading(reading.width_mm, 4),
            "shrink_predicted": rounded_reading(shrink, 5),
        }
        arc = part_arc(fold.mesh, fold.positions, codes, p)
        if arc is not None:
            row["phi_arc"] = rounded_reading(arc)
        # the clamp table describes the calibration's film, not one codes.json gives its own R
        if clamp is not None and codes.film.shrink_ratio is None:
            edge = (p.pattern.clamp_mm if p.pattern is not None else None) or 0.0
            row["shrink_design"] = round(clamp.shrink_for(edge), 5)
        out.append(row)
    return out


def frame_label(fold: Fold, k: int) -> str:
    """The caption of frame ``k`` of ``fold.gif``: its temperature and how far the shrink is."""
    if len(fold.temperatures_c) != len(fold.frames):
        return f"heating {100 * k // max(len(fold.frames) - 1, 1)} %"
    shrink = 100 * fold.fractions[k]
    return f"{fold.temperatures_c[k]:.1f} \N{DEGREE SIGN}C, {shrink:.0f} % of the shrink"


def write_fold_outputs(folder: Path, fold: Fold, title: str) -> None:
    """``folded.ply``, ``folded_mid.ply`` and ``fold.gif`` of a fold."""
    quads, kinds = boundary_quads(fold.mesh)
    tris = quads_to_triangles(quads)
    colors = np.concatenate([boundary_colors(kinds)] * 2)
    write_ply(folder / "folded.ply", fold.positions, tris)
    used, mid_tris = mid_surface(fold.mesh)
    write_ply(folder / "folded_mid.ply", fold.positions[used], mid_tris)
    bounds = screen_bounds(fold.frames)
    images = [
        render(f, tris, colors, bounds=bounds, title=f"{title}: {frame_label(fold, k)}")
        for k, f in enumerate(fold.frames)
    ]
    atomic_write_bytes(folder / "fold.gif", gif_bytes(images + [images[-1]] * 2))


def run_simulation_stage(
    folder: Path,
    codes: Codes,
    layout: Layout,
    calibration: Calibration,
    settings: SimSettings,
    progress: Progress,
    title: str,
    target: Path | None = None,
) -> dict[str, Any]:
    """Simulate, write the fold outputs and ``metrics.json`` into ``folder``; return the metrics.

    ``target`` is the target surface (PLY, mm), by default ``folder/target.ply`` where it exists.
    """
    import time

    started = time.monotonic()
    material = material_from_calibration(calibration, codes)
    profile = shrink_profile(calibration)
    fold = simulate_layout(layout, material, settings, progress, profile)
    write_fold_outputs(folder, fold, title)
    metrics: dict[str, Any] = {
        "hausdorff_mm": None,
        "alignment_rms_mm": None,
        "target": None,
        "iterations": fold.iterations,
        "converged": bool(fold.result.converged),
        "stalled": bool(fold.result.stalled),
        "seconds": round(time.monotonic() - started, 3),
        "element_mm": settings.element_mm,
        "material": {
            "shrink_ratio": material.shrink_ratio,
            "side_difference": material.side_difference,
            "resin_stiffness": material.resin_stiffness,
            "resin_shrink": material.resin_shrink,
            "poisson": material.poisson,
        },
        "heating": {
            "profile": profile.source,
            "temperature_c": [round(t, 2) for t in fold.temperatures_c],
            "shrink_fraction": [round(f, 4) for f in fold.fractions],
        },
        "patches": patch_metrics(
            codes,
            fold,
            None
            if calibration.clamp is None
            else calibration.clamp.for_patch_size(codes.patch_size_mm),
        ),
    }
    target = folder / "target.ply" if target is None else target
    if target.is_file():
        progress("metrics: aligning the fold to target.ply (ICP) and measuring the distance")
        metrics.update(target_metrics(folder, fold, target, title))
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=1) + "\n")
    return metrics


def hausdorff_json(dist: Distance) -> dict[str, float]:
    """``metrics.json``'s ``hausdorff_mm`` object (mm, rounded to 0.1 um)."""
    return {
        "max": round(dist.max_mm, 4),
        "mean": round(dist.mean_mm, 4),
        "rms": round(dist.rms_mm, 4),
    }


def error_map_png(dist: Distance, tris: NDArray[np.int64], title: str) -> bytes:
    """The aligned fold coloured by distance to the target (blue 0 - red max), as PNG bytes."""
    from shrinkfold.sim.output import distance_rgb, draw_colour_bar, png_bytes

    # blue (0) -> red (max), per vertex, averaged per triangle
    rgb_v = distance_rgb(dist.vertex_distance / max(dist.max_mm, 1e-9))
    image = render(
        dist.aligned,
        tris,
        rgb_v[tris].mean(axis=1),
        title=f"{title}: distance to target, blue 0 - red {dist.max_mm:.2f} mm",
    )
    draw_colour_bar(image, dist.max_mm)
    return png_bytes(image)


def target_metrics(folder: Path, fold: Fold, target: Path, title: str) -> dict[str, Any]:
    """Hausdorff figures against the target, ``error_map.png`` and ``sections.png``."""
    from shrinkfold.sim.metrics import fold_distance
    from shrinkfold.sim.sections import sections_png

    from shrinkfold.surface.loaders import ply

    surface = ply.load(target)  # a broken target.ply is one line naming it
    tV, tF = surface.vertices, surface.faces
    used, mid_tris = mid_surface(fold.mesh)
    dist = fold_distance(fold.positions[used], mid_tris, tV, tF)
    atomic_write_bytes(folder / "error_map.png", error_map_png(dist, mid_tris, title))
    atomic_write_bytes(folder / "sections.png", sections_png(dist.aligned, mid_tris, tV, tF, title))
    return {
        "hausdorff_mm": hausdorff_json(dist),
        "alignment_rms_mm": round(dist.alignment_rms_mm, 4),
        "target": "target.ply",
    }

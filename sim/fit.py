"""Fit the simulator's material parameters to coupon measurements (Table 2 or the user's own).

The fit uses the **one-axis rows only**; the dual-axis rows are predicted as a held-out check.
Each coupon is simulated exactly as printed by ``designs/coupons.py`` (one 10 mm patch, three
bars or a cross on the bottom side) and read with the same caliper as every other phi.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.caliper import CaliperReading, read_patch
from shrinkfold.sim.mesh import HexMesh, build_mesh
from shrinkfold.sim.model import Material, build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State

from shrinkfold.calibration import Calibration
from shrinkfold.codes import OFFSET_PARAM, Codes, Patch, PatchType, Pattern, Piece
from shrinkfold.layout import layout_from_codes

Array = NDArray[np.float64]

#: A lines coupon holds at least this many lines and is at least this many patches wide along
#: the axis: with one line, the coupon's free sides curl the bare film beside it as no part
#: does (on the gentle cylinder at 10 mm pitch: radius 14.7 mm read on a one-line coupon,
#: 12.2 on a three-line one, 12.2 in the part).
LINES_COUPON_MIN = 3
#: Patches along the axis of the strip :meth:`CouponSimulator.simulate_tile` reads the centre
#: one of, one patch across. For 10 mm lines it reads 0.137, a 3 x 3 tile 0.152, the inner
#: patches of the gentle cylinder built with them 0.143; the strip costs a third of the tile.
TILE = 3


@dataclass(frozen=True)
class CouponResult:
    ptype: str
    sample: str
    bar_width_mm: float
    measured_phi: float
    predicted: CaliperReading
    converged: bool

    @property
    def error(self) -> float:
        return self.predicted.phi - self.measured_phi


class CouponSimulator:
    """Simulates calibration coupons; keeps each coupon's last solution as a warm start."""

    def __init__(
        self,
        patch_size_mm: float,
        film_thickness_mm: float,
        resin_thickness_mm: float,
        element_mm: float = 0.25,
        max_iterations: int = 3000,
        tol: float = 1e-6,
    ) -> None:
        self.L = patch_size_mm
        self.t = film_thickness_mm
        self.r = resin_thickness_mm
        self.element_mm = element_mm
        self.max_iterations = max_iterations
        self.tol = tol
        self._warm: dict[tuple[str, float], Array] = {}

    def simulate(
        self, ptype: str, width_mm: float, material: Material
    ) -> tuple[CaliperReading, bool]:
        """A Table 2 coupon: three bars or a cross of ``width_mm`` (0 = uncoated)."""
        dual = ptype == "dual_axis"
        pattern = (
            Pattern("cross" if dual else "bars", "bottom", width_mm) if width_mm > 0 else Pattern()
        )
        return self.simulate_pattern(ptype, pattern, material, key=(ptype, round(width_mm, 6)))

    def simulate_pattern(
        self,
        ptype: str,
        pattern: Pattern,
        material: Material,
        key: tuple[str, float] | None = None,
    ) -> tuple[CaliperReading, bool]:
        """One coupon of ``pattern`` (bottom side, orientation up) read with the caliper.

        ``key`` names the coupon for warm starts across material changes (None: cold start).
        """
        dual = ptype == "dual_axis"
        center = (self.L / 2, self.L / 2)
        if pattern.line_pitch_mm is not None:
            mesh, center = self._lines_mesh(pattern)
        else:
            mesh = self._coupon_mesh("dual_axis" if dual else "one_axis", pattern)
        solver = ShapeMatchingSolver(build_model(mesh, material))
        start = self._warm.get(key) if key is not None else None
        if start is None or start.shape != mesh.vertices.shape:
            start = mesh.vertices
        # the tolerance is relative to the flat sheet's gradient, as for a cold solve: relative
        # to a warm start's (small) one it would tighten with every evaluation of a fit
        result = solver.solve(
            State(start),
            max_iterations=self.max_iterations,
            tol=self.tol,
            grad_reference=solver.gradient_norm(mesh.vertices),
        )
        if key is not None:
            self._warm[key] = result.state.positions
        reading = read_patch(mesh, result.state.positions, center, self.L, 0.0, dual)
        return reading, result.converged

    def simulate_clamp(self, edge_mm: float, material: Material) -> tuple[float, bool]:
        """The linear in-plane shrink of one coupon with a two-sided clamp of ``edge_mm`` (0 =
        bare) and no other resin: sqrt(folded / flat mid-surface area)."""
        from shrinkfold.codes import CLAMP_PARAM

        pattern = Pattern(params={CLAMP_PARAM: edge_mm} if edge_mm > 0 else {})
        shrink, _, converged = self.simulate_shrink(pattern, material)
        return shrink, converged

    def simulate_shrink(
        self, pattern: Pattern, material: Material, ptype: PatchType = "dual_axis"
    ) -> tuple[float, CaliperReading, bool]:
        """One coupon of ``pattern`` (orientation up), solved cold: its linear in-plane shrink
        sqrt(folded / flat film mid-surface area), its caliper reading, and whether it
        converged. A bending pattern's own shrink is what the clamp table (bare coupons)
        leaves out (docs/patterns.md, "What limits the domes"). Lines patterns
        (``params.line_pitch_mm``) need their own coupon (:meth:`simulate_pattern`) and are
        refused."""
        from shrinkfold.sim.output import mid_surface_areas

        if pattern.line_pitch_mm is not None:
            raise ValueError("simulate_shrink: a lines pattern needs its own coupon")
        mesh = self._coupon_mesh(ptype, pattern)
        solver = ShapeMatchingSolver(build_model(mesh, material))
        result = solver.solve(
            State(mesh.vertices), max_iterations=self.max_iterations, tol=self.tol
        )
        _, flat, folded = mid_surface_areas(mesh, result.state.positions)
        centre = (self.L / 2, self.L / 2)
        reading = read_patch(
            mesh, result.state.positions, centre, self.L, 0.0, ptype == "dual_axis"
        )
        return math.sqrt(folded.sum() / flat.sum()), reading, result.converged

    def simulate_tile(self, pattern: Pattern, material: Material) -> tuple[float, bool]:
        """The phi a one-axis ``pattern`` bends a part to: a strip of TILE patches of it along
        the axis (lines phased to run on, :func:`~shrinkfold.layout.phase_lines`), the centre
        patch read as the arc it bends (:func:`~shrinkfold.sim.caliper.read_arc`, thickness
        film + resin).

        A coupon's caliper reading is not that figure: a bend gathered under a short bar reads
        deeper than the same turning spread evenly, and a coupon's free ends curl as no patch
        inside a part does (docs/patterns.md, "Lines")."""
        from shrinkfold.sim.caliper import read_arc

        from shrinkfold.codes import FilmSettings
        from shrinkfold.layout import phase_lines

        L = self.L
        patches = tuple(
            Patch(0, j, ((j + 0.5) * L, L / 2), "one_axis", 0.0, 0.1, "up", pattern=pattern)
            for j in range(TILE)
        )
        codes = phase_lines(Codes(L, patches, film=FilmSettings(self.t, self.r)))
        mesh = build_mesh(layout_from_codes(codes), self.element_mm)
        solver = ShapeMatchingSolver(build_model(mesh, material))
        result = solver.solve(
            State(mesh.vertices), max_iterations=self.max_iterations, tol=self.tol
        )
        centre = (TILE * L / 2, L / 2)
        phi = read_arc(mesh, result.state.positions, centre, L, 0.0, self.t + self.r)
        return phi, result.converged

    def _lines_mesh(self, pattern: Pattern) -> tuple[HexMesh, tuple[float, float]]:
        """The coupon of a lines pattern (pitch p) and the centre to read it at: L across the
        axis, as every coupon, and k p along it (k = max(3, ceil(3 L / p)) lines, p / 2 from each
        edge), so that every line read has the film a part gives it on both sides."""
        from shrinkfold.codes import FilmSettings
        from shrinkfold.layout import line_phase

        pitch = float(pattern.line_pitch_mm or 0.0)
        k = max(LINES_COUPON_MIN, math.ceil(LINES_COUPON_MIN * self.L / pitch - 1e-9))
        half = k * pitch / 2
        outline = (Piece(((-half, 0.0), (half, 0.0), (half, self.L), (-half, self.L))),)
        shift = pitch / 2 if k % 2 == 0 else 0.0  # even k: no line on the coupon's edge
        patches = []
        for j in range(math.ceil(2 * half / self.L - 1e-9)):
            c = (-half + (j + 0.5) * self.L, self.L / 2)
            du = round(line_phase(c[0] + shift, pitch), 6)
            params = {**pattern.params, OFFSET_PARAM: [du, 0.0]}
            placed = replace(pattern, params=params)
            patches.append(Patch(0, j, c, "one_axis", 0.0, 0.1, "up", pattern=placed))
        codes = Codes(self.L, tuple(patches), film=FilmSettings(self.t, self.r), outline=outline)
        return build_mesh(layout_from_codes(codes), self.element_mm), (0.0, self.L / 2)

    def _coupon_mesh(self, ptype: PatchType, pattern: Pattern) -> HexMesh:
        """The hex mesh of one L x L coupon of ``ptype`` carrying ``pattern`` (orientation up)."""
        from shrinkfold.codes import FilmSettings

        patch = Patch(0, 0, (self.L / 2, self.L / 2), ptype, 0.0, 0.1, "up", pattern=pattern)
        codes = Codes(self.L, (patch,), film=FilmSettings(self.t, self.r))
        return build_mesh(layout_from_codes(codes), self.element_mm)


def predict_rows(
    calibration: Calibration,
    material: Material,
    simulator: CouponSimulator,
    types: Sequence[str] = ("one_axis", "dual_axis"),
) -> list[CouponResult]:
    """Simulate every row of ``calibration`` of the given types."""
    out = []
    for ptype in types:
        curve = calibration.curve(ptype)
        for sample, width, phi in zip(curve.samples, curve.widths_mm, curve.phis, strict=True):
            reading, converged = simulator.simulate(ptype, width, material)
            out.append(CouponResult(ptype, sample, width, phi, reading, converged))
    return out


def fit_material(
    calibration: Calibration,
    start: Material,
    simulator: CouponSimulator,
    max_evaluations: int = 60,
    progress: Callable[[str], None] | None = None,
) -> tuple[Material, list[CouponResult]]:
    """Least-squares fit of (shrink ratio, resin stiffness, side difference) on one-axis rows.

    Nelder-Mead on (R, log10 stiffness, side difference); each evaluation simulates the one-axis
    coupons to convergence (warm-started from the previous evaluation).
    """
    from scipy.optimize import minimize

    def material(p: Array) -> Material:
        return replace(
            start,
            shrink_ratio=float(np.clip(p[0], 0.5, 0.999)),
            resin_stiffness=float(10 ** np.clip(p[1], -1, 3)),
            side_difference=float(np.clip(p[2], -0.05, 0.05)),
        )

    evaluations = 0

    def cost(p: Array) -> float:
        nonlocal evaluations
        evaluations += 1
        rows = predict_rows(calibration, material(p), simulator, ("one_axis",))
        value = float(sum(r.error**2 for r in rows))
        if progress is not None:
            worst = max(abs(r.error) for r in rows)
            m = material(p)
            progress(
                f"fit {evaluations}/{max_evaluations}: R {m.shrink_ratio:.4f} stiffness "
                f"{m.resin_stiffness:.3g} side {m.side_difference:+.4f}: worst one-axis error "
                f"{worst:.4f}"
            )
        return value

    x0 = np.array(
        [start.shrink_ratio, math.log10(max(start.resin_stiffness, 1e-3)), start.side_difference]
    )
    result = minimize(
        cost,
        x0,
        method="Nelder-Mead",
        options={
            "maxfev": max_evaluations,
            "xatol": 1e-4,
            "fatol": 1e-7,
            "initial_simplex": x0 + np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.2, 0], [0, 0, 0.005]]),
        },
    )
    best = material(result.x)
    return best, predict_rows(calibration, best, simulator)


def results_table(results: Sequence[CouponResult]) -> str:
    """Measured vs predicted, one line per row, the fitted and held-out rows marked."""
    lines = [
        f"{'type':<10}{'row':>4}{'l (mm)':>8}{'measured':>10}{'predicted':>11}{'error':>8}  role"
    ]
    for r in results:
        role = "fitted" if r.ptype == "one_axis" else "held out"
        note = "" if r.converged else " (not converged)"
        lines.append(
            f"{r.ptype:<10}{r.sample:>4}{r.bar_width_mm:>8.2f}{r.measured_phi:>10.3f}"
            f"{r.predicted.phi:>11.3f}{r.error:>+8.3f}  {role}{note}"
        )
    return "\n".join(lines)

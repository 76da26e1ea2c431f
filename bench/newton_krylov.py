"""Whether a Newton-Krylov step on the exact Hessian beats the shipped L-BFGS: the benchmark
film (or a ROWS x COLS strip of its patches) solved cold by a trust-region Newton method whose
steps come from Steihaug's truncated conjugate gradients on the exact (unprojected) Hessian,
preconditioned by the solver's two-level H0, against the shipped solve of the same film.

Session 20 measured that an exact-Hessian Newton method folds the 1 x 10 strip in a third of
L-BFGS's steps, with a direct factor that does not scale. This measures the scalable form: the
Hessian applied matrix-free per element (L x less the twist and area factors of
``sim/hessian.py``, taken exact), negative curvature followed to the trust region's edge, the
trust region in the preconditioner's norm, forcing term min(0.5, sqrt(|g| / |g0|)), the same
stop as the solver (gradient below 1e-6 of the flat sheet's). The Hessian product is numpy,
not a compiled kernel, so compare counts (steps, products, preconditioner applications) and the
time split rather than the total. Prints figures; never fails on time.

    python bench/newton_krylov.py --rows 1 --cols 10 [--precond-every 5] [--shipped]
    python bench/newton_krylov.py --size-mm 50
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim import kernels
from shrinkfold.sim.hessian import softened_factors
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State
from shrinkfold.sim.stage import material_from_calibration
from sim_bench import PATCH_MM, benchmark_codes  # bench/ is the script's own folder

from shrinkfold.calibration import load_calibration
from shrinkfold.layout import layout_from_codes

Array = NDArray[np.float64]


class TrustRegionNewton:
    """Steihaug-CG trust-region Newton on the solver's energy E (f = E, grad 2 (L x - b)).

    Args:
        solver: the shipped solver of the film (its energy, gradient, L and two-level H0).
        precond_every: refresh the two-level preconditioner every this many steps.
    """

    def __init__(self, solver: ShapeMatchingSolver, precond_every: int = 5) -> None:
        self.solver = solver
        self.precond_every = precond_every
        parts = ("evaluations", "hessian_factors", "hessian_products")
        self.seconds = dict.fromkeys((*parts, "precond_refresh", "precond_apply"), 0.0)
        self.counts = dict.fromkeys(("evaluations", "hessian_products", "precond_refresh"), 0)
        self._factors = np.zeros((0, 24, 0))
        self._precond: Callable[[Array], Array] = lambda r: r

    def value_gradient(self, x: Array) -> tuple[float, Array]:
        """E and its gradient (n, 3) at positions ``x`` (n, 3) mm."""
        started = time.perf_counter()
        _, energy, weighted = self.solver._energy(x)
        gradient, work = np.empty_like(x), np.empty_like(x)
        self.solver._gradient(x, weighted, gradient, work)
        self.seconds["evaluations"] += time.perf_counter() - started
        self.counts["evaluations"] += 1
        return energy, 2.0 * gradient

    def linearise(self, x: Array, step: int) -> None:
        """The exact Hessian's per-element factors at ``x``; the preconditioner when due."""
        started = time.perf_counter()
        corners = self.solver.centred_corners(x, slice(None))
        model = self.solver.model
        weights = self.solver.weights
        self._factors = softened_factors(corners, model.targets, weights, False, model.area)
        self.seconds["hessian_factors"] += time.perf_counter() - started
        if step % self.precond_every == 0:
            started = time.perf_counter()
            self._precond = self.solver.two_level_inverse(x)
            self.seconds["precond_refresh"] += time.perf_counter() - started
            self.counts["precond_refresh"] += 1

    def hessian_product(self, v: Array) -> Array:
        """The exact Hessian of E times ``v`` (n, 3): 2 (L v - sum_e B_e B_e^T v_e)."""
        started = time.perf_counter()
        out = np.empty_like(v)
        if kernels.AVAILABLE:
            kernels.csr_product(self.solver._L_products, v, out)
        else:
            out[:] = self.solver._L_products @ v
        B = self._factors
        corners = np.take(v, self.solver.hexes, axis=0).reshape(len(B), 24)
        softened = np.einsum("mkr,mr->mk", B, np.einsum("mkr,mk->mr", B, corners))
        out -= self.solver.scatter_corners(softened.reshape(-1, 8, 3))
        self.seconds["hessian_products"] += time.perf_counter() - started
        self.counts["hessian_products"] += 1
        return 2.0 * out

    def precondition(self, r: Array) -> Array:
        started = time.perf_counter()
        z = 0.5 * self._precond(r)  # H0 approximates half the Hessian
        self.seconds["precond_apply"] += time.perf_counter() - started
        return z

    def steihaug(
        self, g: Array, radius: float, forcing: float, max_cg: int
    ) -> tuple[Array, Array, str]:
        """A step p within ``radius`` (preconditioner norm), H p, and how CG stopped."""
        p, Hp, r = np.zeros_like(g), np.zeros_like(g), g.copy()
        z = self.precondition(r)
        d = -z
        rz = float(np.vdot(r, z))
        pMp, pMd, dMd = 0.0, 0.0, rz  # |p|_M^2, <p, d>_M, |d|_M^2 by recurrence
        target = forcing * float(np.linalg.norm(g))

        def to_edge() -> float:
            b, c = 2.0 * pMd, pMp - radius**2
            return float((-b + np.sqrt(max(b * b - 4.0 * dMd * c, 0.0))) / (2.0 * dMd))

        for _ in range(max_cg):
            Hd = self.hessian_product(d)
            curvature = float(np.vdot(d, Hd))
            if curvature <= 0.0:
                tau = to_edge()
                return p + tau * d, Hp + tau * Hd, "negative curvature"
            alpha = rz / curvature
            if pMp + 2.0 * alpha * pMd + alpha**2 * dMd >= radius**2:
                tau = to_edge()
                return p + tau * d, Hp + tau * Hd, "trust edge"
            pMp += 2.0 * alpha * pMd + alpha**2 * dMd
            p += alpha * d
            Hp += alpha * Hd
            r += alpha * Hd
            if np.linalg.norm(r) <= target:
                return p, Hp, "forcing"
            z = self.precondition(r)
            rz_new = float(np.vdot(r, z))
            beta, rz = rz_new / rz, rz_new
            pMd = beta * (pMd + alpha * dMd)
            dMd = rz + beta**2 * dMd
            d = -z + beta * d
        return p, Hp, "cg cap"

    def solve(
        self, x0: Array, tol: float = 1e-6, max_steps: int = 3000, max_cg: int = 50
    ) -> tuple[Array, int, bool, float, dict[str, int]]:
        """Positions, steps, converged, final E and how the CG solves stopped."""
        x = x0.copy()
        f, g = self.value_gradient(x)
        g0 = float(np.linalg.norm(g))
        radius = -1.0
        stops: dict[str, int] = {}
        for step in range(max_steps):
            g_norm = float(np.linalg.norm(g))
            if g_norm <= tol * g0:
                return x, step, True, f, stops
            self.linearise(x, step)
            if radius < 0.0:
                radius = float(np.sqrt(np.vdot(g, self.precondition(g))))
            p, Hp, how = self.steihaug(g, radius, min(0.5, np.sqrt(g_norm / g0)), max_cg)
            stops[how] = stops.get(how, 0) + 1
            predicted = -(float(np.vdot(g, p)) + 0.5 * float(np.vdot(p, Hp)))
            f_new, g_new = self.value_gradient(x + p)
            rho = (f - f_new) / predicted if predicted > 0.0 else -1.0
            if rho < 0.25:
                radius *= 0.25
            elif rho > 0.75 and how in ("trust edge", "negative curvature"):
                radius *= 2.0
            if rho > 1e-4:
                x, f, g = x + p, f_new, g_new
        return x, max_steps, False, f, stops


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=1)
    parser.add_argument("--cols", type=int, default=10)
    parser.add_argument("--size-mm", type=float, default=None, help="a square film instead")
    parser.add_argument("--element-mm", type=float, default=0.5)
    parser.add_argument("--max-cg", type=int, default=50)
    parser.add_argument("--precond-every", type=int, default=5)
    parser.add_argument("--shipped", action="store_true", help="solve with the shipped L-BFGS")
    args = parser.parse_args()
    if args.size_mm is not None:
        args.rows = args.cols = max(1, round(args.size_mm / PATCH_MM))
    if args.rows < 1 or args.cols < 1 or args.max_cg < 1 or args.precond_every < 1:
        parser.error("--rows, --cols, --max-cg and --precond-every must be at least 1")
    codes = benchmark_codes(PATCH_MM, args.rows, args.cols)
    mesh = build_mesh(layout_from_codes(codes), args.element_mm, coverage="centre")
    solver = ShapeMatchingSolver(build_model(mesh, material_from_calibration(load_calibration())))
    film = np.unique(mesh.hexes[mesh.kind == 0].reshape(-1))
    started = time.perf_counter()
    figures: dict[str, object] = {"rows": args.rows, "cols": args.cols, "elements": mesh.n_elements}
    if args.shipped:
        result = solver.solve(State(mesh.vertices), max_iterations=5000, tol=1e-6, hessian_every=-1)
        x, steps, converged = result.state.positions, result.iterations, result.converged
        energy = result.energy[-1]
        figures["method"] = "shipped L-BFGS, two-level H0"
    else:
        newton = TrustRegionNewton(solver, args.precond_every)
        x, steps, converged, energy, stops = newton.solve(mesh.vertices, max_cg=args.max_cg)
        figures["method"] = f"Steihaug-CG Newton, exact Hessian, H0 every {args.precond_every}"
        figures["counts"] = newton.counts
        figures["cg_stops"] = stops
        figures["split_s"] = {k: round(v, 2) for k, v in newton.seconds.items()}
    figures.update(
        steps=steps,
        converged=bool(converged),
        energy=round(float(energy), 6),
        seconds=round(time.perf_counter() - started, 2),
        z_span_mm=round(float(np.ptp(x[film, 2])), 3),
    )
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())

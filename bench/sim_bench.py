"""Fold-simulator benchmark (CONTRACT): an S x S mm film of 10 mm one-axis patches, each with
three 1.0 mm bars on the bottom side at 1/6, 1/2, 5/6 of the patch, bars along y where row + col
is even and along x where it is odd; solved cold to convergence (gradient norm below 1e-6 of its
initial value). Prints figures; never fails on time.

    python bench/sim_bench.py --size-mm 100 --element-mm 0.5 [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State
from shrinkfold.sim.stage import material_from_calibration

from shrinkfold.calibration import load_calibration
from shrinkfold.codes import Codes, FilmSettings, Patch, Pattern
from shrinkfold.layout import layout_from_codes

PATCH_MM = 10.0


def benchmark_codes(size_mm: float, rows: int | None = None, cols: int | None = None) -> Codes:
    """The benchmark film's codes: S x S mm, or ``rows`` x ``cols`` of its 10 mm patches."""
    cal = load_calibration()
    n = max(1, round(size_mm / PATCH_MM))
    patches = []
    for r in range(n if rows is None else rows):
        for c in range(n if cols is None else cols):
            axis = 0.0 if (r + c) % 2 == 0 else 90.0  # axis 0: bars run along y
            patches.append(
                Patch(
                    r,
                    c,
                    ((c + 0.5) * PATCH_MM, (r + 0.5) * PATCH_MM),
                    "one_axis",
                    axis,
                    0.238,
                    "up",
                    pattern=Pattern("bars", "bottom", 1.0, count=3),
                )
            )
    return Codes(
        PATCH_MM, tuple(patches), film=FilmSettings(cal.film_thickness_mm, cal.resin_thickness_mm)
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size-mm", type=float, default=20.0)
    parser.add_argument("--element-mm", type=float, default=0.5)
    parser.add_argument("--max-iterations", type=int, default=5000)
    parser.add_argument(
        "--method", choices=["lbfgs", "anderson"], default=None, help="default: the solver's"
    )
    parser.add_argument(
        "--hessian-every",
        type=int,
        default=-1,
        help="L-BFGS's H0: 0 = L^-1, k = a Newton-type inverse refreshed every k steps, "
        "-1 (default) = refreshed when the steps since cost twice the refresh (in energy "
        "evaluations)",
    )
    parser.add_argument(
        "--newton",
        choices=["two-level", "full"],
        default="two-level",
        help="the Newton-type H0: the projected Hessian on 2 mm cells plus diag(L)^-1, or the "
        "full one",
    )
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--progress", type=int, default=0, help="print the gradient every K steps to stderr"
    )
    args = parser.parse_args()
    started = time.perf_counter()
    cal = load_calibration()
    layout = layout_from_codes(benchmark_codes(args.size_mm))
    mesh = build_mesh(layout, args.element_mm, coverage="centre")  # CONTRACT benchmark rule
    model = build_model(mesh, material_from_calibration(cal))
    solver = ShapeMatchingSolver(model)
    method: dict[str, object] = {} if args.method is None else {"method": args.method}
    if args.progress > 0:
        every = args.progress
        t0 = time.perf_counter()

        def report(it: int, energy: float, grad: float) -> None:
            if it % every == 0:
                print(
                    f"step {it}: E {energy:.6g}, |G| {grad:.3g}, {time.perf_counter() - t0:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )

        method["callback"] = report
    result = solver.solve(
        State(mesh.vertices),
        max_iterations=args.max_iterations,
        tol=1e-6,
        hessian_every=args.hessian_every,
        newton=args.newton,
        **method,
    )
    total = time.perf_counter() - started
    z = result.state.positions[:, 2]
    film = mesh.hexes[mesh.kind == 0].reshape(-1)
    figures = {
        "size_mm": args.size_mm,
        "element_mm": args.element_mm,
        "layers": len(np.unique(mesh.zeta[:, 0])),
        "vertices": mesh.n_vertices,
        "elements": mesh.n_elements,
        # set-up: L's assembly, and its factorisation where the method made one
        "factor_s": round(solver.timings["factor"], 3),
        "ms_per_iter": round(1000 * (result.seconds / max(result.iterations, 1)), 2),
        "iterations": result.iterations,
        "converged": bool(result.converged),
        "total_s": round(total, 2),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "z_span_mm": round(float(np.ptp(z[film])), 3),
        "split_s": {k: round(v, 3) for k, v in result.timings.items()},
        "backend": solver.factor_backend,
        "method": args.method or "default",
        "hessian_every": args.hessian_every,
        "newton": args.newton if args.hessian_every else "none",
    }
    if not args.json:
        for k, v in figures.items():
            print(f"{k:>12}: {v}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())

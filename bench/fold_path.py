"""What a cold solve's steps are spent on: the benchmark film's patches in a ROWS x COLS strip,
solved as ``bench/sim_bench.py`` solves them, with each accepted step's rotation measured.

Prints, every tenth of the solve, the energy, the gradient (relative to the first) and how far
the elements turned in that step: the largest turn, the 90th percentile, and the best-fit rigid
turn of the whole film (which a free rotation about the pins would show). ``--png`` draws the
film at a few steps, so the slow part of the path can be seen (on a 1 x 10 strip: the patches
curl in about 30 steps, then the strip rolls into a ring over 300 more, turning 1-2 degrees a
step). Prints figures; never fails on time.

    python bench/fold_path.py --rows 1 --cols 10 [--png strip.png] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import build_model
from shrinkfold.sim.solver import ShapeMatchingSolver, State
from shrinkfold.sim.stage import material_from_calibration
from sim_bench import PATCH_MM, benchmark_codes  # bench/ is the script's own folder

from shrinkfold.calibration import load_calibration
from shrinkfold.layout import layout_from_codes

Array = NDArray[np.float64]

#: Steps at which ``--png`` draws the film (and the converged fold).
SNAPSHOT_STEPS = (1, 30, 100, 200, 300)


def element_frames(positions: Array, hexes: NDArray[np.int64]) -> tuple[Array, Array]:
    """Each element's bottom-edge direction and bottom-face normal, (m, 3) unit vectors."""
    a = positions[hexes[:, 1]] - positions[hexes[:, 0]]
    b = positions[hexes[:, 3]] - positions[hexes[:, 0]]
    a /= np.linalg.norm(a, axis=1)[:, None]
    normal = np.cross(a, b)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return a, normal


def turn_deg(before: tuple[Array, Array], after: tuple[Array, Array]) -> Array:
    """(m,) degrees: the larger of the turns of each element's edge and normal."""
    turns = [
        np.degrees(np.arccos(np.clip(np.einsum("mi,mi->m", u, v), -1.0, 1.0)))
        for u, v in zip(before, after, strict=True)
    ]
    return np.asarray(np.maximum(*turns))


def rigid_turn_deg(before: Array, after: Array) -> float:
    """Degrees: the best-fit rotation (Kabsch) taking ``before`` (n, 3) to ``after``."""
    p, q = before - before.mean(axis=0), after - after.mean(axis=0)
    u, _, vt = np.linalg.svd(p.T @ q)
    rotation = (u @ vt).T
    cosine = (np.trace(rotation) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def draw(
    snapshots: list[tuple[str, Array]], film: NDArray[np.int64], rest: Array, png: Path
) -> None:
    """The film's vertices at each snapshot, coloured by their rest x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    rows = -(-len(snapshots) // cols)
    fig = plt.figure(figsize=(5 * cols, 4.2 * rows))
    keep = film[:: max(1, len(film) // 3000)]
    for i, (title, positions) in enumerate(snapshots):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        p = positions[keep]
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.4, c=rest[keep, 0], cmap="viridis")
        ax.set_title(title)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_box_aspect(tuple(float(max(np.ptp(p[:, k]), 1.0)) for k in range(3)))
    fig.tight_layout()
    tmp = png.with_name(png.name + ".tmp.png")
    fig.savefig(tmp, dpi=64)
    plt.close(fig)
    from PIL import Image

    with Image.open(tmp) as image:  # a palette of 64 colours: a third of the bytes
        image.convert("RGB").quantize(colors=64).save(tmp)
    tmp.replace(png)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=1)
    parser.add_argument("--cols", type=int, default=10)
    parser.add_argument("--element-mm", type=float, default=0.5)
    parser.add_argument("--max-iterations", type=int, default=5000)
    parser.add_argument("--png", type=Path, default=None, help="draw the film at a few steps")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.rows < 1 or args.cols < 1:
        parser.error(f"--rows {args.rows} --cols {args.cols}: both must be at least 1")
    cal = load_calibration()
    codes = benchmark_codes(PATCH_MM, args.rows, args.cols)
    mesh = build_mesh(layout_from_codes(codes), args.element_mm, coverage="centre")
    solver = ShapeMatchingSolver(build_model(mesh, material_from_calibration(cal)))
    film = np.unique(mesh.hexes[mesh.kind == 0].reshape(-1))
    turns: list[tuple[float, float, float]] = []
    snapshots: list[tuple[str, Array]] = []
    previous: dict[str, object] = {}
    measure = solver._gradient  # called once per accepted step, at the accepted positions

    def measured(positions: Array, *rest: Array) -> Array:
        frames = element_frames(positions, mesh.hexes)
        if previous:
            turn = turn_deg(previous["frames"], frames)  # type: ignore[arg-type]
            rigid = rigid_turn_deg(previous["positions"], positions)  # type: ignore[arg-type]
            turns.append((float(turn.max()), float(np.percentile(turn, 90)), rigid))
            if args.png is not None and len(turns) in SNAPSHOT_STEPS:
                snapshots.append((f"step {len(turns)}", positions.copy()))
        previous["frames"], previous["positions"] = frames, positions.copy()
        return measure(positions, *rest)

    solver._gradient = measured  # type: ignore[method-assign,assignment]
    started = time.perf_counter()
    result = solver.solve(
        State(mesh.vertices), max_iterations=args.max_iterations, tol=1e-6, hessian_every=-1
    )
    seconds = time.perf_counter() - started
    table = np.array(turns) if turns else np.zeros((0, 3))
    every = max(1, len(table) // 10)
    path = []
    for k in range(0, len(table), every):
        path.append(
            {
                "step": k + 1,
                "energy": round(result.energy[k + 1], 6),
                "gradient": float(f"{result.grad_norm[k + 1] / result.grad_norm[0]:.3g}"),
                "turn_max_deg": round(float(table[k, 0]), 2),
                "turn_p90_deg": round(float(table[k, 1]), 2),
                "rigid_turn_deg": round(float(table[k, 2]), 3),
            }
        )
        if not args.json:
            r = path[-1]
            print(
                f"step {r['step']:>5}  E {r['energy']:.6f}  |G|/|G0| {r['gradient']:.2e}  "
                f"turn max {r['turn_max_deg']:6.2f}  p90 {r['turn_p90_deg']:6.2f}  "
                f"rigid {r['rigid_turn_deg']:.3f} deg"
            )
    if args.png is not None:
        snapshots.append((f"converged, step {result.iterations}", result.state.positions))
        draw(snapshots, film, mesh.vertices, args.png)
    figures = {
        "rows": args.rows,
        "cols": args.cols,
        "elements": mesh.n_elements,
        "iterations": result.iterations,
        "converged": bool(result.converged),
        "seconds": round(seconds, 2),
        "energy": round(result.energy[-1], 6),
        "turn_total_max_deg": round(float(table[:, 0].sum()), 1),
        "z_span_mm": round(float(np.ptp(result.state.positions[film, 2])), 3),
        "path": path,
    }
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""manifold3d checks of the CAD bodies: closed 2-manifolds, volumes equal to layout area x height.

build123d tessellates every face with its own vertices; they are merged before the mesh goes to
manifold3d, or every edge would look open (FACTS).
"""

from __future__ import annotations

import manifold3d as mf
import numpy as np
from numpy.typing import NDArray
from shrinkfold.cad.sheet import BODY_Z, SheetBodies

from shrinkfold.checks import Check
from shrinkfold.layout import Layout
from shrinkfold.rules import VOLUME_RTOL

#: Tessellation tolerance for the check, mm, and the grid vertices are merged on.
TESSELLATION_MM = 1e-3
MERGE_DECIMALS = 7


def merged_mesh(shape: object) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Tessellate a build123d shape into (V (n, 3) float64 mm, F (m, 3) int64), vertices merged."""
    verts, tris = shape.tessellate(TESSELLATION_MM)  # type: ignore[attr-defined]
    V = np.array([[v.X, v.Y, v.Z] for v in verts], dtype=np.float64).reshape(-1, 3)
    F = np.array(tris, dtype=np.int64).reshape(-1, 3)
    unique, inverse = np.unique(V.round(MERGE_DECIMALS), axis=0, return_inverse=True)
    F = inverse.reshape(-1)[F]
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    return unique, F[keep]


def to_manifold(V: NDArray[np.float64], F: NDArray[np.int64]) -> mf.Manifold:
    mesh = mf.Mesh(vert_properties=V.astype(np.float32), tri_verts=F.astype(np.uint32))
    return mf.Manifold(mesh)


def manifold_checks(bodies: SheetBodies, layout: Layout) -> tuple[list[Check], dict[str, float]]:
    """Check each body; return the checks and the measured volumes (mm^3) per body name."""
    checks: list[Check] = []
    volumes: dict[str, float] = {}
    for name, body in bodies.items():
        V, F = merged_mesh(body)
        manifold = to_manifold(V, F)
        status = manifold.status()
        if status != mf.Error.NoError:
            checks.append(Check("manifold", False, f"body {name}: manifold3d status {status.name}"))
            continue
        volume = manifold.volume()
        volumes[name] = volume
        side = BODY_Z[name]
        area = layout.film_area if side == "film" else layout.resin_area(side)
        expected = area * layout.thickness(side)
        rel = abs(volume - expected) / expected if expected else abs(volume)
        checks.append(
            Check(
                "manifold",
                True,
                f"body {name}: closed manifold, {manifold.num_tri()} triangles, "
                f"{len(manifold.decompose())} solids",
            )
        )
        checks.append(
            Check(
                "volume",
                rel <= VOLUME_RTOL,
                f"body {name}: {volume:.4f} mm^3 against layout area x thickness "
                f"{expected:.4f} mm^3 ({rel * 100:.4f} %, limit {VOLUME_RTOL * 100:g} %)",
            )
        )
    return checks, volumes

"""Metro (MeshLab's Hausdorff distance filter, the paper's tool) on pairs of meshes, as JSON.

Run as its own process (pymeshlab ships its own Qt, which must not share a process with OCP or
FreeCAD; FACTS):

    python tests/sim/metro_distance.py PAIRS.json

``PAIRS.json`` is a list of ``{"a": "a.ply", "b": "b.ply"}``; the meshes are compared as they lie
(no alignment). Each direction samples every vertex of the sampled mesh plus
``ceil(area / 0.25 mm^2)`` area-uniform face samples (CONTRACT: at least one per 0.25 mm^2; the
same rule as shrinkfold's own sampling), with no distance cut-off. Prints one JSON list, per
pair: ``max`` (the larger one-sided maximum), ``mean`` and ``rms`` pooled over the samples of
both directions (mm, as CONTRACT's ``hausdorff_mm``), and the raw ``forward`` (a sampled against
b) and ``backward`` results.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import pymeshlab  # type: ignore[import-untyped]

SAMPLE_AREA_MM2 = 0.25


def _filter(ms: Any, sampled: int, target: int, far: float, **sampling: Any) -> dict[str, float]:
    result = ms.get_hausdorff_distance(
        sampledmesh=sampled,
        targetmesh=target,
        savesample=False,
        sampleedge=False,
        maxdist=pymeshlab.PureValue(far),
        **sampling,
    )
    return {k: float(v) for k, v in result.items()}


def one_sided(ms: Any, sampled: int, target: int, far: float) -> dict[str, float]:
    """Metro from mesh ``sampled`` to mesh ``target`` of the MeshSet ``ms`` (mm).

    The samples are shrinkfold's (``sample_surface``): every vertex, plus ceil(area / 0.25 mm^2)
    area-uniform face samples; Metro takes them in two runs (vertices, faces), pooled here.
    """
    ms.set_current_mesh(sampled)
    area = float(ms.get_geometric_measures()["surface_area"])
    vertices = ms.current_mesh().vertex_number()
    faces = max(math.ceil(area / SAMPLE_AREA_MM2), 1)
    v = _filter(ms, sampled, target, far, samplevert=True, sampleface=False, samplenum=vertices)
    f = _filter(ms, sampled, target, far, samplevert=False, sampleface=True, samplenum=faces)
    n_v, n_f = v["n_samples"], f["n_samples"]
    n = n_v + n_f
    return {
        "max": max(v["max"], f["max"]),
        "mean": (v["mean"] * n_v + f["mean"] * n_f) / n,
        "RMS": math.sqrt((v["RMS"] ** 2 * n_v + f["RMS"] ** 2 * n_f) / n),
        "n_samples": n,
        "n_face_samples": n_f,
        "area_mm2": area,
    }


def metro(a: str, b: str) -> dict[str, Any]:
    """Both directions between the meshes in files ``a`` and ``b``, pooled like CONTRACT's."""
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(a)
    ms.load_new_mesh(b)
    far = 10.0 * (ms.mesh(0).bounding_box().diagonal() + ms.mesh(1).bounding_box().diagonal())
    fwd = one_sided(ms, 0, 1, far)
    bwd = one_sided(ms, 1, 0, far)
    n_f, n_b = fwd["n_samples"], bwd["n_samples"]
    return {
        "max": max(fwd["max"], bwd["max"]),
        "mean": (fwd["mean"] * n_f + bwd["mean"] * n_b) / (n_f + n_b),
        "rms": math.sqrt((fwd["RMS"] ** 2 * n_f + bwd["RMS"] ** 2 * n_b) / (n_f + n_b)),
        "forward": fwd,
        "backward": bwd,
    }


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: metro_distance.py PAIRS.json", file=sys.stderr)
        return 2
    with open(argv[0], encoding="utf-8") as fh:
        pairs = json.load(fh)
    print(json.dumps([metro(p["a"], p["b"]) for p in pairs]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

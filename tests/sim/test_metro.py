"""metrics.json's Hausdorff figures cross-checked with Metro (pymeshlab), the paper's tool.

A 10 mm one-axis coupon is folded by the simulation stage against a cylindrical target.ply; the
fold's aligned mid-surface and the target are then measured again by MeshLab's Hausdorff filter
in a subprocess (``metro_distance.py``: pymeshlab's Qt must not share a process with OCP). Ours
and Metro's max and mean must agree within 5 %; a known normal offset must read as that offset in
both; and comparing against a mis-placed mesh must fail the same 5 % rule.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from shrinkfold.sim.metrics import fold_distance, surface_distance
from shrinkfold.sim.output import read_ply, write_ply
from shrinkfold.sim.stage import SimSettings, run_simulation_stage

from shrinkfold.calibration import load_calibration
from shrinkfold.codes import Codes, FilmSettings, Patch, Pattern
from shrinkfold.layout import layout_from_codes

METRO = Path(__file__).with_name("metro_distance.py")
PATCH_MM = 10.0
TOLERANCE = 0.05  # the 5 %
Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def cylinder(radius: float, width: float, arc: float, step: float = 0.25) -> tuple[Array, IntArray]:
    """A cylindrical strip about the x axis (mm): ``width`` along x, ``arc`` around, centre of
    curvature on +z, lowest line on z = 0; a regular grid of about ``step`` mm."""
    nx, nt = int(np.ceil(width / step)) + 1, int(np.ceil(arc / step)) + 1
    x, s = np.meshgrid(np.linspace(-width / 2, width / 2, nx), np.linspace(-arc / 2, arc / 2, nt))
    theta = s / radius
    V = np.stack([x, radius * np.sin(theta), radius * (1 - np.cos(theta))], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nt - 1), np.arange(nx - 1), indexing="ij")
    a = (i * nx + j).reshape(-1)
    b, c, d = a + 1, a + nx, a + nx + 1
    F = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)
    return V, F


def vertex_normals(V: Array, F: IntArray) -> Array:
    """Area-weighted unit vertex normals."""
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, F[:, k], n)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


def run_metro(tmp: Path, pairs: list[tuple[Path, Path]]) -> list[dict[str, Any]]:
    """Metro on each (a, b) pair of PLY files, in a subprocess."""
    spec = tmp / "pairs.json"
    spec.write_text(json.dumps([{"a": str(a), "b": str(b)} for a, b in pairs]))
    proc = subprocess.run(
        [sys.executable, str(METRO), str(spec)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out: list[dict[str, Any]] = json.loads(proc.stdout.splitlines()[-1])
    return out


def agree(ours: tuple[float, float], metro: dict[str, Any]) -> bool:
    """Our (max, mean) within 5 % of Metro's."""
    return all(
        abs(o - m) <= TOLERANCE * m
        for o, m in zip(ours, (metro["max"], metro["mean"]), strict=True)
    )


@dataclass(frozen=True)
class Folded:
    folder: Path
    metrics: dict[str, Any]
    aligned: Array  # the fold's mid-surface after the rigid alignment, mm
    faces: IntArray
    target: tuple[Array, IntArray]


@pytest.fixture(scope="module")
def folded(tmp_path_factory: pytest.TempPathFactory) -> Folded:
    folder = tmp_path_factory.mktemp("metro")
    cal = load_calibration()
    codes = Codes(
        PATCH_MM,
        (
            Patch(
                0,
                0,
                (PATCH_MM / 2, PATCH_MM / 2),
                "one_axis",
                0.0,
                0.238,
                "up",
                pattern=Pattern("bars", "bottom", 1.0, count=3),
            ),
        ),
        film=FilmSettings(cal.film_thickness_mm, cal.resin_thickness_mm),
    )
    tV, tF = cylinder(radius=7.0, width=10.5, arc=10.5)
    write_ply(folder / "target.ply", tV, tF)
    metrics = run_simulation_stage(
        folder,
        codes,
        layout_from_codes(codes),
        cal,
        SimSettings(ramp_steps=2),
        lambda _: None,
        "metro",
    )
    assert metrics["converged"] and metrics["target"] == "target.ply"
    # the same alignment as metrics.json's, from the files the build wrote
    mV, mF = read_ply(folder / "folded_mid.ply")
    tV, tF = read_ply(folder / "target.ply")
    dist = fold_distance(mV, mF, tV, tF)
    ours = metrics["hausdorff_mm"]
    assert dist.max_mm == pytest.approx(ours["max"], rel=1e-3, abs=1e-4)
    assert dist.mean_mm == pytest.approx(ours["mean"], rel=1e-3, abs=1e-4)
    write_ply(folder / "aligned_mid.ply", dist.aligned, mF)
    return Folded(folder, metrics, dist.aligned, mF, (tV, tF))


def test_metrics_json_hausdorff_agrees_with_metro(folded: Folded) -> None:
    ours = folded.metrics["hausdorff_mm"]
    (metro,) = run_metro(
        folded.folder, [(folded.folder / "aligned_mid.ply", folded.folder / "target.ply")]
    )
    # CONTRACT's sampling density on both sides, in both tools
    for side in ("forward", "backward"):
        assert metro[side]["n_face_samples"] >= metro[side]["area_mm2"] / 0.25
    assert 0.05 < metro["mean"] < metro["max"]  # a real, non-trivial distance
    assert agree((ours["max"], ours["mean"]), metro), (ours, metro)


def test_a_known_normal_offset_reads_as_that_offset_in_both(folded: Folded) -> None:
    """Offset the aligned fold along its normals by 0.15 mm: both tools read 0.15 mm."""
    delta = 0.15
    V, F = folded.aligned, folded.faces
    moved = V + delta * vertex_normals(V, F)
    a, b = folded.folder / "offset_a.ply", folded.folder / "offset_b.ply"
    write_ply(a, V, F)
    write_ply(b, moved, F)
    (metro,) = run_metro(folded.folder, [(a, b)])
    ours = surface_distance(V, F, moved, F, np.random.default_rng(1))
    assert metro["mean"] == pytest.approx(delta, rel=0.02)
    assert ours[1] == pytest.approx(delta, rel=0.02)
    assert metro["max"] == pytest.approx(delta, rel=0.05)
    assert ours[0] == pytest.approx(delta, rel=0.05)
    assert agree(ours[:2], metro)


def test_a_wrong_comparison_fails_the_5_percent_rule(folded: Folded) -> None:
    """Metro on a target moved by 0.2 mm (not re-aligned) differs from metrics.json's figures,
    and our own measurement of the moved pair follows Metro, not the old figures."""
    tV, tF = folded.target
    shifted = folded.folder / "target_shifted.ply"
    write_ply(shifted, tV + np.array([0.0, 0.0, 0.2]), tF)
    aligned = folded.folder / "aligned_mid.ply"
    right, wrong = run_metro(
        folded.folder, [(aligned, folded.folder / "target.ply"), (aligned, shifted)]
    )
    ours = folded.metrics["hausdorff_mm"]
    assert agree((ours["max"], ours["mean"]), right)
    assert not agree((ours["max"], ours["mean"]), wrong), (ours, wrong)
    moved = surface_distance(
        folded.aligned, folded.faces, tV + np.array([0.0, 0.0, 0.2]), tF, np.random.default_rng(2)
    )
    assert agree(moved[:2], wrong), (moved, wrong)

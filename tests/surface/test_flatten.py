"""The flattenings: ARAP, the conformal range, and the flattening within the clamps' reach."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shrinkfold.surface.flatten import conformal_range, flatten, flatten_within
from shrinkfold.surface.mapper import map_surface
from shrinkfold.surface.mesh import TriSurface
from shrinkfold.surface.metric import curvature_share
from shrinkfold.surface.outputs import surface_checks
from shrinkfold.surface.validate import validate_surface
from tests.surface.shapes import cap, cylinder

BOWL = validate_surface(cap(), "mm")  # radius 20.73 mm, rim 13.5 mm: the paper's bowl
BOWL_FLAT = flatten(BOWL)


def _scale_range(surface: TriSurface, uv: np.ndarray) -> float:
    return conformal_range(surface.vertices, surface.faces, uv)  # the same ratio, any map


@pytest.mark.parametrize(("radius", "rim"), [(20.73, 13.5), (43.1, 25.0), (80.0, 25.0)])
def test_the_conformal_range_of_a_cap_is_the_stereographic_scale(radius: float, rim: float) -> None:
    # a conformal map of a cap of half-angle theta scales its rim by 1 / cos^2(theta / 2)
    # against its pole; the quantiles leave out the last 2 % of the area at either end
    surface = validate_surface(cap(radius=radius, rim=rim), "mm")
    theta = math.asin(rim / radius)
    full = 1.0 / math.cos(theta / 2) ** 2 - 1.0
    got = flatten(surface).conformal_range - 1.0
    assert 0.88 * full <= got <= full


def test_a_developable_target_needs_no_conformal_range() -> None:
    assert flatten(validate_surface(cylinder(), "mm")).conformal_range == pytest.approx(
        1.0, abs=2e-3
    )


@settings(max_examples=8, deadline=None)
@given(st.floats(0.5, 2.0), st.floats(0.0, 2 * math.pi))
def test_the_conformal_range_ignores_size_and_placement(size: float, angle: float) -> None:
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    moved = TriSurface(size * BOWL.vertices @ R.T + [3.0, -2.0, 1.0], BOWL.faces, "moved")
    import igl

    V, F = moved.vertices, moved.faces
    pins = np.array([0, int(np.argmax(np.linalg.norm(V - V[0], axis=1)))])
    uv, _ = igl.lscm(V, F, pins, np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert conformal_range(V, F, uv) == pytest.approx(BOWL_FLAT.conformal_range, rel=1e-3)


def test_a_band_of_one_is_arap() -> None:
    within = flatten_within(BOWL, BOWL_FLAT, 1.0)
    assert np.abs(within.uv - BOWL_FLAT.uv).max() < 1e-6
    with pytest.raises(ValueError, match="below 1"):
        flatten_within(BOWL, BOWL_FLAT, 0.99)


def test_the_band_moves_the_map_from_arap_to_conformal() -> None:
    # the triangles' scale range grows with the band, up to the conformal map's, while the
    # angles come closer to the target's
    ranges, angles = [], []
    for band in (1.0, 1.037, 1.07, 1.5):
        within = flatten_within(BOWL, BOWL_FLAT, band)
        ranges.append(_scale_range(BOWL, within.uv))
        angles.append(within.distortion.summary()["angle_mean_deg"])
    assert ranges == sorted(ranges) and angles == sorted(angles, reverse=True)
    assert ranges[0] == pytest.approx(_scale_range(BOWL, BOWL_FLAT.uv), rel=1e-6)
    assert ranges[-1] == pytest.approx(BOWL_FLAT.conformal_range, rel=2e-3)
    assert angles[-1] < 0.3 * angles[0]


@settings(max_examples=5, deadline=None)
@given(st.floats(1.0, 1.3))
def test_a_developable_target_stays_isometric_within_any_band(band: float) -> None:
    surface = validate_surface(cylinder(), "mm")
    within = flatten_within(surface, flatten(surface), band)
    assert within.distortion.summary()["stretch_max"] < 1e-4


def test_curvature_share_is_the_ratio_of_the_logarithms() -> None:
    assert curvature_share(1.02, 1.037) == 1.0  # within reach
    assert curvature_share(1.0, 1.037) == 1.0
    assert curvature_share(1.131, 1.037) == pytest.approx(math.log(1.037) / math.log(1.131))
    shares = [curvature_share(r, 1.037) for r in (1.04, 1.08, 1.16)]
    assert shares == sorted(shares, reverse=True) and 0.0 < shares[-1] < shares[0] < 1.0


def test_a_dome_is_cut_within_the_clamps_reach_and_told_what_it_lacks() -> None:
    m = map_surface(cap(), name="t", patch_size_mm=10.0, record=False)
    assert m.metric is not None and m.clamps
    assert m.flat.scale_band == pytest.approx(m.metric.gain_max)
    [reach] = [c for c in surface_checks(m) if c.name == "curvature_reach"]
    assert not reach.ok and reach.severity == "warning"
    share = curvature_share(m.flat.conformal_range, m.metric.gain_max)
    assert f"about {100 * share:.0f} % of the target's Gaussian curvature" in reach.detail
    assert f"{100 * (m.flat.conformal_range - 1):.1f} % apart" in reach.detail
    # the closed loop's second cut: the ARAP flattening, clamped as before
    arap = map_surface(cap(), name="t", patch_size_mm=10.0, record=False, within_reach=False)
    assert arap.flat.scale_band == 1.0 and arap.clamps
    assert np.abs(arap.flat.uv - BOWL_FLAT.uv).max() < 1e-9
    # a flatter cap is within reach: the check passes; a cylinder gets neither
    flat = map_surface(cap(radius=80.0, rim=25.0), name="t", patch_size_mm=10.0, record=False)
    [ok] = [c for c in surface_checks(flat) if c.name == "curvature_reach"]
    assert ok.ok and "the clamps reach 3.7 %" in ok.detail
    cyl = map_surface(cylinder(), name="t", patch_size_mm=10.0, record=False)
    assert cyl.flat.scale_band == 1.0
    assert not [c for c in surface_checks(cyl) if c.name == "curvature_reach"]


def test_the_dome_reach_benchmark_puts_the_gentle_bowl_beyond_the_films_metric() -> None:
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    run = subprocess.run(
        [sys.executable, "bench/dome_reach.py", "--json"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    rows = {r["design"]: r for r in json.loads(run.stdout.strip().splitlines()[-1])["designs"]}
    for r in rows.values():
        share = math.log(r["reach"]) / math.log(r["conformal_range"])
        assert r["curvature_share"] == pytest.approx(share, abs=1e-3)
    bowl, gentle = rows["bowl"], rows["gentle_bowl"]
    # the stereographic scale of the two caps, less the quantiles' 2 % ends
    assert (
        0.12 < bowl["conformal_range"] - 1 < 0.137 and 0.09 < gentle["conformal_range"] - 1 < 0.102
    )
    # a cap with the reachable share of the gentle bowl's curvature lies beyond issue 7's 2 %
    assert gentle["cap_max_mm"] > gentle["target_max_mm"]
    assert gentle["cap_mean_mm"] > 3 * gentle["target_mean_mm"]

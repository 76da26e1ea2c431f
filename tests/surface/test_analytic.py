"""Analytic targets: the sampling guard and the triangulation of a fine height field."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface.analytic import (
    MAX_TARGET_POINTS,
    HeightField,
    ParametricSurface,
    disk,
    rectangle,
    sample_bound,
)


def edge_components(faces: np.ndarray, n_vertices: int) -> int:
    """How many pieces the triangles make when joined across shared edges."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(faces)), 3)
    key = edges[:, 0] * n_vertices + edges[:, 1]
    order = np.argsort(key, kind="stable")
    shared = key[order][1:] == key[order][:-1]
    a, b = owner[order][1:][shared], owner[order][:-1][shared]
    graph = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(len(faces), len(faces)))
    return int(connected_components(graph, directed=False)[0])


def test_a_fine_disk_is_one_piece_without_zero_area_triangles() -> None:
    # at 0.06 mm the disk's 0.5 mm edges carry collinear boundary points, which Qhull joined
    # into zero-area triangles touching the rest only at corners
    surface = HeightField(lambda x, y: 0.01 * (x * x + y * y), disk(5.0), 0.06).triangulate("t")
    v, f = surface.vertices, surface.faces
    a, b = v[f[:, 1], :2] - v[f[:, 0], :2], v[f[:, 2], :2] - v[f[:, 0], :2]
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    assert area.min() > 1e-6 * 0.06**2
    assert edge_components(f, len(v)) == 1
    assert len(np.unique(f)) == len(v)  # every point is in a triangle
    assert area.sum() == pytest.approx(np.pi * 25.0, rel=2e-3)


def test_too_fine_a_spacing_is_refused_before_sampling_with_one_that_fits() -> None:
    with pytest.raises(ShrinkfoldError) as caught:
        HeightField(lambda x, y: 0 * x, disk(18.0), 0.01).triangulate("design 'bowl' target")
    message = str(caught.value)
    assert message.startswith("design 'bowl' target: spacing_mm 0.01 would sample the target")
    assert f"at most {MAX_TARGET_POINTS:,}" in message
    found = re.search(r"use spacing_mm ([0-9.]+) or coarser", message)
    assert found is not None
    suggested = float(found.group(1))
    assert sample_bound(disk(18.0), suggested) <= MAX_TARGET_POINTS
    assert sample_bound(disk(18.0), 0.9 * suggested) > MAX_TARGET_POINTS  # not far too coarse


@pytest.mark.parametrize("spacing", [0.0, -1.0, float("nan"), float("inf")])
def test_a_spacing_that_is_not_positive_is_one_line(spacing: float) -> None:
    with pytest.raises(ShrinkfoldError, match=r"spacing_mm is .*, must be > 0"):
        HeightField(lambda x, y: 0 * x, disk(5.0), spacing).triangulate("t")


def test_a_parametric_surface_over_the_limit_is_refused() -> None:
    def plane(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return u, v, 0 * u

    with pytest.raises(ShrinkfoldError, match=r"2000 x 1000 samples .*at most 500,000"):
        ParametricSurface(plane, (0.0, 1.0), (0.0, 1.0), 2000, 1000).triangulate("t")


@settings(max_examples=25)
@given(
    width=st.floats(1.0, 30.0),
    height=st.floats(1.0, 30.0),
    spacing=st.floats(0.2, 3.0),
)
def test_the_sample_bound_is_an_upper_bound(width: float, height: float, spacing: float) -> None:
    # what the guard protects is the count before anything is dropped: the grid over the
    # bounding box (the first points the inside test sees) and the resampled ring
    from shrinkfold.surface import analytic

    seen: list[int] = []
    inside = analytic._inside

    def counting(points: np.ndarray, ring: np.ndarray) -> np.ndarray:
        seen.append(len(points))
        return inside(points, ring)

    ring = rectangle(width, height)
    analytic._inside = counting  # type: ignore[assignment]
    try:
        HeightField(lambda x, y: 0 * x, ring, spacing).triangulate("t")
    finally:
        analytic._inside = inside  # type: ignore[assignment]
    sampled = seen[0] + len(analytic._resample_ring(ring, spacing))
    assert sampled <= sample_bound(ring, spacing)

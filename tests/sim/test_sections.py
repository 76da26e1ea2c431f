"""``sections.png``: plane sections of triangle meshes, and the picture of fold against target."""

from __future__ import annotations

import io

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image
from shrinkfold.sim.sections import (
    FOLD_RGB,
    TARGET_RGB,
    principal_frame,
    section_segments,
    sections_png,
)


def grid(n: int, size: float, height: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """An n x n vertex grid over [0, size]^2, z = height * x^2 (a trough along y)."""
    u = np.linspace(0.0, size, n)
    x, y = np.meshgrid(u, u, indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), height * x.ravel() ** 2]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
        idx[:-1, 1:].ravel(),
    )
    return V, np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])


@given(st.floats(0.05, 0.95), st.floats(0.0, 0.2))
def test_a_section_lies_in_its_plane_and_spans_the_cut(at: float, height: float) -> None:
    V, F = grid(12, 1.0, height)
    origin, normal = np.array([0.0, at, 0.0]), np.array([0.0, 1.0, 0.0])
    segments = section_segments(V, F, origin, normal)
    assert np.allclose(segments[..., 1], at)
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum()
    expected = 1.0 if height == 0 else np.hypot(1.0, height)  # near the chord for small bows
    assert length >= 0.999 and length <= expected * 1.05
    assert np.isclose(segments[..., 0].min(), 0.0) and np.isclose(segments[..., 0].max(), 1.0)


@given(st.floats(0.0, 0.03), st.booleans(), st.booleans())
def test_the_principal_frame_is_right_handed_with_the_normal_up(
    bow: float, swap: bool, down: bool
) -> None:
    V, _ = grid(9, 20.0, bow)
    V = V * np.array([2.0, 1.0, -1.0 if down else 1.0])  # twice as long along x
    if swap:
        V = V[:, [1, 0, 2]]
    _, frame = principal_frame(V)
    assert np.isclose(np.linalg.det(frame), 1.0)
    assert frame[2, 2] > 0.9 and abs(frame[0, 1 if swap else 0]) > 0.9


def test_the_picture_draws_both_sections_of_both_surfaces() -> None:
    target = grid(21, 20.0, 0.02)
    fold = (target[0] + np.array([0.0, 0.0, 1.0]), target[1])  # 1 mm above it
    image = Image.open(io.BytesIO(sections_png(*fold, *target, "trough"))).convert("RGB")
    pixels = np.asarray(image).reshape(-1, 3)
    half = len(pixels) // 2
    for part in (pixels[: half + half // 4], pixels[half:]):  # the upper and the lower panel
        colours = {tuple(int(c) for c in p) for p in np.unique(part, axis=0)}
        assert FOLD_RGB in colours and TARGET_RGB in colours

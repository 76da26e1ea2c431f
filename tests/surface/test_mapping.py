"""The paper's rule on analytic targets: plane, cylinder, sphere cap, saddle; invariances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shrinkfold.calibration import load_calibration
from shrinkfold.surface.mapper import map_surface
from shrinkfold.surface.mesh import TriSurface
from shrinkfold.surface.outputs import surface_checks
from tests.surface.shapes import caliper_one_axis, cap, cylinder, plane, saddle

R = load_calibration().shrink_ratio


def _map(surface: TriSurface, L: float = 10.0):  # type: ignore[no-untyped-def]
    return map_surface(surface, name="t", patch_size_mm=L, record=False)


def test_plane_is_all_flat() -> None:
    m = _map(plane())
    assert m.codes.patches
    assert {p.type for p in m.codes.patches} == {"flat"}
    assert all(p.phi == 0.0 and p.orientation == "flat" for p in m.codes.patches)


def test_cylinder_radius_12_axis_30() -> None:
    m = _map(cylinder(12.0, 30.0))
    expected = caliper_one_axis(12.0, 10.0, R, 0.3 + 0.1)
    assert len(m.codes.patches) >= 6
    for p in m.codes.patches:
        assert p.type == "one_axis", p
        assert p.orientation == "up"
        assert abs(math.remainder(p.axis_deg - 30.0, 180.0)) < 1.5, p
        assert p.phi == pytest.approx(expected, rel=0.02), p


def test_cylinder_opening_down_is_down() -> None:
    s = cylinder(15.0, 0.0)
    flipped = TriSurface(s.vertices * np.array([1.0, 1.0, -1.0]), s.faces, "down")
    m = _map(flipped)
    assert {p.orientation for p in m.codes.patches} == {"down"}
    assert all(abs(math.remainder(p.axis_deg, 180.0)) < 1.5 for p in m.codes.patches)


def test_sphere_cap_is_dual_axis_up() -> None:
    m = _map(cap())
    assert len(m.codes.patches) == 9
    assert {(p.type, p.orientation) for p in m.codes.patches} == {("dual_axis", "up")}
    assert all(0.10 < p.phi < 0.13 for p in m.codes.patches)
    assert not m.saddles


def test_bends_match_libigl_principal_curvatures() -> None:
    import igl

    for surface, k_true in ((cylinder(12.0, 30.0), (1 / 12.0, 0.0)), (cap(), (1 / 20.73,) * 2)):
        m = _map(surface)
        V, F = m.surface.vertices, m.surface.faces
        _, _, pv1, pv2, _ = igl.principal_curvature(V, F)
        tree_pts = m.cut_uv
        for p in m.codes.patches:
            if p.clipped:
                continue
            i = int(np.argmin(np.linalg.norm(tree_pts - np.asarray(p.center_mm), axis=1)))
            igl_k = sorted((abs(pv1[i]), abs(pv2[i])), reverse=True)
            ours = sorted(map(abs, m.readings[p.key].bends), reverse=True)
            assert ours[0] == pytest.approx(igl_k[0], rel=0.08, abs=2e-3)
            assert ours[1] == pytest.approx(igl_k[1], rel=0.08, abs=2e-3)
            assert ours[0] == pytest.approx(k_true[0], rel=0.05)


def test_saddle_gets_one_axis_and_a_warning_per_patch() -> None:
    m = _map(saddle())
    assert {p.type for p in m.codes.patches} <= {"one_axis", "flat"}
    assert m.saddles
    warned = {c.patch for c in surface_checks(m) if c.name == "saddle"}
    assert warned == {s.patch for s in m.saddles}
    assert all(
        c.severity == "warning" and not c.ok for c in surface_checks(m) if c.name == "saddle"
    )
    assert all(s.error_mm > 0.1 for s in m.saddles)


@settings(max_examples=6, deadline=None)
@given(
    dx=st.floats(-50, 50),
    dy=st.floats(-50, 50),
    dz=st.floats(-20, 20),
)
def test_translation_moves_the_layout_and_keeps_the_codes(dx: float, dy: float, dz: float) -> None:
    base = cylinder(12.0, 30.0)
    a = _map(base)
    b = _map(TriSurface(base.vertices + np.array([dx, dy, dz]), base.faces, "moved"))
    assert a.codes.outline and b.codes.outline
    assert np.allclose(
        np.asarray(b.codes.outline[0].outer),
        np.asarray(a.codes.outline[0].outer) + np.array((dx, dy)),
        atol=1e-6,
    )
    assert [(p.key, p.type, p.orientation) for p in a.codes.patches] == [
        (p.key, p.type, p.orientation) for p in b.codes.patches
    ]
    for p, q in zip(a.codes.patches, b.codes.patches, strict=True):
        assert q.phi == pytest.approx(p.phi, abs=1e-6)
        assert abs(math.remainder(q.axis_deg - p.axis_deg, 180.0)) < 1e-4


@settings(max_examples=6, deadline=None)
@given(angle=st.floats(-180.0, 180.0))
def test_rotation_in_plane_rotates_every_axis(angle: float) -> None:
    base = cylinder(12.0, 30.0)
    a = math.radians(angle)
    rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    m0 = _map(base)
    m1 = _map(TriSurface(base.vertices @ rot.T, base.faces, "rotated"))
    axis0 = {round(p.axis_deg, 3) for p in m0.codes.patches}
    assert len({round(x) for x in axis0}) == 1
    expected = next(iter(axis0)) + angle
    for p in m1.codes.patches:
        assert p.type == "one_axis"
        assert abs(math.remainder(p.axis_deg - expected, 180.0)) < 1.5
    phis0 = np.array([p.phi for p in m0.codes.patches])
    phis1 = np.array([p.phi for p in m1.codes.patches])
    assert np.allclose(phis1, phis0.mean(), rtol=0.02)


def test_shrink_compensation_scales_the_cut_film_by_one_over_r() -> None:
    m = _map(cap())
    w = np.ptp(m.cut_uv, axis=0)
    # metric control's gain g (tests/surface/test_metric.py) is 1 unless a patch is clamped
    assert np.allclose(w, np.ptp(m.flat.uv, axis=0) / (R * m.gain), rtol=1e-9)
    # the flat image sits on the target's xy projection
    assert m.flat.rms_to_projection_mm < 1.0


def _up(surface: TriSurface) -> np.ndarray:
    return np.tile([0.0, 0.0, 1.0], (len(surface.vertices), 1))


_PLANE = plane()
_PLANE_SAMPLER_ARGS = (_PLANE.vertices[:, :2], _PLANE.vertices, _PLANE.faces, _up(_PLANE))


@settings(max_examples=25, deadline=None)
@given(
    st.floats(0.9, 1.1),
    st.floats(-180.0, 180.0),
    st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30)), min_size=1, max_size=8),
)
def test_stretch_matrix_stretches_along_its_axis_alone(
    factor: float, axis_deg: float, points: list[tuple[float, float]]
) -> None:
    from shrinkfold.surface.measure import stretch_matrix

    S = stretch_matrix((factor, axis_deg))
    a = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg))])
    across = np.array([-a[1], a[0]])
    assert np.allclose(S @ a, factor * a) and np.allclose(S @ across, across)
    assert np.allclose(S, S.T) and np.array_equal(stretch_matrix(None), np.eye(2))
    # the sampler maps a stretched cut back onto the flat image it was made from
    from shrinkfold.surface.measure import Sampler

    c = np.array([1.5, -2.0])
    uv = np.asarray(points)
    cut = c + (uv - c) @ S.T / R
    sampler = Sampler(*_PLANE_SAMPLER_ARGS, c, R, (factor, axis_deg))
    assert np.allclose(sampler.to_flat(cut), uv, atol=1e-9)


def test_a_stretched_cut_is_longer_along_its_axis_and_reads_the_same_bend() -> None:
    """The mapper's stretched cut (``cut_uv``) is the flat image stretched along the axis, and
    its sampler maps every cut vertex back onto the flat image."""
    plain = _map(cylinder(12.0, 30.0))
    factor = 1.024
    m = map_surface(
        cylinder(12.0, 30.0), name="t", patch_size_mm=10.0, record=False, cut_stretch=(factor, 30.0)
    )
    a = np.array([math.cos(math.radians(30.0)), math.sin(math.radians(30.0))])
    across = np.array([-a[1], a[0]])
    S = np.eye(2) + (factor - 1.0) * np.outer(a, a)
    assert np.allclose(m.cut_uv, m.center + (m.flat.uv - m.center) @ S.T / R, atol=1e-9)
    assert m.cut_stretch == (factor, 30.0) and plain.cut_stretch is None
    from shrinkfold.surface.measure import Sampler

    sampler = Sampler(
        m.flat.uv, m.surface.vertices, m.surface.faces, _up(m.surface), m.center, R, (factor, 30.0)
    )
    assert np.allclose(sampler.to_flat(m.cut_uv), m.flat.uv, atol=1e-9)
    for direction, expected in ((a, factor), (across, 1.0)):
        assert np.ptp(m.cut_uv @ direction) == pytest.approx(
            expected * np.ptp(plain.cut_uv @ direction), rel=1e-9
        )
    # the bend across the axis is read over the same chord of the target: the same phi
    expected = caliper_one_axis(12.0, 10.0, R, 0.3 + 0.1)
    for p in m.codes.patches:
        assert p.type == "one_axis" and abs(math.remainder(p.axis_deg - 30.0, 180.0)) < 1.5, p
        assert p.phi == pytest.approx(expected, rel=0.02), p

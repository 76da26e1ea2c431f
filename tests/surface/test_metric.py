"""Metric control: the flattening's area scale -> the cut's gain and each patch's clamp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shrinkfold.calibration import load_calibration
from shrinkfold.clamp import ClampCurve
from shrinkfold.surface.flatten import flatten
from shrinkfold.surface.mapper import map_surface
from shrinkfold.surface.metric import (
    patch_scales,
    plan_metric,
    triangle_scale,
    weighted_quantile,
)
from shrinkfold.surface.validate import validate_surface
from tests.surface.shapes import cap, cylinder, saddle

R = load_calibration().shrink_ratio
CURVE = ClampCurve(10.0, (0.0, 1.0, 3.0, 6.0, 9.0), (0.948, 0.9487, 0.9525, 0.965, 0.983))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.5, 2.0), min_size=2, max_size=30), st.floats(0.0, 1.0))
def test_weighted_quantile_lies_in_the_range_and_rises(values: list[float], q: float) -> None:
    v = np.array(values)
    w = np.ones_like(v)
    got = weighted_quantile(v, w, q)
    assert v.min() - 1e-12 <= got <= v.max() + 1e-12
    assert weighted_quantile(v, w, min(1.0, q + 0.1)) >= got - 1e-12


def test_triangle_scale_of_a_scaled_copy() -> None:
    s = validate_surface(cylinder(), "mm")
    uv = 1.02 * s.vertices[:, :2]
    scale, _ = triangle_scale(
        np.column_stack([s.vertices[:, :2], 0 * s.vertices[:, 0]]), s.faces, uv
    )
    assert np.allclose(scale, 1.02, rtol=1e-9)


def test_a_developable_target_needs_no_clamp() -> None:
    s = validate_surface(cylinder(), "mm")
    plan = plan_metric(s.vertices, s.faces, flatten(s).uv, CURVE)
    assert plan.gain == pytest.approx(1.0, abs=2e-3)
    m = map_surface(cylinder(), name="t", patch_size_mm=10.0, record=False)
    assert m.clamps == {} and m.gain == 1.0


def _radius(m, key):  # type: ignore[no-untyped-def]
    p = next(q for q in m.codes.patches if q.key == key)
    return math.dist(p.center_mm, m.center)


def test_a_bowl_clamps_its_centre_more_than_its_rim() -> None:
    m = map_surface(cap(radius=43.1, rim=25.0), name="t", patch_size_mm=10.0, record=False)
    assert m.gain > 1.0 and m.clamps
    keys = sorted(m.clamps, key=lambda k: _radius(m, k))
    edges = [m.clamps[k] for k in keys]
    # the edge falls with the distance from the centre (patch by patch, within a grid step)
    inner = [e for k, e in m.clamps.items() if _radius(m, k) < 10]
    outer = [m.clamps.get(p.key, 0.0) for p in m.codes.patches if _radius(m, p.key) > 20]
    assert min(inner) > max(outer)
    assert edges[0] >= edges[-1]
    # the cut is the flat image over R g
    w = np.ptp(m.cut_uv, axis=0)
    assert np.allclose(w, np.ptp(m.flat.uv, axis=0) / (R * m.gain), rtol=1e-9)


def test_a_saddle_is_not_clamped() -> None:
    # coded as one-axis patches: a clamp would take the area their bars bend with
    s = validate_surface(saddle(), "mm")
    plan = plan_metric(s.vertices, s.faces, flatten(s).uv, CURVE)
    assert plan.gain > 1.0  # its flattening does change area ...
    m = map_surface(saddle(), name="t", patch_size_mm=10.0, record=False)
    assert m.clamps == {} and m.gain == 1.0  # ... but no patch may take a clamp


def test_metric_off_keeps_the_plain_layout() -> None:
    m = map_surface(cap(), name="t", patch_size_mm=10.0, record=False, metric=False)
    assert m.clamps == {} and m.gain == 1.0 and m.metric is None
    assert np.allclose(np.ptp(m.cut_uv, axis=0), np.ptp(m.flat.uv, axis=0) / R, rtol=1e-9)


def test_the_metric_range_check_warns_where_the_clamps_cannot_reach() -> None:
    # the gentle bowl's cap needs a range of shrink over the clamps' reach; a flatter cap not
    from shrinkfold.surface.outputs import surface_checks

    # (the cap of radius 60 mm needs 4.6 % where its flattening is conformal, 4.1 % of its
    # patches where it is free within the clamps' 3.7 %; the cut within their reach puts the
    # part of the metric ARAP leaves as a stretch in one direction into the scale)
    steep = map_surface(cap(radius=43.1, rim=25.0), name="t", patch_size_mm=10.0, record=False)
    wide = map_surface(cap(radius=60.0, rim=25.0), name="t", patch_size_mm=10.0, record=False)
    flat = map_surface(cap(radius=80.0, rim=25.0), name="t", patch_size_mm=10.0, record=False)
    for m, reached in ((steep, False), (wide, False), (flat, True)):
        assert m.metric is not None and m.metric.patch_need is not None
        lo, hi = (weighted_quantile(m.metric.scale, m.metric.weights, q) for q in (0.02, 0.98))
        assert m.metric.need == pytest.approx(hi / lo)
        scales = patch_scales(m.metric, m.codes.patches, 10.0, m.cut_uv[m.surface.faces].mean(1))
        assert m.metric.patch_need == pytest.approx(max(scales.values()) / min(scales.values()))
        assert (m.metric.patch_need <= m.metric.gain_max) == reached
        [check] = [c for c in surface_checks(m) if c.name == "metric_range"]
        assert check.ok == reached and check.severity == ("error" if reached else "warning")
        assert ("out of reach" in check.detail) != reached
    assert f"{100 * steep.metric.patch_shortfall:.1f} % is out of reach" in next(  # type: ignore[union-attr]
        c.detail for c in surface_checks(steep) if c.name == "metric_range"
    )


def test_no_metric_range_check_without_clamps() -> None:
    from shrinkfold.surface.outputs import surface_checks

    m = map_surface(cylinder(), name="t", patch_size_mm=10.0, record=False)
    assert not [c for c in surface_checks(m) if c.name == "metric_range"]

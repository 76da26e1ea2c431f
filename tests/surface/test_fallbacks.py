"""The cuts metric control abandons are recorded (SurfaceMap.fallbacks) and warned of
(``cut_fallback`` in ``check.json``)."""

from __future__ import annotations

from typing import Any

import pytest

from shrinkfold.checks import summary
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.surface import mapper
from shrinkfold.surface.flatten import Flattening
from shrinkfold.surface.mapper import map_surface
from shrinkfold.surface.mesh import TriSurface
from shrinkfold.surface.outputs import surface_checks
from tests.surface.shapes import cap, cylinder, saddle


def _fallback_json(m: mapper.SurfaceMap) -> list[dict[str, Any]]:
    """The ``cut_fallback`` entries of the ``check.json`` object the build writes for ``m``."""
    return [c for c in summary(surface_checks(m))["checks"] if c["name"] == "cut_fallback"]


def test_a_within_reach_flattening_beyond_tolerance_falls_back_to_the_clamped_arap_cut(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def beyond(surface: TriSurface, start: Flattening, band: float) -> Flattening:
        raise ShrinkfoldError("cap: cannot be flattened within tolerance:\n  stretch 13 %")

    monkeypatch.setattr(mapper, "flatten_within", beyond)
    m = map_surface(cap(), name="t", patch_size_mm=10.0, record=False)
    assert m.clamps and m.flat.scale_band == 1.0  # the clamped ARAP cut was kept
    reason = (
        "the cut within the clamps' reach: cap: cannot be flattened within tolerance: stretch 13 %"
    )
    assert m.fallbacks == (reason,)
    [entry] = _fallback_json(m)
    assert entry == {
        "name": "cut_fallback",
        "ok": False,
        "detail": f"metric control fell back: {reason}; kept the clamped ARAP cut",
        "severity": "warning",
    }
    assert summary(surface_checks(m))["ok"] is True  # a warning never fails the build


def test_codes_beyond_the_calibration_fall_back_cut_by_cut_to_the_plain_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = mapper._codes
    calls = []

    def beyond_twice(*args: Any) -> Any:
        # the two clamped cuts read over L R g raise (a phi beyond the calibration), the plain
        # one over L R does not
        calls.append(args)
        if len(calls) <= 2:
            raise ShrinkfoldError("cap: 3 patches curve beyond calibration 'x'\n(worst r1c1)")
        return real(*args)

    monkeypatch.setattr(mapper, "_codes", beyond_twice)
    m = map_surface(cap(), name="t", patch_size_mm=10.0, record=False)
    assert len(calls) == 3 and not m.clamps and m.metric is None and m.gain == 1.0
    why = "cap: 3 patches curve beyond calibration 'x' (worst r1c1)"
    assert m.fallbacks == (
        f"the cut within the clamps' reach: {why}",
        f"the clamped ARAP cut: {why}",
    )
    [entry] = _fallback_json(m)
    assert entry["detail"].endswith("; kept the plain ARAP cut")
    assert all(f in entry["detail"] for f in m.fallbacks)


def test_a_within_reach_cut_without_clamps_is_a_fallback_on_a_clamped_dome(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = mapper._fit_clamps
    calls = []

    def none_first(*args: Any) -> Any:
        calls.append(args)
        plan, clamps = real(*args)
        return (plan, {}) if len(calls) == 1 else (plan, clamps)

    monkeypatch.setattr(mapper, "_fit_clamps", none_first)
    m = map_surface(cap(), name="t", patch_size_mm=10.0, record=False)
    assert m.clamps and m.flat.scale_band == 1.0
    assert m.fallbacks == (f"the cut within the clamps' reach: {mapper.NO_CLAMP_REASON}",)
    [entry] = _fallback_json(m)
    assert entry["detail"] == (
        "metric control fell back: the cut within the clamps' reach: no patch got a clamp; "
        "kept the clamped ARAP cut"
    )


def test_nothing_to_clamp_and_the_first_cut_kept_are_no_fallback() -> None:
    # a cylinder's clamped cuts get no clamp by design (patch_clamps: not a dome): the plain
    # cut is metric control's choice; the bowl keeps its first cut
    for surface in (cylinder(), cap()):
        m = map_surface(surface, name="t", patch_size_mm=10.0, record=False)
        assert m.fallbacks == ()
        assert not _fallback_json(m)
    assert m.clamps and m.flat.scale_band > 1.0


def test_a_target_with_nothing_to_clamp_warns_of_no_fallback_even_when_a_cut_fails(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # a saddle is no dome (metric.clampable): whichever cut fails, no clamp was lost
    def beyond(surface: TriSurface, start: Flattening, band: float) -> Flattening:
        raise ShrinkfoldError("saddle: cannot be flattened within tolerance")

    monkeypatch.setattr(mapper, "flatten_within", beyond)
    m = map_surface(saddle(), name="t", patch_size_mm=10.0, record=False)
    assert not m.clamps
    assert m.fallbacks == ()
    assert not _fallback_json(m)


def test_a_reason_is_one_short_line() -> None:
    assert mapper._one_line("a\n  b\tc ") == "a b c"
    long = mapper._one_line("word " * 100)
    assert len(long) == mapper.FALLBACK_REASON_CHARS and long.endswith("...")

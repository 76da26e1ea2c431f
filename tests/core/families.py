"""Hypothesis strategies of valid pattern families (docs/patterns.md) and their analytic areas."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from shrinkfold.codes import Pattern, Side

CLEARANCE = 1.0  # PATTERN_CLEARANCE_MM, restated: the tests check the documented number


def dots_per_row(edge: float, pitch: float, L: float) -> int:
    """The documented default: the largest odd n with (n - 1) * pitch + edge <= L - 1 mm."""
    n = 1
    while (n + 1) * pitch + edge <= L - CLEARANCE + 1e-9:  # n + 2 islands still fit
        n += 2
    return n


def dashes_per_bar(dash: float, gap: float, extent: float) -> int:
    """Whole dashes centred at k * (dash + gap) within |v| <= extent / 2 (a dash at the centre)."""
    return 2 * math.floor((extent / 2 - dash / 2) / (dash + gap) + 1e-9) + 1


def analytic_area(pattern: Pattern, L: float) -> float:
    """Resin area of an unclipped family pattern at axis 0 (mm^2), from the documented rules."""
    w = float(pattern.bar_width_mm or 0.0)
    if pattern.kind == "bars":
        dashes = pattern.dashes
        if dashes is None:
            return pattern.count * w * min(pattern.length_mm or L, L)
        extent = min(pattern.length_mm or L, L - CLEARANCE)
        return pattern.count * dashes_per_bar(*dashes, extent) * dashes[0] * w
    if pattern.kind == "cross":
        arm = pattern.arm_length_mm if pattern.arm_length_mm is not None else L - CLEARANCE
        return 2 * arm * w - w * w
    if pattern.kind == "dots":
        n = pattern.params.get("count") or dots_per_row(w, float(pattern.params["pitch_mm"]), L)
        return n * n * w * w
    return 0.0


@st.composite
def bar_patterns(draw: st.DrawFn, side: Side, L: float) -> Pattern:
    """Solid or dashed bars, 1-3 of them, every bar, dash and gap >= 0.5 mm."""
    count = draw(st.integers(1, 3))
    width = draw(st.floats(0.5, min(2.5, L / count - 0.5)))  # bars >= 0.5 mm apart
    if draw(st.booleans()):
        length = draw(st.none() | st.floats(0.5, L))
        return Pattern("bars", side, width, count=count, length_mm=length)
    dash = draw(st.floats(0.5, min(3.0, L - CLEARANCE)))
    gap = draw(st.floats(0.5, 3.0))
    length = draw(st.none() | st.floats(dash, L))
    params = {"dash_mm": dash, "gap_mm": gap}
    return Pattern("bars", side, width, count=count, length_mm=length, params=params)


@st.composite
def dual_patterns(draw: st.DrawFn, side: Side, L: float) -> Pattern:
    """A cross (default or shorter arms) or an island array (default or given count)."""
    if draw(st.booleans()):
        width = draw(st.floats(0.5, 2.5))
        arm = draw(st.none() | st.floats(max(width, 1.0), L - CLEARANCE))
        return Pattern("cross", side, width, arm_length_mm=arm)
    edge = draw(st.floats(0.5, 2.0))
    pitch = draw(st.floats(edge + 0.5, edge + 3.0))
    params: dict[str, float | int] = {"pitch_mm": pitch}
    most = dots_per_row(edge, pitch, L)
    if draw(st.booleans()):
        params["count"] = draw(st.sampled_from(range(1, most + 1, 2)))
    return Pattern("dots", side, edge, params=params)

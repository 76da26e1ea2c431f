"""Circular arcs as a caliper sees them: the geometry behind the patch-size scaling rule."""

from __future__ import annotations

import math

from shrinkfold.errors import ShrinkfoldError


def rescale_arc(sagitta: float, chord: float, scale: float) -> tuple[float, float]:
    """Scale a circular arc's length by ``scale`` keeping its radius: (sagitta, chord) in mm.

    Raises:
        ShrinkfoldError: the scaled arc would close on itself (more than a full circle).
    """
    if sagitta <= 1e-9:
        return (0.0, chord * scale)
    radius = (chord * chord / 4 + sagitta * sagitta) / (2 * sagitta)
    half_angle = math.asin(min(1.0, chord / (2 * radius)))
    if sagitta > radius:  # more than a half circle
        half_angle = math.pi - half_angle
    new_half = half_angle * scale
    if new_half >= math.pi:
        raise ShrinkfoldError(
            f"calibration: an arc of radius {radius:.2f} mm scaled x{scale:g} closes on itself"
        )
    return (radius * (1 - math.cos(new_half)), 2 * radius * math.sin(new_half))


def rescale_phi(phi: float, chord_mm: float, thickness_mm: float, scale: float) -> float:
    """The caliper phi of a patch whose arc is scaled by ``scale`` at the same bend radius.

    ``phi`` = (sagitta + thickness) / chord (CONTRACT); the chord is ``chord_mm`` before scaling.
    """
    depth = phi * chord_mm
    sagitta, chord = rescale_arc(max(depth - thickness_mm, 0.0), chord_mm, scale)
    return (sagitta + thickness_mm) / chord

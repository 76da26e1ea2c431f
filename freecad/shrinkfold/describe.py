"""One-line text of a ``codes.json`` pattern object for the task panel (standard library only).

Runs inside FreeCAD's Python, on the JSON of the last build (docs/patterns.md), never on the
shrinkfold model: no shrinkfold import here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def _mm(value: Any) -> str:
    return f"{float(value):g} mm"


def pattern_text(pattern: Mapping[str, Any] | None) -> str:
    """``kind (side)`` and the family's parameters, e.g. ``dots (bottom): 0.8 mm islands, pitch
    1.6 mm``; ``-`` for a missing pattern (the calibration's choice is not known yet)."""
    if not pattern:
        return "-"
    kind = str(pattern.get("kind", "-"))
    params = pattern.get("params") or {}
    clamp = params.get("clamp_mm")
    # metric control's two-sided square (docs/patterns.md)
    clamp_text = f"clamp {_mm(clamp)} both sides" if clamp else ""
    if kind == "none":
        return f"none, {clamp_text}" if clamp_text else "none"
    width = pattern.get("bar_width_mm")
    parts: list[str] = []
    lines = kind == "bars" and "line_pitch_mm" in params
    if lines:  # bars every pitch, phased to run on across patches (phase_lines)
        parts.append(f"lines {_mm(width)} wide every {_mm(params['line_pitch_mm'])}")
    elif kind == "bars":
        parts.append(f"{pattern.get('count', 3)} x {_mm(width)}")
        if pattern.get("length_mm") is not None:
            parts.append(f"{_mm(pattern['length_mm'])} long")
        if "dash_mm" in params:
            parts.append(f"dashes {_mm(params['dash_mm'])}, gaps {_mm(params.get('gap_mm', 0))}")
    elif kind == "cross":
        parts.append(f"arms {_mm(width)} wide")
        if pattern.get("arm_length_mm") is not None:
            parts.append(f"{_mm(pattern['arm_length_mm'])} long")
    elif kind == "dots":
        parts.append(f"{_mm(width)} islands, pitch {_mm(params.get('pitch_mm', 0))}")
        if "count" in params:
            parts.append(f"{params['count']} x {params['count']}")
    offset = params.get("offset_mm")
    if offset and lines:
        parts.append(f"phase {_mm(offset[0])}")
    elif offset:  # moved onto the film the outline keeps (place_on_film)
        parts.append(f"moved {_mm(offset[0])} along the axis, {_mm(offset[1])} across")
    if clamp_text:
        parts.append(clamp_text)
    detail = f": {', '.join(parts)}" if parts else ""
    return f"{kind} ({pattern.get('side', '-')}){detail}"

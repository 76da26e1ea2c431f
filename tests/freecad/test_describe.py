"""The task panel's pattern text (stdlib only, so it runs without FreeCAD)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from tests.conftest import families_doc

DESCRIBE = Path(__file__).resolve().parents[2] / "freecad" / "shrinkfold" / "describe.py"


def _describe() -> ModuleType:
    # by path: the package's __init__ imports FreeCAD
    spec = importlib.util.spec_from_file_location("sf_describe", DESCRIBE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_pattern_text_names_every_family_and_its_parameters() -> None:
    text = _describe().pattern_text
    patterns = [p["pattern"] for p in families_doc()["patches"]]
    assert [text(p) for p in patterns] == [
        "bars (bottom): 3 x 0.8 mm, dashes 1.5 mm, gaps 0.75 mm",
        "dots (top): 0.8 mm islands, pitch 1.7 mm",
        "bars (bottom): 2 x 1 mm, 6 mm long",
        "cross (top): arms 0.9 mm wide, 7 mm long",
    ]
    assert text(None) == "-" and text({"kind": "none"}) == "none"
    dots = {"kind": "dots", "side": "top", "bar_width_mm": 1, "params": {"pitch_mm": 2, "count": 3}}
    assert text(dots) == "dots (top): 1 mm islands, pitch 2 mm, 3 x 3"
    moved = {
        "kind": "bars",
        "side": "bottom",
        "bar_width_mm": 0.5,
        "count": 1,
        "length_mm": 5.6,
        "params": {"offset_mm": [1.5, -0.25]},
    }
    assert text(moved) == (
        "bars (bottom): 1 x 0.5 mm, 5.6 mm long, moved 1.5 mm along the axis, -0.25 mm across"
    )
    clamped = {"kind": "cross", "side": "bottom", "bar_width_mm": 0.5, "params": {"clamp_mm": 6.4}}
    assert text(clamped) == "cross (bottom): arms 0.5 mm wide, clamp 6.4 mm both sides"
    assert text({"kind": "none", "params": {"clamp_mm": 4}}) == "none, clamp 4 mm both sides"
    lines = {
        "kind": "bars",
        "side": "bottom",
        "bar_width_mm": 0.5,
        "count": 1,
        "params": {"line_pitch_mm": 8.5, "offset_mm": [-2.33, 0.0]},
    }
    assert text(lines) == "bars (bottom): lines 0.5 mm wide every 8.5 mm, phase -2.33 mm"

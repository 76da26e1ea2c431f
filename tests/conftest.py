"""Shared fixtures: the repository root, a CLI runner, tiny codes documents."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[1]

# Solver and CAD properties are slow on 2 busy cores: no deadlines in CI (FACTS).
settings.register_profile(
    "ci", deadline=None, suppress_health_check=[HealthCheck.too_slow], max_examples=40
)
settings.register_profile("dev", deadline=None, max_examples=25)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture
def cli(tmp_path: Path) -> Callable[..., Run]:
    """Run ``python -m shrinkfold ARGS`` in ``tmp_path`` (a real process: exit codes, stderr)."""

    def run(*args: str | Path, cwd: Path | None = None, sim: bool = False) -> Run:
        """``sim=False`` adds ``--skip sim`` to a ``build`` without ``--skip``: the fold
        simulation has its own tests, and would otherwise dominate the suite's time."""
        argv = [str(a) for a in args]
        if argv and argv[0] == "build" and not sim and "--skip" not in argv:
            argv += ["--skip", "sim"]
        proc = subprocess.run(
            [sys.executable, "-m", "shrinkfold", *argv],
            cwd=cwd or tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        return Run(proc.returncode, proc.stdout, proc.stderr)

    return run


def codes_doc(**overrides: Any) -> dict[str, Any]:
    """A valid two-patch codes document; ``overrides`` replace top-level fields."""
    doc: dict[str, Any] = {
        "version": 1,
        "units": "mm",
        "patch_size_mm": 10.0,
        "film": {"thickness_mm": 0.3, "resin_thickness_mm": 0.1},
        "calibration": "default",
        "patches": [
            {
                "row": 0,
                "col": 0,
                "center_mm": [5.0, 5.0],
                "type": "one_axis",
                "axis_deg": 90.0,
                "phi": 0.24,
                "orientation": "up",
            },
            {
                "row": 0,
                "col": 1,
                "center_mm": [15.0, 5.0],
                "type": "dual_axis",
                "axis_deg": 0.0,
                "phi": 0.15,
                "orientation": "down",
            },
        ],
    }
    doc.update(overrides)
    return doc


def write_json(path: Path, doc: Any) -> Path:
    path.write_text(json.dumps(doc))
    return path


def families_doc() -> dict[str, Any]:
    """A 2 x 2 codes document with a pattern of every family (docs/patterns.md), both sides:
    dashed bars and two short solid bars (up: bottom), a dot array and a short cross (down: top)."""
    one = {"type": "one_axis", "phi": 0.24, "orientation": "up"}
    dual = {"type": "dual_axis", "phi": 0.15, "orientation": "down"}
    return codes_doc(
        patches=[
            {
                "row": 0,
                "col": 0,
                "center_mm": [5.0, 5.0],
                "axis_deg": 90.0,
                **one,
                "pattern": {
                    "kind": "bars",
                    "side": "bottom",
                    "bar_width_mm": 0.8,
                    "count": 3,
                    "params": {"dash_mm": 1.5, "gap_mm": 0.75},
                },
            },
            {
                "row": 0,
                "col": 1,
                "center_mm": [15.0, 5.0],
                "axis_deg": 0.0,
                **dual,
                "pattern": {
                    "kind": "dots",
                    "side": "top",
                    "bar_width_mm": 0.8,
                    "params": {"pitch_mm": 1.7},
                },
            },
            {
                "row": 1,
                "col": 0,
                "center_mm": [5.0, 15.0],
                "axis_deg": 30.0,
                **one,
                "pattern": {
                    "kind": "bars",
                    "side": "bottom",
                    "bar_width_mm": 1.0,
                    "count": 2,
                    "length_mm": 6.0,
                },
            },
            {
                "row": 1,
                "col": 1,
                "center_mm": [15.0, 15.0],
                "axis_deg": 20.0,
                **dual,
                "pattern": {
                    "kind": "cross",
                    "side": "top",
                    "bar_width_mm": 0.9,
                    "arm_length_mm": 7.0,
                },
            },
        ]
    )

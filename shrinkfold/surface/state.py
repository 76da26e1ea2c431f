"""The surface mapping of the source being built (one build per process at a time).

``build.load_source`` calls :func:`begin` for every SOURCE, so a codes-only build never sees the
mapping of an earlier surface build; the mapper records its result with :func:`record`, and the
build folder writer reads it with :func:`current`. No numpy here: imported by ``build``.
"""

from __future__ import annotations

from typing import Any

_STATE: dict[str, Any] = {"map": None, "calibration": None, "units": "mm"}


def begin(calibration: str | None = None, units: str = "mm") -> None:
    """Start a new source: forget the previous mapping; remember the build's calibration/units."""
    _STATE.update(map=None, calibration=calibration, units=units)


def record(mapping: Any) -> None:
    """Remember ``mapping`` (a :class:`~shrinkfold.surface.mapper.SurfaceMap`)."""
    _STATE["map"] = mapping


def current() -> Any:
    """The SurfaceMap of the current source, or None."""
    return _STATE["map"]


def calibration_spec() -> str | None:
    """The ``--calibration`` of the current build (None = the shipped default)."""
    spec: str | None = _STATE["calibration"]
    return spec


def units() -> str:
    """The ``--units`` of the current build."""
    u: str = _STATE["units"]
    return u

"""The surface mapping of the source being built.

``build.load_source`` calls :func:`begin` for every SOURCE, so a codes-only build never sees the
mapping of an earlier surface build; the mapper records its result with :func:`record`, and the
build folder writer reads it with :func:`current`. The state is a context variable, so builds in
different threads (a FreeCAD panel's worker beside a script) or asyncio tasks do not see each
other's mapping. No numpy here: imported by ``build``.
"""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass, replace
from typing import Any


@dataclass(frozen=True)
class _BuildState:
    mapping: Any = None
    calibration: str | None = None
    units: str = "mm"
    clamps: bool = True


_NO_BUILD = _BuildState()  # frozen, so safe to share as the default
_STATE: ContextVar[_BuildState] = ContextVar("shrinkfold_build_state", default=_NO_BUILD)


def begin(calibration: str | None = None, units: str = "mm", clamps: bool = True) -> None:
    """Start a new source: forget the previous mapping; remember the build's calibration, units
    and whether metric control may clamp patches (``--no-clamps``)."""
    _STATE.set(_BuildState(calibration=calibration, units=units, clamps=clamps))


def record(mapping: Any) -> None:
    """Remember ``mapping`` (a :class:`~shrinkfold.surface.mapper.SurfaceMap`)."""
    _STATE.set(replace(_STATE.get(), mapping=mapping))


def current() -> Any:
    """The SurfaceMap of the current source, or None."""
    return _STATE.get().mapping


def calibration_spec() -> str | None:
    """The ``--calibration`` of the current build (None = the shipped default)."""
    return _STATE.get().calibration


def units() -> str:
    """The ``--units`` of the current build."""
    return _STATE.get().units


def clamps() -> bool:
    """Whether the current build lets metric control clamp patches."""
    return _STATE.get().clamps

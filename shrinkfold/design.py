"""Designs: what a design script's ``build(**params)`` returns, and how scripts are run.

A design script is a plain Python file with a ``build`` function whose keyword parameters are typed
and have defaults. The CLI (``--set name=value``), the tests and the FreeCAD panel read those
parameters by introspection (:func:`design_parameters`) and call it (:func:`run_design_script`).
"""

from __future__ import annotations

import importlib.util
import inspect
import math
import sys
import traceback
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Literal, get_args, get_origin

from shrinkfold.codes import (
    Codes,
    FilmSettings,
    Orientation,
    Patch,
    PatchType,
    Pattern,
    Piece,
    grid_center,
)
from shrinkfold.errors import ShrinkfoldError


def patch(
    row: int,
    col: int,
    type: PatchType = "flat",
    *,
    axis_deg: float = 0.0,
    phi: float = 0.0,
    orientation: Orientation | None = None,
    pattern: Pattern | None = None,
    label: str | None = None,
    clipped: bool = False,
) -> Patch:
    """A patch for a design's grid; its centre is placed by :class:`Design` (grid origin 0, 0).

    ``orientation`` defaults to ``up`` for a curved patch and ``flat`` for a flat one.
    """
    if orientation is None:
        orientation = "flat" if type == "flat" else "up"
    return Patch(
        row=row,
        col=col,
        center_mm=(0.0, 0.0),
        type=type,
        axis_deg=axis_deg,
        phi=phi,
        orientation=orientation,
        clipped=clipped,
        pattern=pattern,
        label=label,
    )


@dataclass(frozen=True)
class Design:
    """A design: a name, the film settings and either folding codes or a target surface.

    Attributes:
        name: the design's name (the default build folder is ``build/<name>``).
        patches: the codes grid (patch centres are set from row, col and ``patch_size_mm``).
        patch_size_mm: patch edge L, measured on the cut film (mm).
        film: film and resin thickness (mm), optional shrink ratio override.
        outline: the film's pieces (mm, frame of the grid: patch (0, 0) starts at (0, 0));
            None = the union of the patch squares.
        target: a target surface (mesh, build123d face/shell or analytic map) instead of codes.
        notes: free text shown in the report.
    """

    name: str
    patches: Sequence[Patch] = ()
    patch_size_mm: float = 10.0
    film: FilmSettings = field(default_factory=FilmSettings)
    outline: Sequence[Piece] | None = None
    target: Any = None
    notes: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict)

    def codes(self) -> Codes:
        """The design's codes with every centre on the CONTRACT grid."""
        if self.target is not None and not self.patches:
            from shrinkfold.surface.mapper import map_design

            return map_design(self.name, self.target, self.patch_size_mm, self.film).codes
        if not self.patch_size_mm > 0:
            raise ShrinkfoldError(
                f"design {self.name!r}: patch size {self.patch_size_mm:g} mm must be > 0"
            )
        L = self.patch_size_mm
        origin = (0.0, 0.0)
        if self.outline:
            origin = (
                min(x for p in self.outline for x, _ in p.outer),
                min(y for p in self.outline for _, y in p.outer),
            )
        placed = tuple(
            Patch(
                row=p.row,
                col=p.col,
                center_mm=grid_center(origin, L, p.row, p.col),
                type=p.type,
                axis_deg=p.axis_deg,
                phi=p.phi,
                orientation=p.orientation,
                clipped=p.clipped,
                pattern=p.pattern,
                label=p.label,
            )
            for p in self.patches
        )
        outline = tuple(self.outline) if self.outline else None
        return Codes(patch_size_mm=L, patches=placed, film=self.film, outline=outline)


# ----------------------------------------------------------------------------------------------
# Parameters


@dataclass(frozen=True)
class Parameter:
    """One keyword parameter of a design's ``build``: its name, type and default."""

    name: str
    annotation: Any
    default: Any

    def type_name(self) -> str:
        ann = self.annotation
        if get_origin(ann) is Literal:
            return "|".join(repr(a) for a in get_args(ann))
        return getattr(ann, "__name__", str(ann))

    def describe(self) -> str:
        return f"{self.name}: {self.type_name()} = {self.default!r}"


def design_parameters(build: Callable[..., Any]) -> list[Parameter]:
    """The typed keyword parameters of ``build`` (annotations resolved, defaults required)."""
    try:
        hints = typing.get_type_hints(build)
    except Exception:
        hints = {}
    params = []
    for p in inspect.signature(build).parameters.values():
        if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        ann = hints.get(p.name, p.annotation)
        if ann is inspect.Parameter.empty:
            ann = type(p.default) if p.default is not inspect.Parameter.empty else str
        params.append(Parameter(p.name, ann, None if p.default is p.empty else p.default))
    return params


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def convert_value(param: Parameter, text: str) -> Any:
    """Convert a ``--set`` string to the parameter's type.

    Raises:
        ValueError: the text is not a value of that type.
    """
    ann = param.annotation
    if get_origin(ann) is Literal:
        choices = get_args(ann)
        for choice in choices:
            if str(choice) == text:
                return choice
        raise ValueError(f"must be one of {', '.join(map(str, choices))}")
    if ann is bool:
        low = text.strip().lower()
        if low in _TRUE:
            return True
        if low in _FALSE:
            return False
        raise ValueError("must be true or false")
    if ann is int:
        return int(text)
    if ann is float:
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"must be a finite number, not {value}")  # a length or an angle
        return value
    if ann is str:
        return text
    raise ValueError(f"parameters of type {param.type_name()} cannot be set from the command line")


def parse_overrides(
    params: Sequence[Parameter], assignments: Iterable[str], script: str
) -> dict[str, Any]:
    """``["name=value", ...]`` -> typed keyword arguments, checked against ``params``.

    Raises:
        ShrinkfoldError: unknown name or ill-typed value, listing the parameters.
    """
    by_name = {p.name: p for p in params}
    listing = "; ".join(p.describe() for p in params) or "none"
    out: dict[str, Any] = {}
    for item in assignments:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ShrinkfoldError(f"--set {item!r}: expected NAME=VALUE")
        if name not in by_name:
            raise ShrinkfoldError(
                f"--set {name}: {script} has no parameter {name!r}; parameters: {listing}"
            )
        try:
            out[name] = convert_value(by_name[name], value)
        except ValueError as exc:
            msg = str(exc) if "must" in str(exc) else f"must be {by_name[name].type_name()}"
            raise ShrinkfoldError(
                f"--set {name}={value}: {msg} ({by_name[name].describe()}) in {script}"
            ) from None
    return out


# ----------------------------------------------------------------------------------------------
# Running scripts


def _script_error(path: Path, exc: BaseException) -> ShrinkfoldError:
    """A one-line error naming the script and the line (innermost frame in the script)."""
    line = None
    for frame in traceback.extract_tb(exc.__traceback__):
        if Path(frame.filename).resolve() == path.resolve():
            line = frame.lineno
    where = f"{path} line {line}" if line else str(path)
    return ShrinkfoldError(f"{where}: {type(exc).__name__}: {exc}")


def load_script(path: Path) -> ModuleType:
    """Import a design script as a fresh module.

    Raises:
        ShrinkfoldError: missing file, syntax error or an exception at import (file and line).
    """
    path = Path(path)
    if not path.exists():
        raise ShrinkfoldError(f"{path}: no such file")
    if path.is_dir():
        raise ShrinkfoldError(f"{path}: is a folder, not a design script")
    name = f"shrinkfold_design_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ShrinkfoldError(f"{path}: cannot be loaded as a Python script")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        raise ShrinkfoldError(f"{path} line {exc.lineno}: SyntaxError: {exc.msg}") from None
    except ShrinkfoldError:
        raise
    except Exception as exc:
        raise _script_error(path, exc) from None
    return module


def script_build_function(path: Path) -> Callable[..., Any]:
    """The ``build`` function of a design script."""
    module = load_script(path)
    build = getattr(module, "build", None)
    if not callable(build):
        raise ShrinkfoldError(
            f"{path}: defines no build(**params) function (a design script returns a "
            f"shrinkfold.Design from build())"
        )
    return typing.cast(Callable[..., Any], build)


def run_design_script(path: Path, assignments: Iterable[str] = (), **params: Any) -> Design:
    """Run a design script's ``build`` with ``--set`` assignments and/or keyword parameters.

    Raises:
        ShrinkfoldError: a bad parameter, an exception in the script (file and line), or a
            return value that is not a :class:`Design`.
    """
    path = Path(path)
    build = script_build_function(path)
    declared = design_parameters(build)
    kwargs = parse_overrides(declared, assignments, str(path))
    unknown = set(params) - {p.name for p in declared}
    if unknown:
        listing = "; ".join(p.describe() for p in declared) or "none"
        raise ShrinkfoldError(f"{path}: no parameter {sorted(unknown)[0]!r}; parameters: {listing}")
    kwargs.update(params)
    try:
        design = build(**kwargs)
    except ShrinkfoldError:
        raise
    except Exception as exc:
        raise _script_error(path, exc) from None
    if not isinstance(design, Design):
        raise ShrinkfoldError(
            f"{path}: build() returned {type(design).__name__}, not a shrinkfold.Design"
        )
    return design

"""Metric control: how much a patch shrinks in plane, set by a two-sided clamp (docs/patterns.md).

A doubly curved target has no isometric flattening: a bowl needs its rim to shrink more than its
centre. One-sided resin bends the film but leaves its in-plane shrink at R everywhere, so a wide
film folds a bowl as a taco. Resin printed on *both* faces of a patch (a centred square of edge
``clamp_mm``) keeps that part of the film at its length, and the patch as a whole shrinks by a
linear ratio between R (no clamp) and nearly 1 (clamped over its whole area).

The ratio a given clamp gives is simulated, not assumed: ``shrinkfold calibrate --synthesize``
folds one coupon per clamp edge with the fitted material and writes the ``[clamp]`` table
(``edge_mm``, ``shrink``), the coupon's mid-surface area ratio's square root.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.lookup import toml_value
from shrinkfold.rules import MIN_FEATURE_MM, PATTERN_CLEARANCE_MM


@dataclass(frozen=True)
class ClampCurve:
    """Clamp edge -> the patch's linear in-plane shrink ratio, on patches of ``patch_size_mm``.

    ``edges_mm[0]`` is 0 (the bare patch, ratio about R); the ratios rise with the edge.
    """

    patch_size_mm: float
    edges_mm: tuple[float, ...]
    shrink: tuple[float, ...]

    @property
    def bare(self) -> float:
        return self.shrink[0]

    @property
    def most(self) -> float:
        """The ratio of the largest printable clamp."""
        return self.shrink[-1]

    def shrink_for(self, edge_mm: float) -> float:
        """The ratio a clamp of ``edge_mm`` gives (0: none), interpolated on the table."""
        return float(np.interp(edge_mm, self.edges_mm, self.shrink))

    def edge_for(self, ratio: float) -> float:
        """The clamp edge (mm) for the linear shrink ``ratio``, 0 where no printable clamp is
        closer to it than the bare patch; beyond the table's top, its largest clamp."""
        if ratio >= self.most:
            return self.edges_mm[-1]
        edge = float(np.interp(ratio, self.shrink, self.edges_mm))
        if edge >= MIN_FEATURE_MM:
            return edge
        smallest = self.shrink_for(MIN_FEATURE_MM)
        return MIN_FEATURE_MM if abs(smallest - ratio) < abs(self.bare - ratio) else 0.0

    def for_patch_size(self, patch_size_mm: float) -> ClampCurve:
        """The same coverage fractions on patches of another size (edges x L'/L), cut at the
        largest printable clamp there, L' - 1 mm (its ratio interpolated)."""
        scale = patch_size_mm / self.patch_size_mm
        edges = [e * scale for e in self.edges_mm]
        top = max_clamp_mm(patch_size_mm)
        keep = [(e, r) for e, r in zip(edges, self.shrink, strict=True) if e < top - 1e-9]
        if edges[-1] > top + 1e-9:
            keep.append((top, float(np.interp(top, edges, self.shrink))))
        else:
            keep.append((edges[-1], self.shrink[-1]))
        return ClampCurve(patch_size_mm, tuple(e for e, _ in keep), tuple(r for _, r in keep))


def max_clamp_mm(patch_size_mm: float) -> float:
    """The largest clamp a patch takes: L - 1 mm, the clearance every pattern keeps."""
    return patch_size_mm - PATTERN_CLEARANCE_MM


def parse_clamp(raw: Any, patch_size_mm: float, source: str) -> ClampCurve | None:
    """The ``[clamp]`` table of a calibration file (None when absent).

    Raises:
        ShrinkfoldError: not two equally long rising arrays of finite numbers starting at 0.
    """
    if raw is None:
        return None
    where = f"{source}: [clamp]"
    if not isinstance(raw, Mapping):
        raise ShrinkfoldError(f"{where} must be a table with edge_mm and shrink")
    cols: list[tuple[float, ...]] = []
    for key in ("edge_mm", "shrink"):
        values = raw.get(key)
        if not isinstance(values, Sequence) or isinstance(values, str) or len(values) < 2:
            raise ShrinkfoldError(f"{where}: {key} must be an array of at least two numbers")
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in values
        ):
            raise ShrinkfoldError(f"{where}: {key}: every value must be a finite number")
        cols.append(tuple(float(v) for v in values))
    edges, shrink = cols
    if len(edges) != len(shrink):
        raise ShrinkfoldError(
            f"{where}: edge_mm has {len(edges)} values, shrink {len(shrink)}: one per edge"
        )
    if edges[0] != 0 or any(b <= a for a, b in itertools.pairwise(edges)):
        raise ShrinkfoldError(f"{where}: edge_mm must start at 0 and rise")
    if any(b <= a for a, b in itertools.pairwise(shrink)):
        raise ShrinkfoldError(f"{where}: shrink must rise with the clamp edge")
    if not (shrink[0] > 0 and shrink[-1] <= 1.05):
        raise ShrinkfoldError(f"{where}: shrink ratios must lie in (0, 1.05]")
    return ClampCurve(patch_size_mm, edges, shrink)


def clamp_toml(curve: ClampCurve) -> str:
    """The ``[clamp]`` table of ``curve`` (appended to a calibration file)."""
    return (
        "[clamp]\n"
        f"edge_mm = {toml_value([round(e, 4) for e in curve.edges_mm])}\n"
        f"shrink = {toml_value([round(s, 6) for s in curve.shrink])}\n"
    )


__all__ = ["ClampCurve", "clamp_toml", "max_clamp_mm", "parse_clamp"]

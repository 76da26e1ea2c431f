"""Metric control for doubly curved targets: which patches get a two-sided clamp, and how large.

The flattening (:mod:`.flatten`: ARAP, or for a clamped dome the one within the clamps' reach)
leaves an area change per triangle. Write ``s_t = sqrt(flat area / target area)`` for triangle
t (its linear scale). If the cut film is the flat image scaled by ``1 / (R g)`` and a patch
shrinks by ``R g_p`` when heated, the patch comes out at the target's size when
``g_p = g / s_p``. The bare film gives g_p = 1 and a clamp of edge e gives the ratio the
calibration's ``[clamp]`` table says (:mod:`shrinkfold.clamp`), up to ``g_max`` for the largest
printable clamp.

The common factor g is chosen so that the patch needing the most shrink is bare (g = s_hi) when
the whole range fits (s_hi / s_lo <= g_max); otherwise it splits the shortfall evenly between
the two ends (g = sqrt(s_hi s_lo g_max)). s_hi and s_lo are area-weighted 98th and 2nd
percentiles, so a few distorted rim triangles do not set the scale. A developable target has
s = 1 everywhere: g = 1 and no patch is clamped.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shrinkfold.clamp import ClampCurve, max_clamp_mm
from shrinkfold.codes import Patch
from shrinkfold.surface.mesh import face_areas

Array = NDArray[np.float64]

#: Area-weighted quantiles of the triangles' scale that set the common factor.
SCALE_QUANTILES = (0.02, 0.98)
#: Metric control applies when at least this share of the curved patches is dual-axis.
MIN_DUAL_SHARE = 0.75
#: ... and when the part spans at least this many patch rows and columns. One clamp sits at
#: each patch centre, so it samples the metric at the patch pitch: on a 2 x 2 part (an 18 mm
#: bowl) the four clamps form a ring where the shrink changes fastest, and the fold got worse
#: (max 0.79 -> 2.18 mm), while so small a dome folds by bending alone.
MIN_PATCHES_ACROSS = 3
#: The patch types a clamp may go on. A clamp coats both faces, so the film under it cannot
#: bend: on a one-axis patch (a cylinder, or a saddle coded by its dominant axis) it would take
#: the area its bars bend with (the flower's petals folded 3.2x worse with clamps).
CLAMPED_TYPES = ("dual_axis", "flat")


@dataclass(frozen=True)
class MetricPlan:
    """What metric control decided for one target.

    Attributes:
        scale: (m,) each target triangle's linear scale flat / target.
        weights: (m,) the triangles' target areas, mm^2.
        gain: g, the cut film's extra factor (the cut is the flat image / (R g)); 1 = none.
        gain_max: g_max, the largest gain a printable clamp gives.
        shortfall: the part of the range no clamp reaches, s_hi / s_lo / g_max - 1 (0 when
            the range fits).
        need: s_hi / s_lo, the range of the triangles' scale.
        patch_need: the range of the patches' scales s_p (the clamps act per patch: a range
            within a patch no clamp can give), None until the patches are known.
    """

    scale: Array
    weights: Array
    gain: float
    gain_max: float
    shortfall: float
    need: float = 1.0
    patch_need: float | None = None

    @property
    def patch_shortfall(self) -> float:
        """The part of the patches' range no clamp reaches: patch_need / g_max - 1 (0: none)."""
        return 0.0 if self.patch_need is None else max(0.0, self.patch_need / self.gain_max - 1)

    def describe(self) -> str:
        """One line: the shrink range the patches need against the one the clamps reach."""
        need = self.need if self.patch_need is None else self.patch_need
        return (
            f"the clamped patches need in-plane shrink ratios {100 * (need - 1):.1f} % apart "
            f"(their flattening's scale; {100 * (self.need - 1):.1f} % triangle by triangle, "
            f"between the {100 * SCALE_QUANTILES[0]:g} % and {100 * SCALE_QUANTILES[1]:g} % "
            f"quantiles); the clamps reach {100 * (self.gain_max - 1):.1f} % (the largest "
            f"printable clamp against the bare film)"
        )


def triangle_scale(vertices: Array, faces: NDArray[np.int64], uv: Array) -> tuple[Array, Array]:
    """(scale (m,), target areas (m,) mm^2): sqrt(flat / target area) per triangle."""
    target = face_areas(vertices, faces)
    flat = face_areas(np.column_stack([uv, np.zeros(len(uv))]), faces)
    return np.sqrt(flat / np.maximum(target, 1e-300)), target


def weighted_quantile(values: Array, weights: Array, q: float) -> float:
    """The ``q`` quantile of ``values`` under ``weights`` (piecewise-linear in the mass)."""
    order = np.argsort(values)
    mass = np.cumsum(weights[order])
    mass = (mass - 0.5 * weights[order]) / mass[-1]
    return float(np.interp(q, mass, values[order]))


def scale_quantiles(scale: Array, weights: Array) -> tuple[float, float]:
    """(s_lo, s_hi): the area-weighted :data:`SCALE_QUANTILES` of the triangles' ``scale``."""
    lo, hi = (weighted_quantile(scale, weights, q) for q in SCALE_QUANTILES)
    return lo, hi


def plan_metric(
    vertices: Array, faces: NDArray[np.int64], uv: Array, curve: ClampCurve
) -> MetricPlan:
    """The common gain g for a target (vertices (n, 3) mm, faces (m, 3)) and its flattening uv
    (n, 2) mm at target size, given the clamps ``curve`` can print."""
    scale, weights = triangle_scale(vertices, faces, uv)
    lo, hi = scale_quantiles(scale, weights)
    gain_max = curve.most / curve.bare
    need = hi / lo
    gain = hi if need <= gain_max else float(np.sqrt(hi * lo * gain_max))
    return MetricPlan(scale, weights, gain, gain_max, max(0.0, need / gain_max - 1.0), need)


def curvature_share(conformal_range: float, gain_max: float) -> float:
    """The share of a dome's Gaussian curvature the clamps can give (0-1).

    Write the fold's metric as the cut's times exp(2 f): its Gaussian curvature is
    K = -exp(-2 f) lap f, and a fold true to the target needs f to range over
    ln(``conformal_range``) (:func:`.flatten.conformal_range`). The clamps let f range over
    ln(``gain_max``) only; scaling the target's f down to that range scales K by the ratio of
    the two logarithms (to first order in f), which is what a fold that follows its cut's
    lengths can carry: the bowl 0.29, the gentle bowl 0.39 (docs/patterns.md, the reach)."""
    if conformal_range <= 1.0 or gain_max >= conformal_range:
        return 1.0
    return float(max(0.0, np.log(gain_max) / np.log(conformal_range)))


def clampable(patches: Iterable[Patch]) -> bool:
    """Whether metric control may clamp a target coded as ``patches``: its curved patches are
    mostly (:data:`MIN_DUAL_SHARE`) dual-axis, a dome, at least :data:`MIN_PATCHES_ACROSS`
    patches across (:func:`patch_clamps`)."""
    patches = list(patches)
    curved = [p for p in patches if p.type != "flat"]
    if not curved or sum(p.type == "dual_axis" for p in curved) < MIN_DUAL_SHARE * len(curved):
        return False
    return min(len({p.row for p in patches}), len({p.col for p in patches})) >= MIN_PATCHES_ACROSS


def patch_clamps(
    plan: MetricPlan,
    patches: Iterable[Patch],
    patch_size_mm: float,
    scales: Mapping[tuple[int, int], float],
    curve: ClampCurve,
) -> dict[tuple[int, int], float]:
    """Clamp edge (mm) per patch that needs one, from its scale s_p in ``scales``
    (:func:`patch_scales`): g_p = g / s_p.

    Only dual-axis and flat patches are clamped, and only on a target whose curved patches are
    mostly (:data:`MIN_DUAL_SHARE`) dual-axis, a dome, at least :data:`MIN_PATCHES_ACROSS`
    patches across. Elsewhere the one-axis patches, left at
    the bare shrink, would not match the cut's common gain; the result is then empty and the
    mapper keeps the plain layout."""
    L = patch_size_mm
    if not clampable(patches):
        return {}
    out: dict[tuple[int, int], float] = {}
    for key, s_p in scales.items():
        gain = min(max(plan.gain / s_p, 1.0), plan.gain_max)
        edge = min(curve.edge_for(curve.bare * gain), max_clamp_mm(L))
        if edge > 0:
            out[key] = round(edge, 3)
    return out


def patch_scales(
    plan: MetricPlan, patches: Iterable[Patch], patch_size_mm: float, cut_centroids: Array
) -> dict[tuple[int, int], float]:
    """s_p per patch a clamp may go on (:data:`CLAMPED_TYPES`) that has triangles (their
    cut-film centroids (m, 2) mm inside its square): sqrt(sum flat / sum target area)."""
    out = {}
    for p in patches:
        if p.type not in CLAMPED_TYPES:
            continue
        inside = np.all(np.abs(cut_centroids - np.asarray(p.center_mm)) < patch_size_mm / 2, axis=1)
        w = plan.weights[inside]
        if w.sum() > 0:
            out[p.key] = float(np.sqrt((w * plan.scale[inside] ** 2).sum() / w.sum()))
    return out


__all__ = [
    "MetricPlan",
    "patch_clamps",
    "patch_scales",
    "plan_metric",
    "triangle_scale",
    "weighted_quantile",
]

"""``shrinkfold calibrate --synthesize``: pattern families simulated into a phi lookup (issue 7).

Every family member is simulated as a single coupon exactly as the Table 2 coupons are (one
patch, pattern on the bottom side, read with the same caliper), with the fitted material. The
simulator's own phi is then mapped onto the measurements through its error on the Table 2 rows
of the same type (a piecewise-linear transfer curve through (predicted, measured) pairs, the
uncoated coupon included): where a family coincides with the paper's pattern the lookup then
reproduces Table 2, and between the rows it inherits the simulator's trend. Both figures are
written, so a reader sees how much the transfer moved each value.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import manifold3d as mf
import numpy as np
from shrinkfold.sim.fit import CouponResult, CouponSimulator
from shrinkfold.sim.model import Material

from shrinkfold.clamp import ClampCurve, max_clamp_mm
from shrinkfold.codes import parse_pattern
from shrinkfold.layout import pattern_local
from shrinkfold.lookup import Family, min_feature_mm, scale_lengths, with_field
from shrinkfold.rules import MIN_FEATURE_MM

#: Element edge of the synthesis coupons, mm: the builds' default, so a part folds as its coupons
#: did (the area coverage rule of sim/mesh.py resolves finer steps of the family parameters).
SYNTH_ELEMENT_MM: Final = 0.5
#: Clamp edges of the ``[clamp]`` table on the 10 mm reference patch (up to L - 1 mm), mm.
CLAMP_EDGES_10MM: Final = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)


@dataclass(frozen=True)
class FamilySpec:
    """A family to synthesize: template, the varied field, its values on 10 mm patches (mm)."""

    ptype: str
    label: str
    template: dict[str, Any]
    vary: str
    values_10mm: tuple[float, ...]


#: The shipped families, on the 10 mm reference patch (scaled with the calibration's patch size).
#: Every member keeps every feature and gap >= 0.5 mm.
DEFAULT_FAMILIES: Final[tuple[FamilySpec, ...]] = (
    FamilySpec(
        "one_axis",
        "lines",
        {"kind": "bars", "count": 1, "bar_width_mm": 0.5, "params": {"line_pitch_mm": 10.0}},
        "params.line_pitch_mm",
        (14.0, 12.0, 10.0, 8.5, 7.0, 6.0, 5.0, 4.0, 3.4),  # closer lines fold more
    ),
    FamilySpec(
        "one_axis",
        "1 short bar",
        {"kind": "bars", "count": 1, "bar_width_mm": 0.5},
        "length_mm",
        (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.5, 8.0),
    ),
    FamilySpec(
        "one_axis",
        "1 bar",
        {"kind": "bars", "count": 1},
        "bar_width_mm",
        (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0),
    ),
    FamilySpec(
        "one_axis",
        "2 bars",
        {"kind": "bars", "count": 2},
        "bar_width_mm",
        (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0),
    ),
    FamilySpec(
        "one_axis",
        "3 dashed bars",
        {"kind": "bars", "count": 3, "bar_width_mm": 0.5, "params": {"dash_mm": 0.5}},
        "params.gap_mm",
        (3.0, 2.0, 1.5, 1.0, 0.75, 0.5),  # wider gaps fold less: listed by rising phi
    ),
    FamilySpec(
        "dual_axis",
        "short cross",
        {"kind": "cross", "bar_width_mm": 0.5},
        "arm_length_mm",
        (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.5, 9.0),
    ),
    FamilySpec(
        "dual_axis",
        "islands, 2 mm pitch",
        {"kind": "dots", "params": {"pitch_mm": 2.0}},
        "bar_width_mm",
        (0.5, 0.75, 1.0, 1.25, 1.5),
    ),
    FamilySpec(
        "dual_axis",
        "islands, 3 mm pitch",
        {"kind": "dots", "params": {"pitch_mm": 3.0}},
        "bar_width_mm",
        (0.5, 0.75, 1.0, 1.5, 2.0, 2.5),
    ),
)


def transfer_curve(rows: Sequence[CouponResult], ptype: str) -> tuple[list[float], list[float]]:
    """(predicted, measured) phi pairs of one type, over the rows where the prediction still
    rises (a transfer curve must be monotone), sorted by prediction."""
    pairs = sorted(
        ((r.predicted.phi, r.measured_phi) for r in rows if r.ptype == ptype),
        key=lambda pm: pm[0],
    )
    xs: list[float] = []
    ys: list[float] = []
    for x, y in pairs:
        if not xs or (x > xs[-1] + 1e-9 and y > ys[-1]):
            xs.append(x)
            ys.append(y)
    return xs, ys


def map_phi(phi_sim: float, curve: tuple[list[float], list[float]]) -> float:
    """A simulated phi mapped onto the measurements; beyond the ends, shifted by the end error."""
    xs, ys = curve
    if phi_sim <= xs[0]:
        return phi_sim + (ys[0] - xs[0])
    if phi_sim >= xs[-1]:
        return phi_sim + (ys[-1] - xs[-1])
    return float(np.interp(phi_sim, xs, ys))


def components(pattern_json: dict[str, Any], patch_size_mm: float) -> int:
    """Resin components of one patch's pattern (clipped to the square)."""
    pattern = parse_pattern({**pattern_json, "side": "bottom"}, "synthesize")
    rings = pattern_local(pattern, patch_size_mm)
    cs = mf.CrossSection([np.ascontiguousarray(r) for r in rings], mf.FillRule.NonZero)
    cs = cs ^ mf.CrossSection.square((patch_size_mm, patch_size_mm), center=True)
    return max(1, len(cs.decompose()))


def synthesize(
    specs: Sequence[FamilySpec],
    patch_size_mm: float,
    material: Material,
    simulator: CouponSimulator,
    rows: Sequence[CouponResult],
    progress: Callable[[str], None],
) -> list[Family]:
    """Simulate every member of ``specs`` and build the lookup families.

    ``rows`` are the Table 2 coupons simulated with ``material`` (for the transfer curves).
    Members with a feature below 0.5 mm at this patch size are skipped; a family keeps its
    members up to where phi stops rising (so value -> phi is invertible).
    """
    scale = patch_size_mm / 10.0
    families: list[Family] = []
    for spec in specs:
        curve = transfer_curve(rows, spec.ptype)
        template = scale_lengths(spec.template, scale, spec.vary)
        samples: list[tuple[float, float, float, float, float]] = []
        for value in (round(v * scale, 4) for v in spec.values_10mm):
            probe = with_field(template, spec.vary, value)
            if min_feature_mm(probe, patch_size_mm) < MIN_FEATURE_MM - 1e-9:
                continue
            pattern = parse_pattern({**probe, "side": "bottom"}, f"family '{spec.label}'")
            reading, converged = simulator.simulate_pattern(spec.ptype, pattern, material)
            mapped = map_phi(reading.phi, curve)
            progress(
                f"synthesize {spec.label} {spec.vary} {value:g} mm: phi {reading.phi:.4f} "
                f"simulated, {mapped:.4f} mapped{'' if converged else ' (not converged)'}"
            )
            if samples and mapped <= samples[-1][1]:
                break  # the family saturates here: keep value -> phi invertible
            part = math.nan
            if spec.ptype == "one_axis":  # the bend in a part, shifted as the coupon's was
                arc, tile_converged = simulator.simulate_tile(pattern, material)
                part = arc + (mapped - reading.phi)
                progress(
                    f"synthesize {spec.label} {spec.vary} {value:g} mm: phi {part:.4f} in a part"
                    f"{'' if tile_converged else ' (not converged)'}"
                )
                if samples and not part > samples[-1][4]:
                    break  # keep value -> phi_part invertible too
            samples.append((value, mapped, reading.phi, reading.width_mm, part))
        if len(samples) < 2:
            progress(f"synthesize {spec.label}: fewer than two usable members, left out")
            continue
        values, phis, sims, chords, parts = (tuple(c) for c in zip(*samples, strict=True))
        families.append(
            Family(
                spec.ptype,
                spec.label,
                template,
                spec.vary,
                values,
                phis,
                sims,
                chords,
                components(with_field(template, spec.vary, values[0]), patch_size_mm),
                phi_part=parts if spec.ptype == "one_axis" else None,
            )
        )
    return families


def synthesize_clamp(
    patch_size_mm: float,
    material: Material,
    simulator: CouponSimulator,
    progress: Callable[[str], None],
) -> ClampCurve:
    """The ``[clamp]`` table: one bare coupon and one per clamp edge, each folded with
    ``material`` and read as its linear in-plane shrink (:meth:`CouponSimulator.simulate_clamp`).
    A sample that does not shrink less than the one before is left out (the table must rise)."""
    scale = patch_size_mm / 10.0
    edges: list[float] = []
    ratios: list[float] = []
    for edge in (round(e * scale, 4) for e in CLAMP_EDGES_10MM):
        if edge > max_clamp_mm(patch_size_mm) + 1e-9 or 0 < edge < MIN_FEATURE_MM:
            continue
        ratio, converged = simulator.simulate_clamp(edge, material)
        progress(
            f"synthesize clamp {edge:g} mm: in-plane shrink {ratio:.5f}"
            f"{'' if converged else ' (not converged)'}"
        )
        if ratios and ratio <= ratios[-1]:
            continue
        edges.append(edge)
        ratios.append(ratio)
    return ClampCurve(patch_size_mm, tuple(edges), tuple(ratios))

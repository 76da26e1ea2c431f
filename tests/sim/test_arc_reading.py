"""The two phi readings of a one-axis patch whose pattern the lookup gives as the bend in a part
(a synthesized family): metrics.json's ``phi_predicted`` is the caliper's everywhere (CONTRACT),
``phi_arc`` the arc the patch bends, which the lookup and the closed loop match."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shrinkfold.sim.caliper import read_arc, read_patch
from shrinkfold.sim.optimize import FoldEval, OptimizeSettings, fold_part, tunable
from shrinkfold.sim.stage import Fold, material_from_calibration, patch_metrics

from shrinkfold.build import BuildOptions, load_source, resolve_calibration, resolve_patterns
from shrinkfold.codes import Codes
from shrinkfold.lookup import reads_as_part
from shrinkfold.surface.mapper import current
from tests.conftest import ROOT


@pytest.fixture(scope="module")
def cylinder_fold() -> tuple[Codes, FoldEval]:
    """The gentle cylinder's open loop (one 0.5 mm bar per patch), folded once."""
    _, codes = load_source(ROOT / "designs" / "gentle_cylinder.py", BuildOptions())
    mapping = current()
    calibration, _ = resolve_calibration(codes, None)
    codes = resolve_patterns(codes, calibration, "gentle cylinder")
    target = (mapping.surface.vertices, mapping.surface.faces)
    material = material_from_calibration(calibration, codes)
    ev = fold_part(codes, calibration, material, target, OptimizeSettings(), None)
    return codes, ev


def test_the_loop_summary_gives_the_caliper_and_the_arc(cylinder_fold) -> None:  # type: ignore[no-untyped-def]
    codes, ev = cylinder_fold
    L = codes.patch_size_mm
    thickness = codes.film.thickness_mm + codes.film.resin_thickness_mm
    rows = {(r["row"], r["col"]): r for r in ev.summary()["patches"]}
    arcs = [p for p in tunable(codes) if reads_as_part(p.type, p.pattern)]
    assert len(arcs) == len(rows) > 10  # every patch carries one bar: a synthesized family
    read = 0
    for p in arcs:
        row = rows[p.key]
        caliper = read_patch(ev.mesh, ev.positions, p.center_mm, L, p.axis_deg, False).phi
        arc = read_arc(ev.mesh, ev.positions, p.center_mm, L, p.axis_deg, thickness)
        for field, value in (("phi_predicted", caliper), ("phi_arc", arc)):
            if np.isfinite(value):
                assert row[field] == pytest.approx(value, abs=1e-4), (p.key, field)
            else:  # a rim patch the outline leaves too little of
                assert row[field] is None, (p.key, field)
        read += bool(np.isfinite(caliper) and np.isfinite(arc))
        assert ev.phi[p.key] == pytest.approx(arc, abs=1e-12, nan_ok=True)  # what the loop drives
    assert read >= 5


def test_build_metrics_give_the_arc_where_the_lookup_reads_one(cylinder_fold) -> None:  # type: ignore[no-untyped-def]
    codes, ev = cylinder_fold
    fold = Fold(ev.mesh, ev.positions, [ev.positions], None, ev.iterations)  # type: ignore[arg-type]
    rows = patch_metrics(codes, fold)
    assert rows and all("phi_arc" in r for r in rows)
    # a bend gathered under one bar reads deeper on the caliper than its turning: the arc is
    # the reading near the design (the target's arc), the caliper is not
    arc_error = np.mean([abs(r["phi_arc"] - r["phi_design"]) for r in rows])
    caliper_error = np.mean([abs(r["phi_predicted"] - r["phi_design"]) for r in rows])
    assert arc_error < 0.015 < caliper_error, (arc_error, caliper_error)
    # the paper's three bars are read as the coupons of Table 2 were: no arc
    paper = replace(
        codes,
        patches=tuple(
            replace(p, pattern=replace(p.pattern, count=3, length_mm=None, bar_width_mm=1.0))
            if p.pattern is not None
            else p
            for p in codes.patches
        ),
    )
    assert not any(reads_as_part(p.type, p.pattern) for p in paper.patches)
    assert all("phi_arc" not in r for r in patch_metrics(paper, fold))

"""Metric control in the simulator: a clamp keeps the film's length, and clamps make a dome."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from shrinkfold.sim.fit import CouponSimulator
from shrinkfold.sim.stage import material_from_calibration

from shrinkfold.calibration import load_calibration
from tests.conftest import ROOT


def test_a_clamp_keeps_the_coupon_near_its_length() -> None:
    cal = load_calibration()
    material = material_from_calibration(cal)
    sim = CouponSimulator(10.0, cal.film_thickness_mm, cal.resin_thickness_mm, 0.5)
    bare, ok_bare = sim.simulate_clamp(0.0, material)
    half, ok_half = sim.simulate_clamp(5.0, material)
    most, ok_most = sim.simulate_clamp(9.0, material)
    assert ok_bare and ok_half and ok_most
    # bare film shrinks by R; coated on both faces the film keeps most of its length, and a
    # clamp of a quarter of the area moves the patch about a quarter of the way
    assert bare == pytest.approx(material.shrink_ratio, abs=1e-3)
    assert most - bare > 0.025
    assert 0.15 < (half - bare) / (most - bare) < 0.45


def test_a_cross_shrinks_less_than_the_bare_film_and_a_clamp_holds_its_bend() -> None:
    """What the clamp table (bare coupons) leaves out: a bending pattern's own in-plane shrink
    (measured: +0.0033 / +0.0120 for 1 / 5 mm crosses) and a clamp's hold on the bend (a 7 mm
    clamp, which the 5 mm cross's arms run out of: phi 0.066 against 0.204 unclamped)."""
    from shrinkfold.codes import CLAMP_PARAM, Pattern

    cal = load_calibration()
    material = material_from_calibration(cal)
    sim = CouponSimulator(10.0, cal.film_thickness_mm, cal.resin_thickness_mm, 0.5, tol=1e-5)
    bare, flat, ok0 = sim.simulate_shrink(Pattern(), material)
    thin, bent_thin, ok1 = sim.simulate_shrink(Pattern("cross", "bottom", 1.0), material)
    wide, bent_wide, ok5 = sim.simulate_shrink(Pattern("cross", "bottom", 5.0), material)
    held = Pattern("cross", "bottom", 5.0, params={CLAMP_PARAM: 7.0})
    _, bent_held, ok7 = sim.simulate_shrink(held, material)
    assert ok0 and ok1 and ok5 and ok7
    assert bare == pytest.approx(material.shrink_ratio, abs=1e-3)
    assert 0.002 < thin - bare < wide - bare < 0.02
    assert flat.phi < bent_thin.phi < bent_wide.phi
    assert bent_held.phi < min(flat.phi + 0.03, 0.5 * bent_wide.phi)


def test_clamps_fold_the_bowl_closer(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    figures = {}
    for flag in ("", "--no-clamps"):
        out = tmp_path / (flag or "clamps")
        args = ["build", ROOT / "designs" / "bowl.py", "-o", out, "--skip", "masks,report"]
        run = cli(*args, *([flag] if flag else []), sim=True)
        assert run.returncode == 0, run.stderr
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["converged"]
        codes = json.loads((out / "codes.json").read_text())
        clamped = [p for p in codes["patches"] if "clamp_mm" in p["pattern"].get("params", {})]
        assert bool(clamped) == (not flag)
        figures[flag] = metrics["hausdorff_mm"]
        # the centre patch (the one the outline does not clip): the shrink the layout assumed
        # (the clamp table at its clamp, the bare film's without) against the fold's
        (centre,) = [r for r in metrics["patches"] if not r.get("clipped")]
        table = load_calibration().clamp
        assert table is not None
        edge = 0.0 if flag else clamped_edge(codes, centre)
        assert centre["shrink_design"] == pytest.approx(table.shrink_for(edge), abs=1e-5)
        if not flag:  # measured: 0.98317 against 0.98433 for the 9 mm clamp
            assert edge > 8.0
            assert abs(centre["shrink_predicted"] - centre["shrink_design"]) < 0.005
    # measured: max 5.09 -> 3.03 mm, mean 1.48 -> 0.89 mm (docs/patterns.md)
    assert figures[""]["max"] < 0.75 * figures["--no-clamps"]["max"]
    assert figures[""]["mean"] < 0.75 * figures["--no-clamps"]["mean"]


def clamped_edge(codes: dict[str, Any], row: dict[str, Any]) -> float:
    """The clamp edge (mm) of the patch of ``codes.json`` that a metrics row names."""
    (patch,) = [p for p in codes["patches"] if (p["row"], p["col"]) == (row["row"], row["col"])]
    return float(patch["pattern"]["params"]["clamp_mm"])


@pytest.mark.parametrize("axis_deg", [0.0, 30.0])
def test_patch_shrink_reads_a_uniform_shrink_and_skips_the_design_of_an_overridden_film(
    axis_deg: float,
) -> None:
    """A patch whose film is scaled in-plane by 0.97 reads shrink 0.97 (any axis); the
    designed shrink is the clamp table's, and absent where codes.json overrides the film's R."""
    from dataclasses import replace

    from shrinkfold.sim.mesh import build_mesh
    from shrinkfold.sim.solver import SolveResult, State
    from shrinkfold.sim.stage import Fold, patch_metrics

    from shrinkfold.codes import CLAMP_PARAM, Codes, FilmSettings, Patch, Pattern
    from shrinkfold.layout import layout_from_codes

    clamp = load_calibration().clamp
    assert clamp is not None
    pattern = Pattern("cross", "bottom", 2.0, params={CLAMP_PARAM: 6.0})
    patch = Patch(0, 0, (5.0, 5.0), "dual_axis", axis_deg, 0.1, "up", pattern=pattern)
    codes = Codes(10.0, (patch,), film=FilmSettings(0.3, 0.1))
    mesh = build_mesh(layout_from_codes(codes), 0.5)
    shrunk = mesh.vertices.copy()
    shrunk[:, :2] *= 0.97
    result = SolveResult(State(shrunk), 0, True, [0.0], [0.0], 0.0)
    fold = Fold(mesh, shrunk, [shrunk], result, 0)
    (row,) = patch_metrics(codes, fold, clamp.for_patch_size(10.0))
    assert row["shrink_predicted"] == pytest.approx(0.97, abs=1e-9)
    assert row["shrink_design"] == pytest.approx(clamp.shrink_for(6.0), abs=1e-5)
    overridden = replace(codes, film=FilmSettings(0.3, 0.1, shrink_ratio=0.95))
    (row,) = patch_metrics(overridden, fold, clamp.for_patch_size(10.0))
    assert "shrink_design" not in row and row["shrink_predicted"] == pytest.approx(0.97)


def test_clipped_patches_are_measured_where_film_covers_most_of_them() -> None:
    """A patch the outline clips is listed (marked, with its film share) when film covers at
    least MEASURED_FILM_SHARE of its square; a mostly empty one is not."""
    from shrinkfold.sim.mesh import build_mesh
    from shrinkfold.sim.solver import SolveResult, State
    from shrinkfold.sim.stage import Fold, patch_metrics

    from shrinkfold.codes import Codes, FilmSettings, Patch, Pattern, Piece
    from shrinkfold.layout import layout_from_codes
    from shrinkfold.rules import MEASURED_FILM_SHARE

    # three patches in a row; the outline takes 0.5 mm off the first and 6 mm off the third,
    # across the caliper's chord (axis 90 degrees: the chord runs along x)
    outline = (Piece(((0.5, 0.0), (30.0 - 6.0, 0.0), (30.0 - 6.0, 10.0), (0.5, 10.0))),)
    pattern = Pattern("bars", "bottom", 1.0, count=3)
    patches = tuple(
        Patch(0, c, (5.0 + 10.0 * c, 5.0), "one_axis", 90.0, 0.2, "up", c != 1, pattern)
        for c in range(3)
    )
    codes = Codes(10.0, patches, film=FilmSettings(0.3, 0.1), outline=outline)
    mesh = build_mesh(layout_from_codes(codes), 0.5)
    result = SolveResult(State(mesh.vertices), 0, True, [0.0], [0.0], 0.0)
    fold = Fold(mesh, mesh.vertices, [mesh.vertices], result, 0)
    rows = {(r["row"], r["col"]): r for r in patch_metrics(codes, fold)}
    assert set(rows) == {(0, 0), (0, 1)}
    assert rows[(0, 0)]["clipped"] is True
    assert rows[(0, 0)]["film_share"] == pytest.approx(0.95)
    assert 0.4 < MEASURED_FILM_SHARE <= 0.95  # the third patch (40 % film) is left out
    assert "clipped" not in rows[(0, 1)] and "film_share" not in rows[(0, 1)]
    # both flat: the caliper reads the clipped one as the whole one (the thickness over the width)
    flat = rows[(0, 1)]["phi_predicted"]
    assert flat is not None and rows[(0, 0)]["phi_predicted"] == pytest.approx(flat, abs=0.01)

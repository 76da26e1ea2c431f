"""Closed-loop inverse design (issue 7) on a small bowl: the loop, its record, its errors."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import hypothesis
import numpy as np
import pytest
from hypothesis import strategies as st
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.optimize import (
    OptimizeSettings,
    codes_for,
    optimize,
    transfer_positions,
    tunable,
)

from shrinkfold.build import BuildOptions, load_source, resolve_calibration, resolve_patterns
from shrinkfold.cli import make_parser
from shrinkfold.codes import Codes
from shrinkfold.layout import layout_from_codes
from shrinkfold.surface.mapper import current
from tests.conftest import ROOT

SMALL_BOWL = ("diameter_mm=18", "depth_mm=2.2", "spacing_mm=1.0")


@pytest.fixture(scope="module")
def full_bowl() -> tuple[Codes, object, tuple[np.ndarray, np.ndarray]]:
    """The paper's bowl as a build maps it (3 x 3 patches, 7 clamped: the cut within the
    clamps' reach leaves two corners bare, docs/patterns.md)."""
    _, codes = load_source(ROOT / "designs" / "bowl.py", BuildOptions())
    mapping = current()
    calibration, _ = resolve_calibration(codes, None)
    codes = resolve_patterns(codes, calibration, "bowl")
    return codes, calibration, (mapping.surface.vertices, mapping.surface.faces)


@pytest.fixture(scope="module")
def small_bowl() -> tuple[Codes, object, tuple[np.ndarray, np.ndarray]]:
    _, codes = load_source(ROOT / "designs" / "bowl.py", BuildOptions(assignments=SMALL_BOWL))
    mapping = current()
    calibration, _ = resolve_calibration(codes, None)
    # as a build resolves it (2 x 2 patches: too small for clamps, docs/patterns.md)
    codes = resolve_patterns(codes, calibration, "small bowl")
    return codes, calibration, (mapping.surface.vertices, mapping.surface.faces)


def test_requested_phi_changes_the_pattern(small_bowl) -> None:  # type: ignore[no-untyped-def]
    codes, calibration, _ = small_bowl
    keys = [p.key for p in tunable(codes)]
    low = codes_for(codes, calibration, {k: 0.07 for k in keys})
    high = codes_for(codes, calibration, {k: 0.15 for k in keys})
    for a, b in zip(low.patches, high.patches, strict=True):
        if a.key in keys:
            assert a.pattern != b.pattern
            assert a.phi == b.phi  # the designed phi stays what the surface asks


def test_requested_phi_keeps_the_clamps(full_bowl) -> None:  # type: ignore[no-untyped-def]
    codes, calibration, _ = full_bowl
    edges = {p.key: p.pattern.clamp_mm for p in codes.patches if p.pattern and p.pattern.clamp_mm}
    assert len(edges) >= 7 and (1, 1) in edges  # the 3 x 3 bowl: all but two corners
    moved = codes_for(codes, calibration, {k: 0.15 for k in edges})
    for p in moved.patches:
        assert p.pattern is not None
        if p.key not in edges:  # a bare patch stays bare
            assert p.pattern.clamp_mm is None
            continue
        assert p.pattern.clamp_mm is not None
        assert abs(p.pattern.clamp_mm - edges[p.key]) <= 3.0  # refitted, never dropped


def test_target_diameter_is_the_largest_extent_from_above() -> None:
    from shrinkfold.sim.optimize import target_diameter

    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    disk = np.stack([13.5 * np.cos(t), 13.5 * np.sin(t), np.zeros_like(t)], axis=1)
    assert target_diameter(disk) == pytest.approx(27.0, rel=1e-3)
    box = np.array([[0, 0, 0], [40, 0, 1], [40, 30, 2], [0, 30, 0]], dtype=float)
    assert target_diameter(box) == pytest.approx(50.0)


def test_warm_start_moves_vertices_with_their_rest_neighbours() -> None:
    from shrinkfold.codes import Patch, Pattern

    def coupon(width: float) -> Codes:
        pattern = Pattern("bars", "bottom", width)
        return Codes(10.0, (Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up", pattern=pattern),))

    a = build_mesh(layout_from_codes(coupon(1.0)), 0.5)
    b = build_mesh(layout_from_codes(coupon(2.0)), 0.5)
    shift = np.array([1.0, -2.0, 3.0])
    moved = transfer_positions(a, a.vertices + shift, b)
    assert np.allclose(moved - b.vertices, shift)
    assert np.allclose(transfer_positions(a, a.vertices, a), a.vertices)


def test_loop_lowers_the_distance_and_records_both(small_bowl) -> None:  # type: ignore[no-untyped-def]
    codes, calibration, target = small_bowl
    settings = OptimizeSettings(max_iterations=2, tolerance_mm=0.0)
    result = optimize(codes, calibration, target, settings, lambda _: None)
    assert not result.reached and result.stop_reason  # 0 mm cannot be reached: it says so
    # the kept and the open-loop folds are converged to tol; the trials only to trial_tol,
    # which moves a fold's distances by well under 0.01 mm
    assert result.best.tol == result.open_loop.tol == settings.tol < settings.trial_tol
    assert result.best.converged and result.open_loop.converged
    rms = [h["hausdorff_rms_mm"] for h in result.history if h["phase"] == "phi"]
    # the phi phase starts from the family closest by rms: the open loop's or another's
    start = next(t for t in result.families_tried if t["family"] == result.start_family)
    assert rms[0] == pytest.approx(start["hausdorff_rms_mm"], abs=0.01)
    assert start["hausdorff_rms_mm"] == min(t["hausdorff_rms_mm"] for t in result.families_tried)
    if result.start_family is None and start["fold"] == "heating ramp":
        assert rms[0] == pytest.approx(result.open_loop.distance.rms_mm, abs=0.01)
    assert result.families_tried[0]["fold"] in ("heating ramp", "from flat")
    assert all(b < a for a, b in itertools.pairwise(rms))  # accepted = better
    # the distance phase starts from the best fold by the max and accepts only a lower max
    later = [h["hausdorff_max_mm"] for h in result.history if h["phase"] == "distance"]
    assert all(b < a for a, b in itertools.pairwise(later))
    phase_one = [h["hausdorff_max_mm"] for h in result.history if h["phase"] == "phi"]
    assert not later or later[0] < min(phase_one)
    # the result is the fold of all the loop made that is closest by the max distance
    assert result.best.distance.max_mm <= result.open_loop.distance.max_mm + 0.01
    assert result.best.distance.max_mm <= min(h["hausdorff_max_mm"] for h in result.history) + 0.01
    record = result.to_json()
    assert set(record) >= {"open_loop", "optimized", "history", "reached_tolerance"}
    for side in ("open_loop", "optimized"):
        assert len(record[side]["patches"]) == len(tunable(codes))
    if result.best is not result.open_loop:  # then the optimised codes differ from it
        assert result.codes.patches != result.open_loop.codes.patches


def test_reached_tolerance_stops_at_once(small_bowl) -> None:  # type: ignore[no-untyped-def]
    codes, calibration, target = small_bowl
    result = optimize(
        codes, calibration, target, OptimizeSettings(tolerance_mm=100.0), lambda _: None
    )
    assert result.reached and result.stop_reason == "tolerance reached"
    assert len(result.history) == 1 and result.codes == codes_for(
        codes, calibration, {p.key: p.phi for p in tunable(codes)}
    )


def test_optimize_needs_a_lookup(small_bowl) -> None:  # type: ignore[no-untyped-def]
    from shrinkfold.errors import ShrinkfoldError

    codes, calibration, target = small_bowl
    with pytest.raises(ShrinkfoldError, match="no pattern lookup"):
        optimize(codes, replace(calibration, lookup=None), target, OptimizeSettings(), print)


def test_optimize_cli_errors(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    codes = tmp_path / "c.json"
    run = cli("codes", ROOT / "designs" / "coupons.py", "-o", codes)
    assert run.returncode == 0, run.stderr
    bad = cli("build", codes, "--optimize", sim=True)
    assert bad.returncode == 1
    errors = [line for line in bad.stderr.splitlines() if line.startswith("shrinkfold: error:")]
    assert len(errors) == 1 and errors[0].startswith("shrinkfold: error: --optimize:")
    assert "no target surface" in errors[0]
    skipped = cli("build", ROOT / "designs" / "bowl.py", "--optimize", "--skip", "sim")
    assert skipped.returncode == 1 and "drop 'sim'" in skipped.stderr
    nothing = cli("optimize", tmp_path / "nowhere")
    assert nothing.returncode == 1 and "not a build folder" in nothing.stderr
    bowl = ROOT / "designs" / "bowl.py"
    alone = cli("build", bowl, "--tolerance-mm", "0.5", "--skip", "sim,masks")
    assert alone.returncode == 1 and "add --optimize" in alone.stderr
    for bad_tolerance in ("0", "-1", "nan"):
        wrong = cli("build", bowl, "--optimize", "--tolerance-mm", bad_tolerance)
        assert wrong.returncode == 1 and "--tolerance-mm" in wrong.stderr, wrong.stderr


def test_optimize_command_rebuilds_the_folder(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "bowl"
    args = [f"--set={a}" for a in SMALL_BOWL]
    run = cli("build", ROOT / "designs" / "bowl.py", "-o", out, *args, "--skip", "sim,masks")
    assert run.returncode == 0, run.stderr
    again = cli("optimize", out)
    assert again.returncode == 0, again.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    opt = metrics["optimization"]
    assert opt["open_loop"]["hausdorff_mm"]["max"] >= opt["optimized"]["hausdorff_mm"]["max"]
    assert (out / "error_map_open_loop.png").is_file() and (out / "error_map.png").is_file()
    check = json.loads((out / "check.json").read_text())
    assert any(c["name"] == "optimize" for c in check["checks"])
    assert "masks" not in {p.name for p in out.iterdir()}  # the recorded --skip is kept
    report = (out / "report.html").read_text()
    assert 'id="optimization"' in report
    assert "open loop: distance to the target" in report and "optimised: distance" in report


def test_optimize_command_takes_a_tolerance_and_runs_again(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "bowl"
    args = [f"--set={a}" for a in SMALL_BOWL]
    run = cli("build", ROOT / "designs" / "bowl.py", "-o", out, *args, "--skip", "sim,masks,report")
    assert run.returncode == 0, run.stderr
    loose = cli("optimize", out, "--tolerance-mm", "50")
    assert loose.returncode == 0, loose.stderr
    opt = json.loads((out / "metrics.json").read_text())["optimization"]
    # an open loop within the tolerance stops at once
    assert opt["tolerance_mm"] == 50 and opt["reached_tolerance"] and len(opt["history"]) == 1
    assert opt["stop"] == "tolerance reached"
    assert opt["optimized"]["hausdorff_mm"] == opt["open_loop"]["hausdorff_mm"]
    # the rebuilt folder records the build command it is: optimize runs on it again, and a
    # tolerance given then wins over the recorded one
    for given, expected in ((None, 50.0), ("40", 40.0), (None, 40.0)):
        again = cli("optimize", out, *(() if given is None else ("--tolerance-mm", given)))
        assert again.returncode == 0, again.stderr
        opt = json.loads((out / "metrics.json").read_text())["optimization"]
        assert opt["tolerance_mm"] == expected
        command = json.loads((out / "provenance.json").read_text())["command"]
        recorded = make_parser().parse_args(command[command.index("build") :])
        assert sorted(recorded.assignments) == sorted(SMALL_BOWL)
        assert recorded.skip == "masks,report" and recorded.optimize
        assert recorded.tolerance_mm == expected and command.count("-o") == 1


def test_the_optimize_benchmark_reports_the_loop_against_the_issue_targets() -> None:
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "bench/optimize_bench.py", "bowl", "gentle_cylinder", "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr
    bowl, cylinder = json.loads(run.stdout.strip().splitlines()[-1])["designs"]
    assert bowl["design"] == "bowl" and bowl["stop"]
    assert bowl["max_mm"] <= bowl["open_max_mm"]
    assert bowl["ratio"] == round(bowl["open_max_mm"] / bowl["max_mm"], 3)
    assert bowl["met"] == (2 * bowl["max_mm"] <= bowl["open_max_mm"])
    assert "bowl" in run.stdout.splitlines()[1]  # the table's row
    # issue 7's gentle cylinder (radius 12 mm): max within 2 %, mean within 0.5 % of the
    # diameter, reached from the cut stretched along the axis (test_axial_stretch_* below)
    assert cylinder["design"] == "gentle_cylinder" and cylinder["tolerance_mm"] == 0.48
    assert cylinder["met"] == (cylinder["max_mm"] <= 0.48 and cylinder["mean_mm"] <= 0.12)
    assert cylinder["met"], cylinder
    assert cylinder["stop"] == "tolerance reached"
    assert cylinder["final_max_mm"] <= 0.48 and cylinder["final_mean_mm"] <= 0.12  # the build's
    assert cylinder["cut_stretch"]["axis_deg"] == pytest.approx(30.0, abs=0.01)
    assert cylinder["cut_flattening"] == "ARAP"  # a developable part: never clamped
    # the bowl (a clamped dome) kept its own cut, within the clamps' reach, or the ARAP one
    assert bowl["cut_flattening"] in (None, "ARAP")


def test_family_alternatives_are_the_other_covering_families(small_bowl) -> None:  # type: ignore[no-untyped-def]
    from shrinkfold.sim.optimize import alternative_families

    codes, calibration, _ = small_bowl
    labels = alternative_families(calibration, tunable(codes))
    for label in labels:
        fams = [f for f in calibration.lookup.families["dual_axis"] if f.label == label]
        assert fams and any(f.covers(p.phi) for f in fams for p in tunable(codes))
    # preferring one makes the patches it covers use it
    for label in labels:
        keys = [p.key for p in tunable(codes)]
        preferred = codes_for(codes, calibration, {p.key: p.phi for p in tunable(codes)}, label)
        fam = next(f for f in calibration.lookup.families["dual_axis"] if f.label == label)
        for p in preferred.patches:
            if p.key in keys and fam.covers(p.phi):
                assert p.pattern is not None and p.pattern.kind == fam.template["kind"]


def test_the_preferred_family_keeps_its_patches_within_its_reach() -> None:
    from shrinkfold.sim.optimize import _family_bounds

    from shrinkfold.calibration import load_calibration
    from shrinkfold.codes import Patch

    cal = load_calibration()
    inside = Patch(0, 0, (5.0, 5.0), "one_axis", 30.0, 0.15, "up")
    outside = Patch(0, 1, (15.0, 5.0), "one_axis", 30.0, 0.125, "up")
    dual = Patch(0, 2, (25.0, 5.0), "dual_axis", 0.0, 0.09, "up")
    lo, hi = np.zeros(3), np.full(3, 1.0)
    lo2, hi2 = _family_bounds(cal, [inside, outside, dual], "1 bar", lo, hi)
    bar = next(f for f in cal.lookup.families["one_axis"] if f.label == "1 bar")  # type: ignore[union-attr]
    assert (lo2[0], hi2[0]) == bar.phi_range  # it covers 0.15: held to its reach
    assert (lo2[1], hi2[1]) == (0.0, 1.0) and (lo2[2], hi2[2]) == (0.0, 1.0)  # the others are free
    assert _family_bounds(cal, [inside], None, lo[:1], hi[:1]) == (lo[:1], hi[:1])


def test_requested_clamp_edges_move_the_clamps(full_bowl) -> None:  # type: ignore[no-untyped-def]
    codes, calibration, _ = full_bowl
    edges = {p.key: p.pattern.clamp_mm for p in codes.patches if p.pattern and p.pattern.clamp_mm}
    psi = {p.key: p.phi for p in tunable(codes)}
    smaller = {k: max(0.5, e - 1.5) for k, e in edges.items()}  # type: ignore[operator]
    moved = codes_for(codes, calibration, psi, clamps=smaller)
    same = codes_for(codes, calibration, psi)
    for a, b in zip(moved.patches, same.patches, strict=True):
        assert a.pattern is not None and b.pattern is not None
        if a.key not in edges:
            assert a.pattern.clamp_mm is None and b.pattern.clamp_mm is None
            continue
        assert a.pattern.clamp_mm is not None and b.pattern.clamp_mm is not None
        assert a.pattern.clamp_mm < b.pattern.clamp_mm  # refitted near the request, smaller
        assert abs(a.pattern.clamp_mm - smaller[a.key]) <= 3.0


def test_the_distance_phase_moves_the_clamps(full_bowl) -> None:  # type: ignore[no-untyped-def]
    # the full bowl (7 of 9 patches clamped), no phi phase and its crosses kept (no family
    # trials): one distance step over the clamps' edges must lower the max distance, and move
    # some clamp. (From the islands family's trial fold, 2.18 mm, the linear model's steps
    # raised the max at every trust down to an eighth, with any solver tolerance.)
    codes, calibration, target = full_bowl
    settings = OptimizeSettings(
        max_iterations=0, distance_steps=1, tolerance_mm=0.0, family_trials=False
    )
    result = optimize(codes, calibration, target, settings, lambda _: None)
    assert [t["family"] for t in result.families_tried] == [None]  # no other family folded
    assert result.best.family is None
    assert result.best.distance.max_mm < result.open_loop.distance.max_mm
    assert result.history[-1]["phase"] == "distance"
    # the fold kept was made with requested clamp edges other than the mapper's, and its
    # codes carry clamps that moved
    clamped = [p for p in tunable(codes) if p.pattern and p.pattern.clamp_mm]
    start = np.array([p.pattern.clamp_mm for p in clamped], dtype=float)  # type: ignore[union-attr]
    assert result.best.clamps is not None and len(result.best.clamps) == len(start) >= 7
    assert np.abs(result.best.clamps - start).max() > 0.01
    printed = [result.codes.patch(*p.key).pattern for p in clamped]
    assert any(q is not None and q.clamp_mm != p.pattern.clamp_mm for p, q in  # type: ignore[union-attr]
               zip(clamped, printed, strict=True))  # fmt: skip
    # a clamped patch moves by its clamp alone: its requested phi is the designed one
    assert result.best.psi is not None
    keys = [p.key for p in tunable(codes)]
    for p in clamped:
        assert result.best.psi[keys.index(p.key)] == pytest.approx(p.phi)
    # and the kept codes are the ones its record says: its family first, its phi, its clamps
    psi = dict(zip([p.key for p in tunable(codes)], result.best.psi.tolist(), strict=True))
    edges = dict(zip([p.key for p in clamped], result.best.clamps.tolist(), strict=True))
    again = codes_for(codes, calibration, psi, result.best.family, edges)
    assert result.codes == again


@hypothesis.settings(max_examples=40, deadline=None)
@hypothesis.given(st.integers(0, 10_000), st.integers(1, 4), st.integers(2, 40), st.booleans())
def test_minimax_step_is_the_lowest_linear_max_in_its_box(
    seed: int, n: int, k: int, about_zero: bool
) -> None:
    # the programme's step lies in the box (which need not hold 0), its reported max is the
    # linear model's max there, and no point of the box (corners, random points) is lower
    from shrinkfold.sim.optimize import minimax_step

    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 2.0, k)
    J = rng.normal(0.0, 10.0, (k, n))
    if about_zero:
        lower, upper = -rng.uniform(0.001, 0.05, n), rng.uniform(0.001, 0.05, n)
    else:
        lower = rng.uniform(-0.05, 0.05, n)
        upper = lower + rng.uniform(0.0, 0.05, n)
    step, predicted = minimax_step(d, J, lower, upper)
    assert np.all(step >= lower - 1e-9) and np.all(step <= upper + 1e-9)
    assert predicted == pytest.approx(float((d + J @ step).max()), abs=1e-7)
    corners = np.array(np.meshgrid(*zip(lower, upper, strict=True))).reshape(n, -1).T
    inside = lower + rng.uniform(0, 1, (500, n)) * (upper - lower)
    others = (d[None, :] + np.concatenate([corners, inside]) @ J.T).max(axis=1)
    assert predicted <= others.min() + 1e-7


def test_minimax_step_leaves_an_idle_variable_at_rest() -> None:
    # a variable no distance depends on stays at 0, or at its bound nearest 0
    from shrinkfold.sim.optimize import minimax_step

    d = np.array([1.0, 0.8])
    J = np.array([[2.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    step, predicted = minimax_step(d, J, np.array([-0.1, -0.1, 0.02]), np.array([0.1, 0.1, 0.05]))
    assert step[1] == pytest.approx(0.0, abs=1e-9) and step[2] == pytest.approx(0.02)
    # the first: 1 + 2 s = 0.8 - s at s = -0.0667
    assert step[0] == pytest.approx(-0.2 / 3, abs=1e-7)
    assert predicted == pytest.approx(1.0 - 0.4 / 3, abs=1e-7)


@hypothesis.settings(max_examples=40, deadline=None)
@hypothesis.given(st.integers(0, 10_000), st.integers(1, 5), st.integers(1, 30))
def test_broyden_update_fits_the_trial_and_keeps_the_rest(seed: int, n: int, k: int) -> None:
    # after the update the linear model gives the trial's distances at its step, and moves
    # along any direction across the step exactly as before
    from shrinkfold.sim.optimize import broyden_update

    rng = np.random.default_rng(seed)
    d, made = rng.uniform(0.0, 2.0, k), rng.uniform(0.0, 2.0, k)
    J, step = rng.normal(0.0, 10.0, (k, n)), rng.normal(0.0, 0.02, n)
    hypothesis.assume(float(step @ step) > 1e-10)
    updated = broyden_update(J, d, step, made)
    assert np.allclose(d + updated @ step, made, atol=1e-9)
    across = rng.normal(size=n)
    across -= (across @ step) / (step @ step) * step
    assert np.allclose(updated @ across, J @ across, atol=1e-9)
    assert broyden_update(J, d, np.zeros(n), made) is J


@pytest.mark.parametrize(
    ("trust", "gain", "expected"),
    [
        (0.01, 0.9, 0.02),  # a good model: twice the box
        (0.02, 0.9, 0.02),  # ... up to the largest
        (0.01, 0.5, 0.01),  # a fair one: the same box
        (0.01, 0.1, 0.005),  # a poor one: half the box
        (0.005, 0.1, 0.005),  # ... never under twice the smallest (0.0025)
        (0.0025, 0.5, 0.005),  # after a step in the smallest box, two boxes again
    ],
)
def test_next_trust_follows_the_gain(trust: float, gain: float, expected: float) -> None:
    from shrinkfold.sim.optimize import next_trust

    assert next_trust(trust, gain, 0.0025, 0.02) == pytest.approx(expected)


def _cap(n: int, half_mm: float, radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A spherical cap over a square grid: vertices (n*n, 3) mm, triangles (2(n-1)^2, 3)."""
    u = np.linspace(-half_mm, half_mm, n)
    x, y = (a.reshape(-1) for a in np.meshgrid(u, u, indexing="ij"))
    z = np.sqrt(radius_mm**2 - x**2 - y**2) - radius_mm
    i, j = (a.reshape(-1) for a in np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij"))
    v = i * n + j
    faces = np.concatenate([np.stack([v, v + n, v + 1], 1), np.stack([v + 1, v + n, v + n + 1], 1)])
    return np.stack([x, y, z], axis=1), faces.astype(np.int64)


def test_distance_rates_follow_the_realignment() -> None:
    # the rates of the distances predict what fold_distance measures after the fold's
    # vertices move: a rigid motion changes nothing (the alignment takes it back), and a bump
    # on one side is predicted far better than with the alignment held
    from shrinkfold.sim.metrics import fold_distance
    from shrinkfold.sim.optimize import distance_rates

    target = _cap(41, 10.0, 25.0)
    fold_V, fold_F = _cap(57, 10.0, 30.0)  # shallower, and sampled otherwise
    base = fold_distance(fold_V, fold_F, *target)
    a = base.aligned
    centre = a.mean(axis=0)
    spin, shift = np.array([0.02, -0.03, 0.01]), np.array([0.05, 0.0, -0.04])
    rigid = np.cross(spin, a - centre + np.array([1.0, 2.0, 0.0])) + shift
    up = np.array([0.0, 0.0, 1.0])
    bump = np.exp(-((a[:, 0] - 6.0) ** 2 + (a[:, 1] - 2.0) ** 2) / 6.0)[:, None] * up
    d, J = distance_rates(a, fold_F, np.stack([rigid, bump]), target)
    # the distances a failed trial corrects J with come in the same order (broyden_update)
    from shrinkfold.sim.optimize import two_sided_distances

    assert np.array_equal(two_sided_distances(a, fold_F, target), d)
    n = len(a)
    assert np.abs(J[:, 0]).max() < 1e-9
    eps = 0.05
    moved = fold_distance(a + eps * bump, fold_F, *target)
    measured = moved.vertex_distance
    # (the distances are unsigned: a vertex the move takes through the target reads |d|)
    predicted = np.abs(d[:n] + eps * J[:n, 1])
    # the same rate with the alignment held: the distances' gradients alone
    from shrinkfold.sim.metrics import closest_points

    closest, dist = closest_points(*target, a)
    held = np.abs(d[:n] + eps * np.einsum("ki,ki->k", (a - closest) / dist[:, None], bump))
    err, err_held = np.abs(predicted - measured).max(), np.abs(held - measured).max()
    assert err_held > 0.003  # the bump tilts and lifts the fold's alignment
    assert err < 0.02 * err_held


def test_distance_rates_of_a_part_are_the_derivatives_of_its_folds(full_bowl) -> None:  # type: ignore[no-untyped-def]
    # the whole chain (weight rates, the Hessian solve, the realignment, the closest points)
    # on the bowl, whose patches all carry clamps: a clamp edge's column of the distance
    # Jacobian against the central difference of two re-folds. With the builds' sampled
    # coverage the re-folds move in steps (a clamp edge crossing a sample row), so the folds
    # here weight the resin by its exact area, the model the derivatives are taken of.
    from shrinkfold.sim.optimize import _clamp_of, distance_jacobian, fold_part
    from shrinkfold.sim.output import mid_surface
    from shrinkfold.sim.sensitivity import clamp_weight_derivatives
    from shrinkfold.sim.stage import material_from_calibration

    codes, calibration, target = full_bowl
    settings = OptimizeSettings(coverage="exact")
    material = material_from_calibration(calibration, codes)
    keys = [p.key for p in tunable(codes)]
    psi = np.array([p.phi for p in tunable(codes)])
    clamped = [k for k in keys if _clamp_of(codes, k)]
    edges = np.array([float(_clamp_of(codes, k) or 0.0) for k in clamped])

    def at(edge: np.ndarray) -> Codes:
        return codes_for(codes, calibration, dict(zip(keys, psi.tolist(), strict=True)), None,
                         dict(zip(clamped, edge.tolist(), strict=True)))  # fmt: skip

    base = fold_part(at(edges), calibration, material, target, settings, None, 1e-7)
    assert base.solver is not None
    extra = clamp_weight_derivatives(base.mesh, base.solver.weights, at, edges, clamped)
    d, J = distance_jacobian(base, lambda _: at(edges), psi, keys, target, extra,
                             np.zeros(len(keys), dtype=bool))  # fmt: skip
    n = len(mid_surface(base.mesh)[0])
    j = clamped.index((0, 1))  # an edge patch's clamp
    step = 0.02
    folds = []
    for sign in (1.0, -1.0):
        moved = edges.copy()
        moved[j] += sign * step
        folds.append(fold_part(at(moved), calibration, material, target, settings, base, 1e-7))
    measured = (folds[0].distance.vertex_distance - folds[1].distance.vertex_distance) / (2 * step)
    rate = J[:n, len(keys) + j]
    far = d[:n] > 0.2  # (an unsigned distance has no derivative where it is 0)
    assert np.abs(rate[far]).max() > 0.1  # the clamp moves the fold
    assert np.corrcoef(measured[far], rate[far])[0, 1] > 0.999
    assert np.abs(measured - rate)[far].max() < 0.05 * np.abs(measured[far]).max()


def _surface(n: int, half: tuple[float, float], height) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """z = height(x, y) over a grid of n x n vertices on [-hx, hx] x [-hy, hy] (mm)."""
    x, y = (
        a.reshape(-1) for a in np.meshgrid(*(np.linspace(-h, h, n) for h in half), indexing="ij")
    )
    i, j = (a.reshape(-1) for a in np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij"))
    v = i * n + j
    faces = np.concatenate([np.stack([v, v + n, v + 1], 1), np.stack([v + 1, v + n, v + n + 1], 1)])
    return np.stack([x, y, height(x, y)], axis=1), faces.astype(np.int64)


def _converged_icp(V: np.ndarray, target: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """fold_distance's ICP (its probes, Kabsch onto the closest points) run to its fixed point."""
    from shrinkfold.sim.metrics import alignment_probes, closest_points
    from shrinkfold.sim.stage import align_rigid

    probes = alignment_probes(len(V), np.random.default_rng(0))
    for _ in range(20_000):
        closest, _ = closest_points(*target, V[probes])
        R, t = align_rigid(V[probes], closest)
        V = V @ R.T + t
        if np.abs(R - np.eye(3)).max() < 1e-14 and np.abs(t).max() < 1e-12:
            return V
    raise AssertionError("ICP did not settle")


def _rigid_fit(before: np.ndarray, after: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(w, t) of the small rigid motion after - before ~ w x (before - centre) + t."""
    arms = before - centre
    columns = [np.cross(e, arms).reshape(-1) for e in np.eye(3)]
    columns += [np.tile(e, len(arms)) for e in np.eye(3)]
    solution = np.linalg.lstsq(np.stack(columns, 1), (after - before).reshape(-1), rcond=None)
    return np.asarray(solution[0])


def test_realignment_is_the_response_of_the_converged_alignment() -> None:
    # a fold overhanging an asymmetric target (its probes' closest points on faces, on the
    # rim's edges and at its corners; the residuals q - c far from 0): the predicted motion
    # against the central difference of ICP run to its fixed point
    from shrinkfold.sim.metrics import realignment

    target = _surface(41, (8.0, 7.0), lambda x, y: 0.02 * x**2 + 0.05 * y**2 + 0.003 * x**3)
    fold = _surface(50, (10.0, 10.0), lambda x, y: 0.025 * x**2 + 0.045 * y**2)[0]
    a = _converged_icp(fold + (target[0].mean(0) - fold.mean(0)), target)
    twist = np.stack([0.01 * a[:, 0] * a[:, 1], np.zeros(len(a)), 0.01 * a[:, 0] ** 2], 1)
    predicted = realignment(a, twist[None], target)[:, 0]
    eps = 1e-5
    ends = [_converged_icp(a + s * eps * twist, target) for s in (1.0, -1.0)]
    fits = [
        _rigid_fit(a + s * eps * twist, e, a.mean(0)) for s, e in zip((1, -1), ends, strict=True)
    ]
    measured = (fits[0] - fits[1]) / (2 * eps)
    assert np.abs(measured).max() > 0.05
    # (measured 3e-7 of the largest; without the dq x r term 1.6 %)
    assert np.abs(predicted - measured).max() < 1e-4 * np.abs(measured).max()


def test_realignment_holds_what_its_probes_barely_hold(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # a fold inside a larger, nearly symmetric paraboloid: one slide is held by 6e-5 of the
    # best held motion, where the plain least squares answers a bump with millimetres per unit
    import shrinkfold.sim.metrics as metrics
    from shrinkfold.sim.metrics import fold_distance, realignment

    def target_height(x, y):  # type: ignore[no-untyped-def]
        return 0.02 * x**2 + 0.05 * y**2 + 0.003 * x**3 + 0.002 * x * y**2

    target = _surface(61, (12.0, 12.0), target_height)
    fold_V, fold_F = _surface(
        40, (8.0, 8.0), lambda x, y: 0.025 * x**2 + 0.045 * y**2 + 0.0025 * x**3
    )
    a = fold_distance(fold_V, fold_F, *target).aligned
    up = np.array([0.0, 0.0, 1.0])
    bump = np.exp(-((a[:, 0] - 3.0) ** 2 + (a[:, 1] - 2.0) ** 2) / 6.0)[:, None] * up
    held = realignment(a, bump[None], target)[:, 0]
    monkeypatch.setattr(metrics, "REALIGNMENT_RCOND", None)
    free = realignment(a, bump[None], target)[:, 0]
    assert np.abs(free).max() > 5.0  # mm (or rad) per unit of the bump
    assert np.abs(held).max() < 0.5


def _mapped(design: str) -> tuple[Codes, object]:
    _, codes = load_source(ROOT / "designs" / f"{design}.py", BuildOptions())
    calibration, _ = resolve_calibration(codes, None)
    return resolve_patterns(codes, calibration, design), calibration


def test_axial_stretch_is_the_ratio_of_the_two_shrinks_along_the_common_axis(full_bowl) -> None:  # type: ignore[no-untyped-def]
    from shrinkfold.sim.optimize import axial_stretch
    from shrinkfold.sim.stage import material_from_calibration

    codes, calibration = _mapped("gentle_cylinder")
    stretch = axial_stretch(codes, calibration)  # type: ignore[arg-type]
    simulated = material_from_calibration(calibration, codes).shrink_ratio  # type: ignore[arg-type]
    assert simulated < calibration.shrink_ratio  # type: ignore[attr-defined]
    assert stretch is not None
    assert stretch[0] == pytest.approx(calibration.shrink_ratio / simulated, rel=1e-12)  # type: ignore[attr-defined]
    assert stretch[1] == pytest.approx(30.0, abs=0.01)  # the mapped axes: 30.0015
    # a cut sized with the simulator's own R needs none
    same = replace(codes, film=replace(codes.film, shrink_ratio=simulated))
    assert axial_stretch(same, calibration) is None  # type: ignore[arg-type]
    # domes (dual-axis) and the flower's petals (one-axis, radial axes) have no common axis
    assert axial_stretch(full_bowl[0], full_bowl[1]) is None
    flower, calibration = _mapped("flower")
    assert axial_stretch(flower, calibration) is None  # type: ignore[arg-type]

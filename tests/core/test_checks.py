"""Design-rule checks: the 0.5 mm rule, gaps, fusion of neighbours, resin on film, printer field."""

from __future__ import annotations

from dataclasses import replace

import pytest

from shrinkfold.calibration import assign_patterns, load_calibration
from shrinkfold.checks import Check, first_failure, layout_checks, summary
from shrinkfold.codes import Codes, Patch, Pattern
from shrinkfold.layout import layout_from_codes

CAL = load_calibration()
FIELD = (96.0, 54.0)


def run(*patches: Patch, field: tuple[float, float] = FIELD) -> list[Check]:
    codes = assign_patterns(Codes(10.0, tuple(patches)), CAL)
    return layout_checks(codes, layout_from_codes(codes), CAL, field, "mipsl_1080p")


def failed(checks: list[Check]) -> dict[str, list[Check]]:
    out: dict[str, list[Check]] = {}
    for c in checks:
        if c.failed:
            out.setdefault(c.name, []).append(c)
    return out


def bars(row: int, col: int, width: float, axis: float = 0.0, **kw: object) -> Patch:
    L = 10.0
    return Patch(
        row,
        col,
        ((col + 0.5) * L, (row + 0.5) * L),
        "one_axis",
        axis,
        0.24,
        "up",
        pattern=Pattern("bars", "bottom", width, **kw),  # type: ignore[arg-type]
    )


def test_a_05_mm_bar_is_legal_and_04_is_not() -> None:
    assert not failed(run(bars(0, 0, 0.5)))
    bad = failed(run(bars(0, 0, 0.4)))
    assert set(bad) == {"min_feature"}
    messages = " ".join(c.detail for c in bad["min_feature"])
    assert "0.400 mm" in messages and "0.226-0.313" in messages


def test_derived_width_below_minimum_fails_with_the_printable_range() -> None:
    # a calibration without a pattern lookup interpolates Table 2 to 0.268 mm bars
    bare = replace(CAL, lookup=None)
    codes = assign_patterns(Codes(10.0, (Patch(0, 0, (5, 5), "one_axis", 0.0, 0.15, "up"),)), bare)
    checks = layout_checks(codes, layout_from_codes(codes), bare, FIELD, "mipsl_1080p")
    bad = failed(checks)
    assert bad["min_feature"][0].patch == (0, 0)
    assert "0.268 mm" in bad["min_feature"][0].detail


def test_gap_between_bars_below_05_mm_fails() -> None:
    # three 3.0 mm bars on 10 mm leave 0.33 mm gaps
    bad = failed(run(bars(0, 0, 3.0)))
    assert "min_gap" in bad


def test_bars_that_run_on_into_the_neighbour_are_intended() -> None:
    # axis 0: bars run along y, so they continue into the patch above
    assert not failed(run(bars(0, 0, 1.0), bars(1, 0, 1.0)))


def test_bars_meeting_a_neighbour_side_on_fuse_unintentionally() -> None:
    # axis 0 bars end on the top edge of (0, 0); the patch above has axis-90 bars whose first
    # bar runs along that edge region only 1/6 L away; make it touch with a wide bar
    checks = run(bars(0, 0, 1.0), bars(1, 0, 3.3, axis=90.0, count=1, length_mm=None))
    codes_gap = failed(checks)
    assert "neighbour_fusion" not in codes_gap  # a single centred bar is 3.35 mm from the edge
    wide = Patch(
        1,
        0,
        (5, 15),
        "dual_axis",
        0.0,
        0.15,
        "up",
        pattern=Pattern("cross", "bottom", 2.0, arm_length_mm=10.0),
    )
    bad = failed(run(bars(0, 0, 1.0), wide))
    assert bad["neighbour_fusion"][0].patch == (0, 0)


def test_crosses_with_default_arms_do_not_fuse() -> None:
    a = Patch(0, 0, (5, 5), "dual_axis", 0.0, 0.15, "up")
    b = Patch(0, 1, (15, 5), "dual_axis", 0.0, 0.15, "up")
    assert not failed(run(a, b))
    # a full-length arm ends 0.5 mm from the default neighbour: still legal
    long_arms = Pattern("cross", "bottom", 2.0, arm_length_mm=10.0)
    a_long = Patch(0, 0, (5, 5), "dual_axis", 0.0, 0.15, "up", pattern=long_arms)
    assert not failed(run(a_long, b))
    b_long = Patch(0, 1, (15, 5), "dual_axis", 0.0, 0.15, "up", pattern=long_arms)
    assert "neighbour_fusion" in failed(run(a_long, b_long))


def test_one_axis_below_bare_film_reading_warns_but_passes() -> None:
    checks = run(Patch(0, 0, (5, 5), "one_axis", 0.0, 0.05, "up"))
    assert not failed(checks)
    warnings = [c for c in checks if c.severity == "warning"]
    assert warnings and warnings[0].name == "no_pattern" and warnings[0].patch == (0, 0)
    assert summary(checks)["ok"] is True


def test_printer_field_overshoot_in_mm() -> None:
    row = [Patch(0, c, (10 * c + 5, 5), "flat") for c in range(11)]
    bad = failed(run(*row))
    detail = bad["printer_field"][0].detail
    assert "110.0 x 10.0 mm" in detail and "14.00 mm too wide (try --printer mipsl_4k)" in detail
    assert "too tall" not in detail
    wide = [Patch(0, c, (10 * c + 5, 5), "flat") for c in range(20)]  # 200 mm: no field holds it
    detail = failed(run(*wide))["printer_field"][0].detail
    assert detail.endswith("104.00 mm too wide"), detail


def test_first_failure_is_one_line_naming_check_and_patch() -> None:
    err = first_failure(run(bars(0, 0, 0.4)))
    assert err is not None
    text = str(err)
    assert text.startswith("check min_feature failed at patch (0, 0)") and "\n" not in text


def test_neighbours_04_mm_apart_fail_the_gap_rule() -> None:
    a = Patch(
        0,
        0,
        (5, 5),
        "dual_axis",
        0.0,
        0.15,
        "up",
        pattern=Pattern("cross", "bottom", 2.0, arm_length_mm=10.0),
    )
    b = Patch(
        0,
        1,
        (15, 5),
        "dual_axis",
        0.0,
        0.15,
        "up",
        pattern=Pattern("cross", "bottom", 2.0, arm_length_mm=9.2),
    )
    assert "neighbour_fusion" in failed(run(a, b))


def test_a_sliver_left_by_the_outline_is_dropped_not_printed() -> None:
    from shrinkfold.codes import Piece

    # the outline cuts the right bar (x 7.83..9.17 for 1.33 mm bars) to a 0.2 mm sliver
    piece = Piece(((0.0, 0.0), (8.03, 0.0), (8.03, 10.0), (0.0, 10.0)))
    patch = Patch(0, 0, (5, 5), "one_axis", 0.0, 0.24, "up", clipped=True)
    codes = assign_patterns(Codes(10.0, (patch,), outline=(piece,)), CAL)
    width = codes.patches[0].pattern.bar_width_mm  # type: ignore[union-attr]
    assert width is not None and width > 0.5
    layout = layout_from_codes(codes)
    assert not failed(layout_checks(codes, layout, CAL, FIELD, "x"))
    # two whole bars are kept exactly; the 0.2 mm piece of the third is gone
    (region,) = layout.resin["bottom"]
    assert len(region.polygons) == 2
    area = sum(abs(_ring_area(p.outer)) for p in region.polygons)
    assert area == pytest.approx(2 * width * 10.0, rel=1e-6)


def _ring_area(ring: object) -> float:
    import numpy as np

    r = np.asarray(ring)
    return 0.5 * float(
        np.dot(r[:, 0], np.roll(r[:, 1], -1)) - np.dot(r[:, 1], np.roll(r[:, 0], -1))
    )


def test_check_json_reads_back_as_written(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from shrinkfold.checks import read_checks, write_checks
    from shrinkfold.errors import ShrinkfoldError

    checks = [
        Check("resin_inside", True, "all resin on the film"),
        Check("no_pattern", False, "bare", (2, 0), "warning"),
        Check("min_feature", False, "0.4 mm bar", (1, 3)),
    ]
    write_checks(checks, tmp_path / "check.json")
    assert read_checks(tmp_path / "check.json") == checks
    for bad in (
        '{"checks": [{"name": "x"}]}',
        '{"checks": ["x"]}',
        '{"checks": [{"name": "x", "ok": 1, "detail": ""}]}',
        '{"checks": [{"name": "x", "ok": false, "detail": "", "severity": "info"}]}',
        "[]",
    ):
        (tmp_path / "bad.json").write_text(bad)
        with pytest.raises(ShrinkfoldError, match=r"bad\.json: not a check\.json"):
            read_checks(tmp_path / "bad.json")

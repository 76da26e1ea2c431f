"""Fig. 6 as data: the shipped shrink-vs-temperature profile, its validation, the heating ramp."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from shrinkfold.sim.mesh import build_mesh
from shrinkfold.sim.model import Material
from shrinkfold.sim.stage import (
    SimSettings,
    frame_label,
    heating_ramp,
    material_at,
    material_from_calibration,
    run_simulation_stage,
    simulate_layout,
)

from shrinkfold.calibration import SHIPPED_DIR, load_calibration, parse_calibration
from shrinkfold.codes import Codes, Patch, Pattern
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.layout import layout_from_codes
from shrinkfold.profile_data import linear_profile, parse_shrink_profile, shrink_profile

TEXT = (SHIPPED_DIR / "default.toml").read_text(encoding="utf-8")
TEMPS = "temperature_c = [23.0, 98.0, 99.0, 100.0, 101.0, 102.0, 103.0, 104.0, 105.0, 106.0, 107.0, 108.0]"  # noqa: E501
FRACS = "fraction = [0.0, 0.0, 0.014, 0.054, 0.117, 0.202, 0.304, 0.423, 0.554, 0.696, 0.845, 1.0]"


def edited(old: str, new: str) -> str:
    assert old in TEXT
    return TEXT.replace(old, new, 1)


def test_shipped_profile_rises_from_room_temperature_to_the_folding_temperature() -> None:
    cal = load_calibration()
    profile = shrink_profile(cal)
    assert profile.source == "calibration 'default' [shrink_profile]"
    temps, fracs = np.array(profile.temperatures_c), np.array(profile.fractions)
    assert np.all(np.diff(temps) > 0) and np.all(np.diff(fracs) >= 0)
    # endpoints: nothing at room temperature, the whole (fitted) shrink at the oven's 108 C
    assert profile.room_c == 23.0 and profile.fraction_at(profile.room_c) == 0.0
    assert profile.folding_c == cal.temperature_c == 108.0
    assert profile.fraction_at(cal.temperature_c) == 1.0
    # the film starts above 98 C (Sec. 3.1); half of the shrink is reached near 104-105 C
    assert profile.onset_c == 98.0 and profile.fraction_at(97.0) == 0.0
    assert 0.4 < profile.fraction_at(104.5) < 0.6
    dense = [profile.fraction_at(t) for t in np.linspace(0.0, 130.0, 1301)]
    assert np.all(np.diff(dense) >= 0) and dense[0] == 0.0 and dense[-1] == 1.0
    assert profile.ramp(5) == [100.0, 102.0, 104.0, 106.0, 108.0]
    assert profile.side_fractions == profile.fractions  # no side_fraction column shipped


def test_a_calibration_without_a_profile_heats_linearly() -> None:
    lines = [
        ln for ln in TEXT.splitlines() if not ln.startswith(("temperature_c = [", "fraction ="))
    ]
    text = "\n".join(ln for ln in lines if ln != "[shrink_profile]") + "\n"
    assert parse_shrink_profile(text, "mine.toml") is None
    profile = shrink_profile(parse_calibration(text, "mine.toml"))
    assert profile == linear_profile(108.0, profile.source.split(":")[0])
    assert profile.fraction_at((23.0 + 108.0) / 2) == pytest.approx(0.5)
    assert profile.ramp(5)[-1] == 108.0 and profile.ramp(5)[0] == pytest.approx(40.0)


def test_a_side_fraction_column_moves_the_side_difference_on_its_own() -> None:
    text = edited(
        FRACS, FRACS + "\nside_fraction = [0, 0, 0.1, 0.3, 0.6, 1, 1.3, 1.5, 1.4, 1.3, 1.1, 1]"
    )
    profile = shrink_profile(parse_calibration(text, "mine.toml"))
    material = Material(shrink_ratio=0.9, side_difference=0.01)
    warm = material_at(material, profile, 104.0)
    assert warm.shrink_ratio == pytest.approx(1 - 0.423 * 0.1)
    assert warm.side_difference == pytest.approx(0.015)
    done = material_at(material, profile, 108.0)
    assert done.shrink_ratio == pytest.approx(0.9) and done.side_difference == pytest.approx(0.01)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("0.304, 0.423", "0.423, 0.304", "'fraction' must not fall: 0.304 at 104 C after 0.423"),
        ("0.845, 1.0]", "0.845, 0.9]", "'fraction' must be 0 at room temperature"),
        ("fraction = [0.0, 0.0,", "fraction = [0.01, 0.01,", "'fraction' must be 0 at room"),
        ("107.0, 108.0]", "107.0, 110.0]", "must end at the folding temperature"),
        ("101.0, 102.0", "102.0, 101.0", "'temperature_c' must rise: 101 C after 102 C"),
        ("0.845, 1.0]", "1.0]", "'fraction' has 11 values, 'temperature_c' has 12"),
        ("fraction = [0.0,", 'fraction = ["0",', "'fraction' must be an array of finite numbers"),
        ("\nfraction = [", "\nfractions = [", "unknown field 'fractions'"),
        (FRACS, "", "field 'fraction' is missing"),
        (f"{TEMPS}\n{FRACS}", "temperature_c = [108.0]\nfraction = [1.0]", "at least two rows"),
        ("fraction = [0.0, 0.0, 0.014", "fraction = [0.0, 0.0, -0.014", "must not fall"),
    ],
)
def test_a_malformed_profile_is_one_line_naming_the_file_and_field(
    old: str, new: str, message: str
) -> None:
    text = edited(old, new)
    cal = parse_calibration(text, "mine.toml")  # the curves parser does not read the table
    with pytest.raises(ShrinkfoldError) as err:
        shrink_profile(cal, "mine.toml")
    text_of = str(err.value)
    assert "\n" not in text_of
    assert text_of.startswith("mine.toml: [shrink_profile]: "), text_of
    assert message in text_of, text_of
    # without a file name, the calibration's own name
    with pytest.raises(ShrinkfoldError, match=r"^calibration 'default': \[shrink_profile\]: "):
        shrink_profile(cal)


def test_a_table_that_is_not_a_table_is_refused() -> None:
    text = edited(f"[shrink_profile]\n{TEMPS}\n{FRACS}", "")
    text = text.replace("temperature_c = 108.0\n", "temperature_c = 108.0\nshrink_profile = 3\n", 1)
    with pytest.raises(ShrinkfoldError, match=r"mine\.toml: \[shrink_profile\]: must be a table"):
        parse_shrink_profile(text, "mine.toml")


def coupon() -> Codes:
    return Codes(
        6.0,
        (
            Patch(
                0, 0, (3.0, 3.0), "one_axis", 0.0, 0.2, "up", pattern=Pattern("bars", "bottom", 1.0)
            ),
        ),
    )


def test_the_heating_frames_follow_the_profile(tmp_path: Path) -> None:
    cal = load_calibration()
    codes = coupon()
    metrics = run_simulation_stage(
        tmp_path, codes, layout_from_codes(codes), cal, SimSettings(), lambda _: None, "c"
    )
    heating = metrics["heating"]
    assert heating["profile"] == "calibration 'default' [shrink_profile]"
    assert heating["temperature_c"] == [23.0, 100.0, 102.0, 104.0, 106.0, 108.0]
    assert heating["shrink_fraction"] == [0.0, 0.054, 0.202, 0.423, 0.696, 1.0]
    gif = Image.open(tmp_path / "fold.gif")
    assert gif.n_frames == 6  # room temperature and five steps (the held copies merge)
    assert json.loads((tmp_path / "metrics.json").read_text())["heating"] == heating


def test_the_fold_grows_with_temperature_and_the_path_does_not_change_the_end() -> None:
    cal = load_calibration()
    layout = layout_from_codes(coupon())
    material = Material(shrink_ratio=0.93, side_difference=0.0, resin_stiffness=5.0)
    profile = shrink_profile(cal)
    fold = simulate_layout(layout, material, SimSettings(), lambda _: None, profile)
    depth = [float(np.ptp(f[:, 2])) for f in fold.frames]
    assert np.all(np.diff(depth) > 0), depth  # each hotter frame is deeper
    assert frame_label(fold, 0) == "23.0 \N{DEGREE SIGN}C, 0 % of the shrink"
    assert frame_label(fold, 3) == "104.0 \N{DEGREE SIGN}C, 42 % of the shrink"
    assert frame_label(fold, 5) == "108.0 \N{DEGREE SIGN}C, 100 % of the shrink"
    linear = simulate_layout(layout, material, SimSettings(), lambda _: None)
    assert linear.temperatures_c == [23.0, 40.0, 57.0, 74.0, 91.0, 108.0]
    # a different path through the same end state: the same fold (quasi-static, converged)
    assert fold.result.converged and linear.result.converged
    assert np.abs(fold.positions - linear.positions).max() < 1e-3
    assert np.ptp(fold.frames[2][:, 2]) < np.ptp(linear.frames[2][:, 2])  # 102 C vs 57 C


@pytest.mark.parametrize("steps", [-1, 6])
def test_the_heating_ramp_refuses_steps_outside_its_own(steps: int) -> None:
    cal = load_calibration()
    mesh = build_mesh(layout_from_codes(coupon()), 0.5)
    ramp = heating_ramp(
        mesh, material_from_calibration(cal), shrink_profile(cal), SimSettings(ramp_steps=5), steps
    )
    with pytest.raises(ValueError, match=r"steps -?\d+ not within 0\.\.5"):
        next(ramp)

"""Printer profiles: shipped ones load, bad ones are refused naming file and key."""

from __future__ import annotations

from pathlib import Path

import pytest
from shrinkfold.masks.profile import load_profile, shipped_profiles

from shrinkfold.errors import ShrinkfoldError


def test_shipped_profiles() -> None:
    assert shipped_profiles() == ["mipsl_1080p", "mipsl_4k"]
    default = load_profile()
    assert default.field_mm == pytest.approx((96.0, 54.0))
    assert load_profile("mipsl_4k").field_mm == pytest.approx((192.0, 108.0))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("display_pixels_x = 1920", "display_pixels_x = 0"), "'display_pixels_x' must be > 0"),
        (('orientation = "landscape"', 'orientation = "sideways"'), "orientation 'sideways'"),
        (("pixel_pitch_um = 50.0\n", ""), "lacks 'pixel_pitch_um'"),
        (("G1 Z{z_mm} F150", "G1 Z{height} F150"), "unknown placeholder"),
        (("baud = 115200", 'baud = "fast"'), "'baud' has the wrong type"),
        (
            ("display_pixels_y = 1080", "display_pixels_y = 100000"),
            "'display_pixels_y' is 100000, more than any projector has",
        ),
    ],
)
def test_bad_profiles(tmp_path: Path, edit: tuple[str, str], needle: str) -> None:
    text = (
        Path(__file__).resolve().parents[2] / "templates" / "printers" / "mipsl_1080p.toml"
    ).read_text()
    assert edit[0] in text
    path = tmp_path / "p.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ShrinkfoldError, match=needle) as err:
        load_profile(path)
    assert str(path) in str(err.value)


def test_unknown_profile_lists_the_shipped_ones() -> None:
    with pytest.raises(ShrinkfoldError, match="shipped: mipsl_1080p, mipsl_4k"):
        load_profile("nope")


def test_a_misspelt_key_is_one_warning_and_the_shipped_ones_have_none(tmp_path: Path) -> None:
    import warnings

    from shrinkfold.errors import ShrinkfoldWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", ShrinkfoldWarning)
        for name in ("mipsl_1080p", "mipsl_4k"):
            load_profile(name)
    text = (
        Path(__file__).resolve().parents[2] / "templates" / "printers" / "mipsl_1080p.toml"
    ).read_text()
    path = tmp_path / "typo.toml"
    path.write_text(text.replace("\nexposure_s =", "\nexposure_seconds = 8.0\nexposure_s =", 1))
    with pytest.warns(ShrinkfoldWarning, match=r"unknown keys ignored: exposure_seconds \("):
        load_profile(path)

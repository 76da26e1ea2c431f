"""Fixtures of the masks tests: built design folders (built once per session) and a fast profile."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from shrinkfold.masks.profile import load_profile
from shrinkfold.masks.stage import rewrite_masks

from shrinkfold.build import BuildOptions, build
from tests.conftest import ROOT

DESIGNS = ("coupons", "usc_letters")


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every design in designs/ built with the default printer (checks allowed to fail)."""
    out = {}
    base = tmp_path_factory.mktemp("built")
    for name in DESIGNS:
        result = build(
            ROOT / "designs" / f"{name}.py",
            BuildOptions(
                out=base / name, allow_failed_checks=True, skip=frozenset({"sim", "report"})
            ),
        )
        out[name] = result.out
    return out


def fast_profile_text() -> str:
    """The 1080p profile with 4 layers of 0.025 mm and exposures of tens of ms (printer tests)."""
    text = (ROOT / "templates" / "printers" / "mipsl_1080p.toml").read_text()
    for old, new in (
        ("layer_height_mm = 0.05", "layer_height_mm = 0.025"),
        ("exposure_s = 8.0", "exposure_s = 0.05"),
        ("first_exposure_s = 12.0", "first_exposure_s = 0.08"),
        ("peel_s = 1.0", "peel_s = 0.1"),
        ("settle_s = 0.5", "settle_s = 0.05"),
        ('name = "mipsl_1080p"', 'name = "fast_test"'),
    ):
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="session")
def fast_job(built: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The coupons' bottom job re-sliced with the fast profile: ``.../bottom.sl1`` (4 layers)."""
    folder = tmp_path_factory.mktemp("fast") / "coupons"
    shutil.copytree(built["coupons"], folder)
    profile_path = folder.parent / "fast.toml"
    profile_path.write_text(fast_profile_text())
    from shrinkfold.layout import read_layout

    rewrite_masks(folder, read_layout(folder / "layout.json"), load_profile(profile_path), print)
    return folder / "bottom.sl1"

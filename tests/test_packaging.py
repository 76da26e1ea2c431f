"""The wheel carries every subpackage (setuptools' package-dir mapping) and the shipped data."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

from tests.conftest import ROOT


def test_wheel_contains_every_subpackage_and_data(tmp_path: Path) -> None:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
        ],
        check=True,
        capture_output=True,
        cwd=tmp_path,
    )
    (wheel,) = tmp_path.glob("shrinkfold-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for module in (
        "shrinkfold/__init__.py",
        "shrinkfold/cad/__init__.py",
        "shrinkfold/cad/sheet.py",
        "shrinkfold/sim/__init__.py",
        "shrinkfold/masks/profile.py",
        "shrinkfold/report/codes_map.py",
        "shrinkfold/data/calibration/default.toml",
        "shrinkfold/schema/codes.schema.json",
        "shrinkfold/templates/printers/mipsl_1080p.toml",
        "shrinkfold/templates/designs/grid.py",
        "shrinkfold/py.typed",
    ):
        assert module in names, module
    # nothing generic lands at the top of site-packages
    assert not [n for n in names if n.split("/")[0] in {"cad", "sim", "masks", "templates"}]

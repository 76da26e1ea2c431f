"""``shrinkfold simulate OUT``: simulate an existing build folder again (e.g. finer elements)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from shrinkfold.sim.stage import SimSettings, run_simulation_stage

from shrinkfold.calibration import parse_calibration
from shrinkfold.checks import simulation_check
from shrinkfold.codes import read_codes
from shrinkfold.errors import ShrinkfoldError, check_positive_mm, staged_files
from shrinkfold.layout import read_layout
from shrinkfold.report.html import refresh_record


def simulate_folder(
    out: Path, element_mm: float | None, progress: Callable[[str], None]
) -> dict[str, Any]:
    """Read codes, layout and calibration from ``out``, simulate, write the fold outputs there
    (all of them or, on an error, none).

    Raises:
        ShrinkfoldError: ``out`` is not a build folder.
    """
    if element_mm is not None:
        check_positive_mm("--element-mm", element_mm)
    out = Path(out)
    for name in ("codes.json", "layout.json", "calibration.toml"):
        if not (out / name).is_file():
            raise ShrinkfoldError(
                f"{out}: not a build folder ({name} is missing); run shrinkfold build first"
            )
    codes = read_codes(out / "codes.json")
    layout = read_layout(out / "layout.json")
    text = (out / "calibration.toml").read_text(encoding="utf-8")
    calibration = parse_calibration(text, str(out / "calibration.toml")).for_patch_size(
        codes.patch_size_mm
    )
    settings = SimSettings(element_mm=SimSettings.element_mm if element_mm is None else element_mm)
    # staged: a fold that fails half-way (a solver error, ICP, Ctrl-C) leaves the old fold whole
    with staged_files(out) as stage:
        metrics = run_simulation_stage(
            stage, codes, layout, calibration, settings, progress, out.name, out / "target.ply"
        )
    check = simulation_check(
        bool(metrics["converged"]), metrics["iterations"], settings.max_iterations
    )
    refresh_record(out, [check])
    return metrics

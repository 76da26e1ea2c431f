"""report.html opens in Debian's headless Chromium: every section renders, images decode, no
console errors, not a blank page. The screenshots are kept in ``test-artifacts/``."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from collections.abc import Callable
from html.parser import HTMLParser
from io import BytesIO
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from tests.conftest import ROOT

ARTIFACTS = ROOT / "test-artifacts"
SECTIONS = ("summary", "codes", "fold", "patches", "masks", "checks", "settings")


def chromium() -> str:
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("chromium is missing: scripts/install.sh installs Debian's 'chromium' package")
    return exe


def run_chromium(page: Path, profile: Path, *mode: str) -> subprocess.CompletedProcess[str]:
    """Headless Chromium on ``page`` (no sandbox as root, nothing that phones home)."""
    return subprocess.run(
        [
            chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            *mode,
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        errors="replace",
        timeout=120,
    )


class _Dom(HTMLParser):
    """Section ids, image sources and the text of the rendered DOM."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.images: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "section" and a.get("id"):
            self.sections.append(str(a["id"]))
        if tag == "img":
            self.images.append(str(a.get("src", "")))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def console_errors(stderr: str) -> list[str]:
    """Chromium's ``CONSOLE`` log lines (the page has no scripts: any is a failure)."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def open_report(page: Path, tmp: Path, shot_name: str) -> _Dom:
    """Render ``page``: DOM checks, a screenshot in ``test-artifacts/``; return the DOM."""
    dom_run = run_chromium(page, tmp / "profile-dom", "--dump-dom")
    assert dom_run.returncode == 0, dom_run.stderr[-2000:]
    assert not console_errors(dom_run.stderr), console_errors(dom_run.stderr)
    dom = _Dom()
    dom.feed(dom_run.stdout)
    assert dom.sections == list(SECTIONS)
    for src in dom.images:  # every picture is embedded and decodes
        match = re.fullmatch(r"data:image/(png|gif|svg\+xml);base64,(.+)", src, re.S)
        assert match, src[:80]
        data = base64.b64decode(match.group(2))
        if match.group(1) == "svg+xml":
            assert data.lstrip().startswith((b"<svg", b"<?xml"))
        else:
            with Image.open(BytesIO(data)) as img:
                img.verify()

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / shot_name
    shot_run = run_chromium(
        page, tmp / "profile-shot", "--window-size=1280,2600", f"--screenshot={shot}"
    )
    assert shot_run.returncode == 0 and shot.is_file(), shot_run.stderr[-2000:]
    with Image.open(shot) as img:
        grey = img.convert("L")
        histogram = grey.histogram()
    # not blank: plenty of ink (dark text, tables, pictures), not one flat colour
    dark = sum(histogram[:128]) / (grey.width * grey.height)
    assert dark > 0.01, f"{shot}: looks blank ({dark:.4f} dark)"
    assert sum(1 for n in histogram if n) > 32
    return dom


@pytest.mark.slow
def test_report_of_a_simulated_build(cli: Callable[..., Any], root: Path, tmp_path: Path) -> None:
    out = tmp_path / "coupons"
    run = cli("build", root / "designs" / "coupons.py", "-o", out, "--quiet", sim=True)
    assert run.returncode == 0, run.stderr
    dom = open_report(out / "report.html", tmp_path, "report_coupons.png")
    text = " ".join(dom.text)
    assert "fold.gif" in text and "codes.svg" in text
    masks = sorted((out / "masks").glob("*/*.png"))  # both sides: the coupons print on both
    assert sum("bottom layer" not in s for s in dom.images) >= 2  # codes map + fold picture
    assert len(dom.images) == 2 + len(masks)
    # the table carries each patch's designed and predicted phi and shrink from metrics.json
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["patches"]
    assert "shrink predicted" in text
    for patch in metrics["patches"]:
        assert f"{patch['phi_design']:.3f}" in text
        assert f"{patch['phi_predicted']:.3f}" in text
        assert f"{patch['shrink_design']:.4f}" in text
        assert f"{patch['shrink_predicted']:.4f}" in text
    for check in json.loads((out / "check.json").read_text())["checks"]:
        assert check["detail"] in text


def test_report_without_simulation_says_so(
    cli: Callable[..., Any], root: Path, tmp_path: Path
) -> None:
    out = tmp_path / "letters"
    run = cli("build", root / "designs" / "usc_letters.py", "-o", out, "--quiet")
    assert run.returncode == 0, run.stderr
    dom = open_report(out / "report.html", tmp_path, "report_usc_letters_nosim.png")
    text = " ".join(dom.text)
    assert "stage sim skipped" in text
    assert not any("image/gif" in s for s in dom.images)


def test_skip_report_leaves_it_out(cli: Callable[..., Any], root: Path, tmp_path: Path) -> None:
    out = tmp_path / "c"
    run = cli("build", root / "designs" / "coupons.py", "-o", out, "--skip", "sim,report")
    assert run.returncode == 0, run.stderr
    assert (out / "check.json").is_file() and not (out / "report.html").exists()


def test_console_errors_are_detected(tmp_path: Path) -> None:
    """The harness itself: a page that logs an error is caught."""
    page = tmp_path / "bad.html"
    page.write_text('<html><body><script>console.error("boom")</script></body></html>')
    run = run_chromium(page, tmp_path / "profile", "--dump-dom")
    assert any('"boom"' in line for line in console_errors(run.stderr))

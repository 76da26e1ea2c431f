"""The report's Summary: a passing build with warnings names them where the reader looks first."""

from __future__ import annotations

import json
from pathlib import Path

from shrinkfold.report.html import report_html


def _check(name: str, ok: bool, severity: str = "error") -> dict[str, object]:
    return {"name": name, "ok": ok, "severity": severity, "detail": f"{name} detail"}


def _summary(folder: Path, checks: list[dict[str, object]], ok: bool) -> str:
    (folder / "check.json").write_text(json.dumps({"ok": ok, "checks": checks}))
    page = report_html(folder, "t")
    start = page.index('<section id="summary">')
    return page[start : page.index("</section>", start)]


def test_warnings_are_named_in_the_summary(tmp_path: Path) -> None:
    checks = [
        _check("min_feature", True),
        _check("metric_range", False, "warning"),
        _check("curvature_reach", False, "warning"),
    ]
    summary = _summary(tmp_path, checks, ok=True)
    assert '<span class="ok">ok</span>' in summary
    assert "2 warnings" in summary and 'href="#checks"' in summary
    assert "metric_range, curvature_reach" in summary and "min_feature" not in summary


def test_no_warning_no_mention(tmp_path: Path) -> None:
    summary = _summary(tmp_path, [_check("min_feature", True)], ok=True)
    assert "warning" not in summary
    failed = _summary(
        tmp_path, [_check("min_feature", False), _check("reach", False, "warning")], ok=False
    )
    assert '<span class="fail">failed</span>' in failed and "1 warning</span></a>: reach" in failed


def test_repeated_warnings_are_counted_once_each(tmp_path: Path) -> None:
    checks = [_check("saddle", False, "warning") for _ in range(4)]
    checks.append(_check("<odd & name>", False, "warning"))
    summary = _summary(tmp_path, checks, ok=True)
    assert "5 warnings" in summary and "saddle (4), &lt;odd &amp; name&gt;" in summary

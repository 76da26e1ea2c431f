"""``report.html``: one self-contained page that shows a build folder to a person.

The page reads only the files the build already wrote (CONTRACT build folder) and embeds every
picture as a ``data:`` URI, so it can be mailed or archived alone. Sections (each an ``<section>``
with an ``id``): ``summary``, ``codes`` (codes map), ``fold`` (fold.gif, error_map.png,
sections.png, distortion.png), ``patches`` (per-patch phi designed vs predicted), ``masks``
(thumbnails of every layer), ``checks`` (check.json) and ``settings`` (film, calibration, printer
job, versions). A stage that was skipped is said so in its section, never silently left out.

Numpy and Pillow only; no scripts, no external resources (no network when the page opens).
"""

from __future__ import annotations

import base64
import json
from collections import Counter
from collections.abc import Iterable
from html import escape
from io import BytesIO
from pathlib import Path
from typing import Any, Final

from PIL import Image

from shrinkfold.checks import Check, replace_checks
from shrinkfold.errors import atomic_write_text
from shrinkfold.rules import MEASURED_FILM_SHARE

#: Largest edge of a mask thumbnail, px.
THUMB_PX: Final = 220
#: Margin kept around the cured region when a mask is cropped for its thumbnail, px.
THUMB_MARGIN_PX: Final = 12
#: |phi_predicted - phi_design| above which a patch row is marked (caliper resolution, Table 2).
PHI_TOLERANCE: Final = 0.02

MIME: Final = {".png": "image/png", ".gif": "image/gif", ".svg": "image/svg+xml"}

CSS: Final = """
body{font:14px/1.45 "DejaVu Sans",sans-serif;margin:0;color:#1b1b24;background:#f4f4f6}
header{background:#27303f;color:#fff;padding:14px 24px}
header h1{margin:0;font-size:22px}
main{padding:8px 24px 32px;max-width:1200px}
section{background:#fff;border-radius:6px;margin:14px 0;padding:10px 18px;
 box-shadow:0 1px 2px #0002}
h2{font-size:17px;margin:6px 0 10px}
figure{display:inline-block;margin:6px 14px 6px 0;vertical-align:top}
figure img{max-width:560px;border:1px solid #ccd}
figcaption{font-size:12px;color:#556}
table{border-collapse:collapse;font-size:13px}
td,th{border:1px solid #d0d0da;padding:3px 8px;text-align:left}
th{background:#eef}
.ok{color:#137333;font-weight:bold}.fail{color:#b3261e;font-weight:bold}
.warn{color:#a15c00;font-weight:bold}.off{background:#fde8e6}
.thumbs figure img{max-width:none;background:#000}
.note{color:#556;font-style:italic}
#fig-codes img{width:560px}
"""


def data_uri(path: Path) -> str:
    """The file as a ``data:`` URI (its MIME type from the suffix)."""
    mime = MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def mask_thumbnail(path: Path, box: tuple[int, int, int, int] | None) -> str:
    """A mask PNG cropped to ``box`` (px, left, top, right, bottom) and shrunk to at most
    :data:`THUMB_PX`, as a PNG ``data:`` URI."""
    with Image.open(path) as img:
        grey = img.convert("L")
        if box is not None:
            grey = grey.crop(box)
        grey.thumbnail((THUMB_PX, THUMB_PX), Image.Resampling.LANCZOS)
        buf = BytesIO()
        grey.save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _crop_box(paths: Iterable[Path]) -> tuple[int, int, int, int] | None:
    """The union of the cured regions of ``paths`` with a margin (px); None if all are empty."""
    union: tuple[int, int, int, int] | None = None
    size = (0, 0)
    for path in paths:
        with Image.open(path) as img:
            bbox = img.convert("L").getbbox()
            size = img.size
        if bbox is None:
            continue
        union = (
            bbox
            if union is None
            else (
                min(union[0], bbox[0]),
                min(union[1], bbox[1]),
                max(union[2], bbox[2]),
                max(union[3], bbox[3]),
            )
        )
    if union is None:
        return None
    m = THUMB_MARGIN_PX
    return (max(0, union[0] - m), max(0, union[1] - m), min(size[0], union[2] + m),
            min(size[1], union[3] + m))  # fmt: skip


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def _figure(folder: Path, name: str, caption: str) -> str:
    path = folder / name
    if not path.is_file():
        return ""
    return (
        f'<figure id="fig-{escape(path.stem)}"><img src="{data_uri(path)}" '
        f'alt="{escape(caption)}"><figcaption>{escape(caption)} ({escape(name)})</figcaption>'
        f"</figure>"
    )


def _table(head: list[str], rows: list[list[str]], row_classes: list[str] | None = None) -> str:
    cells = "".join(f"<th>{escape(h)}</th>" for h in head)
    thead = f"<thead><tr>{cells}</tr></thead>" if any(head) else ""
    body = []
    for k, row in enumerate(rows):
        cls = row_classes[k] if row_classes and row_classes[k] else ""
        attr = f' class="{cls}"' if cls else ""
        body.append(f"<tr{attr}>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    return f"<table>{thead}<tbody>{''.join(body)}</tbody></table>"


def _section(ident: str, title: str, content: str) -> str:
    return f'<section id="{ident}"><h2>{escape(title)}</h2>{content}</section>\n'


def _status(ok: bool, severity: str = "error") -> str:
    if ok:
        return '<span class="ok">ok</span>'
    if severity != "error":
        return f'<span class="warn">{escape(severity)}</span>'
    return '<span class="fail">failed</span>'


def _checks_summary(check: dict[str, Any]) -> str:
    """The Summary's checks cell: ok or failed, and the warnings by name (they say why a fold
    falls short, so they belong where the reader looks first), linked to the Checks table."""
    warnings = Counter(
        str(c.get("name", ""))
        for c in check.get("checks", [])
        if not c.get("ok") and c.get("severity", "error") != "error"
    )
    cell = _status(bool(check.get("ok")))
    if warnings:
        total = sum(warnings.values())
        count = f"{total} warning{'s' if total > 1 else ''}"
        names = ", ".join(escape(n) + (f" ({k})" if k > 1 else "") for n, k in warnings.items())
        cell += f', <a href="#checks"><span class="warn">{count}</span></a>: {names}'
    return cell


def _patch_rows(codes: dict[str, Any], metrics: dict[str, Any] | None) -> tuple[str, int]:
    """The per-patch table (phi and in-plane shrink designed vs predicted) and the number of
    patches off by more than :data:`PHI_TOLERANCE` in phi."""
    predicted = {(p["row"], p["col"]): p for p in (metrics or {}).get("patches", []) if "row" in p}
    rows, classes, off = [], [], 0
    for p in codes.get("patches", []):
        key = (p["row"], p["col"])
        pattern = p.get("pattern") or {}
        pred = predicted.get(key)
        phi_pred, phi_arc, diff, cls = "—", "—", "—", ""
        shrink_design, shrink_pred = "—", "—"
        caliper, arc = (pred or {}).get("phi_predicted"), (pred or {}).get("phi_arc")
        if caliper is not None:
            phi_pred = f"{caliper:.3f}"
        elif metrics is not None and pred is None and p.get("clipped") and p["type"] != "flat":
            phi_pred = "— (clipped)"
        if arc is not None:
            phi_arc = f"{arc:.3f}"
        # Δφ against the reading the lookup gave the pattern's phi in: the arc the patch bends
        # where metrics has one (a synthesized one-axis family), else the caliper
        compared = arc if pred is not None and "phi_arc" in pred else caliper
        if compared is not None:
            delta = float(compared) - float(p["phi"])
            diff = f"{delta:+.3f}"
            if abs(delta) > PHI_TOLERANCE:
                cls, off = "off", off + 1
        if pred is not None:
            if pred.get("shrink_design") is not None:
                shrink_design = f"{pred['shrink_design']:.4f}"
            if pred.get("shrink_predicted") is not None:
                shrink_pred = f"{pred['shrink_predicted']:.4f}"
        rows.append(
            [
                f"{p['row']}, {p['col']}",
                escape(p["type"]),
                f"{p['axis_deg']:g}",
                escape(p["orientation"]),
                escape(f"{pattern.get('kind', '—')} {pattern.get('side', '')}".strip()),
                f"{p['phi']:.3f}",
                phi_pred,
                phi_arc,
                diff,
                shrink_design,
                shrink_pred,
            ]
        )
        classes.append(cls)
    head = ["patch (row, col)", "type", "axis °", "orientation", "pattern", "φ designed",
            "φ predicted (caliper)", "φ predicted (arc)", "Δφ", "shrink designed",
            "shrink predicted"]  # fmt: skip
    explain = (
        "<p>φ is what a caliper reads on the folded patch (depth over chord). A one-axis "
        "pattern of the synthesized families is chosen by the arc it bends in a part, and a "
        "bend gathered under one bar reads deeper on the caliper than the same turning spread "
        "evenly: for those patches Δφ is taken against the arc. A patch the outline clips to "
        f"less than {100 * MEASURED_FILM_SHARE:.0f} % film is not read: too little of it is "
        "there for a caliper, and its bend is its neighbours' as much as its own.</p>"
    )
    return explain + _table(head, rows, classes), off


def _optimization_section(folder: Path, metrics: dict[str, Any] | None) -> str:
    """Open-loop against optimised figures and both error maps (``--optimize``), or ''."""
    opt = (metrics or {}).get("optimization")
    if not isinstance(opt, dict):
        return ""
    rows = []
    for key, label in (("open_loop", "open loop (lookup)"), ("optimized", "optimised")):
        h = opt.get(key, {}).get("hausdorff_mm") or {}
        rows.append(
            [
                label,
                *(
                    f"{h[k]:.3f}" if isinstance(h.get(k), int | float) else ""
                    for k in ("max", "mean", "rms")
                ),
            ]
        )
    note = (
        f"<p>{escape(str(opt.get('method', '')))}. Stopped: {escape(str(opt.get('stop', '')))} "
        f"after {len(opt.get('history', [])) - 1} steps, {opt.get('seconds', 0):.0f} s; tolerance "
        f"{opt.get('tolerance_mm', 0):.3f} mm (max) "
        f"{'reached' if opt.get('reached_tolerance') else 'not reached'}.</p>"
    )
    figures = "".join(
        _figure(folder, file, caption)
        for file, caption in (
            ("error_map_open_loop.png", "open loop: distance to the target"),
            ("error_map_optimized.png", "optimised: distance to the target"),
        )
    )
    return _table(["", "max (mm)", "mean (mm)", "rms (mm)"], rows) + note + figures


def _masks_section(folder: Path) -> str:
    root = folder / "masks"
    sides = [s for s in ("top", "bottom") if (root / s).is_dir()]
    if not sides:
        return '<p class="note">No masks (the masks stage was skipped, or no side has resin).</p>'
    parts = []
    for side in sides:
        layers = sorted((root / side).glob("*.png"))
        box = _crop_box(layers)
        figures = "".join(
            f'<figure><img src="{mask_thumbnail(p, box)}" alt="{side} layer {p.stem}">'
            f"<figcaption>{side} {escape(p.name)}</figcaption></figure>"
            for p in layers
        )
        parts.append(
            f'<div class="thumbs" id="masks-{side}"><h3>{side} resin: {len(layers)} '
            f"layer(s), cropped to the part</h3>{figures}</div>"
        )
    return "".join(parts)


def _settings_section(
    codes: dict[str, Any], provenance: dict[str, Any] | None, folder: Path
) -> str:
    film = codes.get("film", {})
    rows = [
        ["patch size", f"{codes.get('patch_size_mm', 0):g} mm"],
        ["film thickness", f"{film.get('thickness_mm', 0):g} mm"],
        ["resin thickness", f"{film.get('resin_thickness_mm', 0):g} mm"],
    ]
    calibration = (provenance or {}).get("calibration") or codes.get("calibration") or {}
    if isinstance(calibration, dict):
        sha = str(calibration.get("sha256") or "")[:12]
        rows.append(["calibration", escape(f"{calibration.get('name', '?')} {sha}".strip())])
    for side in ("top", "bottom"):
        job = _read_json(folder / f"{side}.job.json")
        if isinstance(job, dict) and isinstance(job.get("printer"), dict):
            printer = job["printer"]
            layers = len((job.get("gcode") or {}).get("layers", []))
            summary = (
                f"{printer.get('name')}: {layers} layer(s) of {printer.get('layer_height_mm')} mm, "
                f"exposure {printer.get('exposure_s')} s (first {printer.get('first_exposure_s')}"
                f" s), {printer.get('pixel_pitch_um')} µm pixels, {printer.get('material')}"
            )
            rows.append([f"{side} print job", escape(summary)])
    if provenance:
        rows.append(["command", escape(" ".join(map(str, provenance.get("command", []))))])
        rows.append(["created (UTC)", escape(str(provenance.get("created_utc", "")))])
        for pkg, version in (provenance.get("versions") or {}).items():
            rows.append([pkg, escape(str(version))])
    return _table(["setting", "value"], [[escape(k), v] for k, v in rows])


def report_html(folder: Path, name: str) -> str:
    """The page for build folder ``folder`` of design ``name`` (reads the files written so far)."""
    folder = Path(folder)
    codes = _read_json(folder / "codes.json") or {}
    check = _read_json(folder / "check.json") or {"ok": True, "checks": []}
    metrics = _read_json(folder / "metrics.json")
    provenance = _read_json(folder / "provenance.json")

    hausdorff = (metrics or {}).get("hausdorff_mm")
    patches_html, off = _patch_rows(codes, metrics)
    summary_rows = [
        ["checks", _checks_summary(check)],
        ["patches", str(len(codes.get("patches", [])))],
        [
            "simulation",
            "skipped"
            if metrics is None
            else ("converged" if metrics.get("converged") else "did not converge")
            + f" ({metrics.get('iterations', '?')} iterations)",
        ],
    ]
    if hausdorff:
        summary_rows.append(
            [
                "Hausdorff to target",
                f"max {hausdorff['max']:.3f} mm, mean {hausdorff['mean']:.3f} mm, "
                f"rms {hausdorff['rms']:.3f} mm",
            ]
        )
    if metrics is not None:
        summary_rows.append(["patches off by > " + f"{PHI_TOLERANCE:g} in φ", str(off)])

    codes_fig = _figure(folder, "codes.svg", "folding codes (Table 1 symbols)") or _figure(
        folder, "codes.png", "folding codes (Table 1 symbols)"
    )
    fold_figs = "".join(
        _figure(folder, file, caption)
        for file, caption in (
            ("fold.gif", "predicted fold over the heating ramp"),
            ("error_map.png", "folded shape coloured by distance to the target"),
            ("sections.png", "fold against target: two sections through the target's centre"),
            ("distortion.png", "flattening distortion"),
        )
    )
    if metrics is None:
        fold_figs += (
            '<p class="note">The fold was not simulated (stage sim skipped): no fold picture '
            "and no predicted φ.</p>"
        )
    optimization_html = _optimization_section(folder, metrics)
    checks_rows = [
        [
            escape(c.get("name", "")),
            _status(bool(c.get("ok")), str(c.get("severity", "error"))),
            escape(f"{c['patch'][0]}, {c['patch'][1]}") if c.get("patch") else "",
            escape(c.get("detail", "")),
        ]
        for c in check.get("checks", [])
    ]
    sections = [
        _section("summary", "Summary", _table(["", ""], summary_rows)),
        _section("codes", "Codes map", codes_fig or '<p class="note">No codes map.</p>'),
        _section("fold", "Fold", fold_figs),
        _section("patches", "Per-patch φ and in-plane shrink: designed vs predicted", patches_html),
        *(
            [_section("optimization", "Closed-loop optimisation", optimization_html)]
            if optimization_html
            else []
        ),
        _section("masks", "Masks", _masks_section(folder)),
        _section("checks", "Checks", _table(["check", "status", "patch", "detail"], checks_rows)),
        _section("settings", "Settings and versions", _settings_section(codes, provenance, folder)),
    ]
    title = f"shrinkfold report: {name}"
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title>'
        f"<style>{CSS}</style></head>\n<body><header><h1>{escape(title)}</h1></header>\n"
        f"<main>\n{''.join(sections)}</main></body></html>\n"
    )


def write_report(folder: Path, name: str) -> Path:
    """Write ``report.html`` into ``folder`` (last stage of a build); return its path."""
    path = Path(folder) / "report.html"
    atomic_write_text(path, report_html(folder, name))
    return path


def refresh_record(folder: Path, checks: list[Check]) -> None:
    """After a stage run again on build folder ``folder`` (``masks OUT``, ``simulate OUT``):
    its ``checks`` into check.json in place of the old ones of the same names, and report.html
    drawn again from the folder's files (where the build wrote one)."""
    replace_checks(Path(folder) / "check.json", checks)
    if (Path(folder) / "report.html").exists():
        write_report(folder, design_name(Path(folder)))


def design_name(folder: Path) -> str:
    """The name the build of ``folder`` gave its design (its source's stem, provenance.json),
    else the folder's name."""
    prov = _read_json(folder / "provenance.json") or {}
    source = prov.get("source")
    return Path(source).stem if isinstance(source, str) and source else folder.name

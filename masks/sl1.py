"""Print jobs in PrusaSlicer's SL1 layout: write, read back, validate, describe.

An SL1 job is a zip: ``config.ini`` and ``prusaslicer.ini`` (``key = value`` lines, FACTS),
the slices ``<jobDir>00000.png ...`` (8-bit greyscale, 255 = cure, the full display), a thumbnail,
and ``shrinkfold.json``: our settings (the same document as ``<side>.job.json`` beside the job:
motion cycle, per-layer exposure and area, frame, registration holes). A foreign SL1 without it
can be inspected; printing needs the settings.

The images carry the mirroring of the bottom side already, so the ini files say
``display_mirror_x = 0``, ``display_mirror_y = 0`` (CONTRACT).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
import time
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from shrinkfold.masks.profile import PrinterProfile

from shrinkfold.errors import ShrinkfoldError, atomic_write_bytes

SETTINGS_NAME: Final = "shrinkfold.json"
THUMBNAIL_NAME: Final = "thumbnail/thumbnail400x400.png"
JOB_VERSION: Final = 1
#: Fixed zip member time, so that equal jobs are equal files.
ZIP_TIME: Final = (2000, 1, 1, 0, 0, 0)
CONFIG_KEYS: Final = (
    "jobDir",
    "expTime",
    "expTimeFirst",
    "layerHeight",
    "numFade",
    "numFast",
    "numSlow",
    "printerModel",
    "materialName",
)
PRUSA_KEYS: Final = (
    "printer_technology",
    "display_width",
    "display_height",
    "display_pixels_x",
    "display_pixels_y",
    "display_orientation",
    "display_mirror_x",
    "display_mirror_y",
    "layer_height",
    "exposure_time",
    "initial_exposure_time",
)


def encode_png(mask: NDArray[np.uint8]) -> bytes:
    """A (rows, columns) uint8 mask -> 8-bit greyscale PNG bytes (deterministic)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(mask), mode="L").save(buf, "PNG", compress_level=6)
    return buf.getvalue()


def decode_png(data: bytes, name: str) -> NDArray[np.uint8]:
    """PNG bytes -> (rows, columns) uint8; anything but 8-bit greyscale is refused."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as img:
            if img.mode != "L":
                raise ShrinkfoldError(f"{name}: mode {img.mode}, expected 8-bit greyscale (L)")
            return np.asarray(img, dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ShrinkfoldError(f"{name}: not a readable PNG ({exc})") from None


def thumbnail_png(mask: NDArray[np.uint8]) -> bytes:
    """A 400 x 400 RGB preview of a mask: the field letterboxed, resin in yellow."""
    from PIL import Image

    img = Image.fromarray(np.ascontiguousarray(mask), mode="L")
    scale = 400 / max(img.width, img.height)
    small = img.resize(
        (max(1, round(img.width * scale)), max(1, round(img.height * scale))),
        Image.Resampling.BILINEAR,
    )
    rgb = Image.new("RGB", (400, 400), (40, 40, 48))
    yellow = Image.new("RGB", small.size, (242, 199, 38))
    field = Image.new("RGB", small.size, (0, 0, 0))
    field.paste(yellow, mask=small)
    rgb.paste(field, ((400 - small.width) // 2, (400 - small.height) // 2))
    buf = io.BytesIO()
    rgb.save(buf, "PNG")
    return buf.getvalue()


def motion_seconds(profile: PrinterProfile) -> float:
    """A rough duration of one layer's motion cycle, s: dwells (G4) plus the lift distance at
    each Z move's feed (estimate for print-time figures only)."""
    total = 0.0
    for line in profile.motion_cycle(0):
        words = dict((w[0].upper(), w[1:]) for w in line.split()[1:] if len(w) > 1)
        cmd = line.split()[0].upper()
        try:
            if cmd == "G4":
                total += float(words.get("P", 0)) / 1000 + float(words.get("S", 0))
            elif cmd in ("G0", "G1") and "F" in words:
                total += profile.lift_mm / float(words["F"]) * 60
        except ValueError:
            continue
    return total


def _ini(values: dict[str, Any]) -> bytes:
    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "1" if v else "0"
        if isinstance(v, float):
            return f"{v:.6g}"
        return str(v)

    return "".join(f"{k} = {fmt(v)}\n" for k, v in values.items()).encode("utf-8")


def parse_ini(data: bytes, name: str) -> dict[str, str]:
    """``key = value`` lines (no sections; ``#`` comments) -> a dict.

    Raises:
        ShrinkfoldError: a line that is neither.
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ShrinkfoldError(f"{name}: not UTF-8 text") from None
    out = {}
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith(("#", ";")):
            continue
        key, sep, value = s.partition("=")
        if not sep or not key.strip():
            raise ShrinkfoldError(f"{name} line {i}: expected 'key = value', got {s[:40]!r}")
        out[key.strip()] = value.strip()
    return out


def _version() -> str:
    try:
        return metadata.version("shrinkfold")
    except metadata.PackageNotFoundError:
        return "unknown"


def write_sl1(
    path: Path,
    side: str,
    profile: PrinterProfile,
    pngs: list[bytes],
    first_mask: NDArray[np.uint8],
    settings: dict[str, Any],
) -> None:
    """Write one side's job ``path`` (atomically).

    Args:
        path: the ``.sl1`` file.
        side: ``top`` or ``bottom``; it is also the ``jobDir`` (slice name prefix).
        profile: the printer.
        pngs: the encoded slices, layer 0 (touching the film) first.
        first_mask: the decoded layer 0 (for the thumbnail), (rows, columns) uint8.
        settings: our settings document (``shrinkfold.json``).
    """
    n = len(pngs)
    exposures = [profile.exposure_for(i) for i in range(n)]
    print_s = sum(exposures) + n * motion_seconds(profile)
    config = {
        "action": "print",
        "jobDir": side,
        "expTime": profile.exposure_s,
        "expTimeFirst": profile.first_exposure_s,
        "fileCreationTimestamp": time.strftime("%Y-%m-%d at %H:%M:%S UTC", time.gmtime()),
        "hollow": 0,
        "layerHeight": profile.layer_height_mm,
        "materialName": profile.material or "unknown",
        "numFade": profile.fade_layers,
        "numFast": n,
        "numSlow": 0,
        "printProfile": f"{profile.layer_height_mm:g}mm",
        "printTime": round(print_s),
        "printerModel": profile.name,
        "printerProfile": profile.name,
        "printerVariant": "default",
        "prusaSlicerVersion": f"shrinkfold {_version()}",
        "usedMaterial": round(float(settings.get("resin_volume_ml", 0.0)), 4),
    }
    w, h = profile.field_mm
    prusa = {
        "printer_technology": "SLA",
        "printer_model": profile.name,
        "printer_settings_id": profile.name,
        "sla_material_settings_id": profile.material or "unknown",
        "display_width": w,
        "display_height": h,
        "display_pixels_x": profile.display_pixels_x,
        "display_pixels_y": profile.display_pixels_y,
        "display_orientation": "landscape",
        "display_mirror_x": 0,
        "display_mirror_y": 0,
        "layer_height": profile.layer_height_mm,
        "exposure_time": profile.exposure_s,
        "initial_exposure_time": profile.first_exposure_s,
        "faded_layers": profile.fade_layers,
        "material_colour": "#F2C726",
    }
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:

        def put(name: str, data: bytes, method: int = zipfile.ZIP_DEFLATED) -> None:
            info = zipfile.ZipInfo(name, ZIP_TIME)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)

        put("config.ini", _ini(config))
        put("prusaslicer.ini", _ini(prusa))
        put(SETTINGS_NAME, (json.dumps(settings, indent=1) + "\n").encode("utf-8"))
        put(THUMBNAIL_NAME, thumbnail_png(first_mask), zipfile.ZIP_STORED)
        for i, png in enumerate(pngs):
            put(f"{side}{i:05d}.png", png, zipfile.ZIP_STORED)
    atomic_write_bytes(path, buf.getvalue())


@dataclass(frozen=True)
class Sl1Job:
    """A read and validated SL1 job.

    Attributes:
        path: the file.
        config, prusa: the two ini files as dicts.
        slices: PNG bytes per layer, layer 0 first.
        settings: our ``shrinkfold.json`` or None for a foreign job.
        sha256: of the whole file (the job log pins it).
    """

    path: Path
    config: dict[str, str]
    prusa: dict[str, str]
    slices: tuple[bytes, ...]
    settings: dict[str, Any] | None
    sha256: str

    @property
    def layers(self) -> int:
        return len(self.slices)

    @property
    def pixels(self) -> tuple[int, int]:
        """(columns, rows) of the display."""
        return (int(self.prusa["display_pixels_x"]), int(self.prusa["display_pixels_y"]))

    @property
    def pitch_mm(self) -> float:
        return float(self.prusa["display_width"]) / self.pixels[0]

    def exposure(self, layer: int) -> float:
        """Exposure of ``layer``, s (ours if present, else the ini's first/fade/normal)."""
        if self.settings is not None:
            return float(self.settings["layers"][layer]["exposure_s"])
        first, normal = float(self.config["expTimeFirst"]), float(self.config["expTime"])
        fade = int(float(self.config.get("numFade", "0")))
        if layer == 0:
            return first
        if layer <= fade:
            return first + (normal - first) * layer / (fade + 1)
        return normal

    def mask(self, layer: int) -> NDArray[np.uint8]:
        return decode_png(self.slices[layer], f"{self.path}: slice {layer:05d}")


def _number(d: dict[str, str], key: str, where: str) -> float:
    try:
        value = float(d[key])
    except ValueError:
        raise ShrinkfoldError(f"{where}: '{key}' is not a number ({d[key]!r})") from None
    if not math.isfinite(value):
        raise ShrinkfoldError(f"{where}: '{key}' is not finite")
    return value


def read_sl1(path: Path, check_images: bool = True) -> Sl1Job:
    """Open and validate an SL1 job.

    Checks: a complete zip with intact members, both ini files with every key of
    :data:`CONFIG_KEYS` / :data:`PRUSA_KEYS`, ``printer_technology = SLA``, slices numbered
    without gaps matching ``numFast + numSlow``, each an 8-bit greyscale PNG of the display size
    (with ``check_images``), and our settings (if present) agreeing with the slices.

    Raises:
        ShrinkfoldError: naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise ShrinkfoldError(f"{path}: no such job file")
    data = path.read_bytes()
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise ShrinkfoldError(
            f"{path}: not an SL1 job (not a zip file, or truncated: {len(data)} bytes)"
        ) from None
    with zf:
        names = set(zf.namelist())
        for required in ("config.ini", "prusaslicer.ini"):
            if required not in names:
                raise ShrinkfoldError(f"{path}: not an SL1 job (no {required} in the zip)")
        try:
            bad = zf.testzip()
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise ShrinkfoldError(f"{path}: damaged zip ({exc})") from None
        if bad is not None:
            raise ShrinkfoldError(f"{path}: damaged zip member {bad} (CRC mismatch)")
        config = parse_ini(zf.read("config.ini"), f"{path}: config.ini")
        prusa = parse_ini(zf.read("prusaslicer.ini"), f"{path}: prusaslicer.ini")
        for ini_name, d, keys in (
            ("config.ini", config, CONFIG_KEYS),
            ("prusaslicer.ini", prusa, PRUSA_KEYS),
        ):
            missing = [k for k in keys if k not in d]
            if missing:
                raise ShrinkfoldError(f"{path}: {ini_name} lacks {', '.join(missing)}")
        where = f"{path}: prusaslicer.ini"
        if prusa["printer_technology"] != "SLA":
            raise ShrinkfoldError(f"{where}: printer_technology {prusa['printer_technology']!r}")
        for key in ("display_pixels_x", "display_pixels_y", "display_width", "display_height"):
            if _number(prusa, key, where) <= 0:
                raise ShrinkfoldError(f"{where}: '{key}' must be > 0")
        for key in ("expTime", "expTimeFirst", "layerHeight", "numFast", "numSlow", "numFade"):
            _number(config, key, f"{path}: config.ini")
        job_dir = config["jobDir"]
        pattern = re.compile(re.escape(job_dir) + r"(\d{5})\.png")
        numbers = sorted(int(m.group(1)) for n in names if (m := pattern.fullmatch(n)))
        expected = int(float(config["numFast"])) + int(float(config["numSlow"]))
        if numbers != list(range(expected)):
            raise ShrinkfoldError(
                f"{path}: config.ini promises {expected} slices {job_dir}00000.png..., the zip "
                f"holds {len(numbers)}"
                + (f" (first gap at {_first_gap(numbers):05d})" if numbers else "")
            )
        slices = tuple(zf.read(f"{job_dir}{i:05d}.png") for i in range(expected))
        settings = None
        if SETTINGS_NAME in names:
            try:
                settings = json.loads(zf.read(SETTINGS_NAME))
                if settings.get("version") != JOB_VERSION or len(settings["layers"]) != expected:
                    raise ValueError("version or layer count does not match")
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                raise ShrinkfoldError(f"{path}: {SETTINGS_NAME} malformed: {exc}") from None
    job = Sl1Job(path, config, prusa, slices, settings, hashlib.sha256(data).hexdigest())
    if check_images:
        cols, rows = job.pixels
        for i in range(expected):
            mask = job.mask(i)
            if mask.shape != (rows, cols):
                raise ShrinkfoldError(
                    f"{path}: slice {i:05d} is {mask.shape[1]} x {mask.shape[0]} px, the display "
                    f"{cols} x {rows}"
                )
    return job


def _first_gap(numbers: list[int]) -> int:
    for i, n in enumerate(numbers):
        if n != i:
            return i
    return len(numbers)


def describe(job: Sl1Job) -> dict[str, Any]:
    """What ``job inspect`` shows: layers, area and exposure per layer, field use, registration.

    Areas are measured on the images (sum(grey) / 255 x pitch^2); field use is the bounding box of
    lit pixels over all layers against the display.
    """
    cols, rows = job.pixels
    pitch = job.pitch_mm
    lit_rows = np.zeros(rows, dtype=bool)
    lit_cols = np.zeros(cols, dtype=bool)
    layers = []
    for i in range(job.layers):
        mask = job.mask(i)
        lit = mask > 0
        lit_rows |= lit.any(axis=1)
        lit_cols |= lit.any(axis=0)
        entry = {
            "layer": i,
            "file": f"{job.config['jobDir']}{i:05d}.png",
            "area_mm2": round(float(mask.sum(dtype=np.int64)) / 255 * pitch * pitch, 4),
            "exposure_s": round(job.exposure(i), 4),
        }
        if job.settings is not None:
            entry["polygon_area_mm2"] = job.settings["layers"][i]["area_mm2"]
        layers.append(entry)
    field = {"width_mm": cols * pitch, "height_mm": rows * pitch, "pixels": [cols, rows]}
    if lit_rows.any():
        r = np.flatnonzero(lit_rows)
        c = np.flatnonzero(lit_cols)
        w_mm, h_mm = (c[-1] - c[0] + 1) * pitch, (r[-1] - r[0] + 1) * pitch
        field["lit_mm"] = [round(float(w_mm), 3), round(float(h_mm), 3)]
        field["lit_fraction"] = [
            round(float(w_mm / (cols * pitch)), 4),
            round(float(h_mm / (rows * pitch)), 4),
        ]
        field["lit_box_px"] = [int(c[0]), int(r[0]), int(c[-1]) + 1, int(r[-1]) + 1]
    out: dict[str, Any] = {
        "job": str(job.path),
        "side": job.config["jobDir"],
        "printer": job.config["printerModel"],
        "layers": job.layers,
        "layer_height_mm": float(job.config["layerHeight"]),
        "exposure_total_s": round(sum(job.exposure(i) for i in range(job.layers)), 3),
        "mirror": {"x": job.prusa["display_mirror_x"], "y": job.prusa["display_mirror_y"]},
        "field": field,
        "per_layer": layers,
        "shrinkfold_settings": job.settings is not None,
    }
    if job.settings is not None:
        out["part_mm"] = job.settings["frame"]["part_mm"]
        out["registration"] = job.settings["registration"]
        out["film_turned_over"] = job.settings["frame"]["mirror_x"]
    return out


def describe_text(info: dict[str, Any]) -> str:
    """The human-readable ``job inspect`` report of :func:`describe`."""
    f = info["field"]
    lines = [
        f"{info['job']}: side {info['side']}, printer {info['printer']}, {info['layers']} layers "
        f"of {info['layer_height_mm']:g} mm, exposure {info['exposure_total_s']:g} s in total",
        f"display {f['pixels'][0]} x {f['pixels'][1]} px, field {f['width_mm']:g} x "
        f"{f['height_mm']:g} mm, mirror x {info['mirror']['x']} y {info['mirror']['y']}",
    ]
    if "lit_mm" in f:
        lines.append(
            f"field use: lit {f['lit_mm'][0]:g} x {f['lit_mm'][1]:g} mm "
            f"({100 * f['lit_fraction'][0]:.1f} % x {100 * f['lit_fraction'][1]:.1f} % of the "
            f"field), pixels {f['lit_box_px']}"
        )
    else:
        lines.append("field use: nothing is lit")
    if "part_mm" in info:
        turned = (
            " (film turned over about y: images mirrored in x)" if info["film_turned_over"] else ""
        )
        lines.append(
            f"part {info['part_mm'][0]:g} x {info['part_mm'][1]:g} mm centred in the field{turned}"
        )
    lines.append("layer  file              area_mm2  exposure_s")
    for e in info["per_layer"]:
        lines.append(
            f"{e['layer']:5d}  {e['file']:<16s}  {e['area_mm2']:8.3f}  {e['exposure_s']:10.3f}"
        )
    for i, hole in enumerate(info.get("registration", [])):
        lines.append(
            f"registration hole {i}: d {hole['diameter_mm']:g} mm at field "
            f"({hole['field_mm'][0]:+.3f}, {hole['field_mm'][1]:+.3f}) mm from the centre, pixel "
            f"(col {hole['pixel'][0]:.1f}, row {hole['pixel'][1]:.1f}); layout ({hole['x']:g}, "
            f"{hole['y']:g}) mm"
        )
    if not info["shrinkfold_settings"]:
        lines.append("no shrinkfold.json: a foreign job (it can be inspected, not printed)")
    return "\n".join(lines)

"""Printer profiles: the projector field, layer and exposure settings, the per-layer motion.

Profiles are TOML data: shipped ones in ``templates/printers/<name>.toml``, or any file.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from shrinkfold.errors import ShrinkfoldError
from shrinkfold.paths import templates_dir

DEFAULT_PRINTER: Final = "mipsl_1080p"
ORIENTATIONS: Final = ("landscape", "portrait")


@dataclass(frozen=True)
class PrinterProfile:
    """A mask-projection printer.

    Attributes:
        name: profile name.
        display_pixels_x, display_pixels_y: projector resolution (px).
        pixel_pitch_um: size of one pixel on the film (um).
        orientation: ``landscape`` or ``portrait``.
        layer_height_mm: cured layer thickness (mm).
        exposure_s, first_exposure_s: exposure per layer and for the layer touching the film (s).
        fade_layers: layers over which exposure fades from first to normal.
        baud: serial rate of the motion board.
        layer_gcode: G-code lines per layer, ``{z_mm}`` / ``{lift_mm}`` substituted.
        start_gcode, end_gcode: lines sent once before / after the job.
        lift_mm: how far the cover lifts between layers (mm).
    """

    name: str
    description: str
    display_pixels_x: int
    display_pixels_y: int
    pixel_pitch_um: float
    orientation: str
    layer_height_mm: float
    exposure_s: float
    first_exposure_s: float
    fade_layers: int
    baud: int
    material: str
    layer_gcode: tuple[str, ...]
    start_gcode: tuple[str, ...]
    end_gcode: tuple[str, ...]
    lift_mm: float
    source: str

    @property
    def pitch_mm(self) -> float:
        return self.pixel_pitch_um / 1000.0

    @property
    def field_mm(self) -> tuple[float, float]:
        """The projected field (width x, height y) in mm."""
        return (self.display_pixels_x * self.pitch_mm, self.display_pixels_y * self.pitch_mm)


def _get(doc: Mapping[str, Any], key: str, kind: type | tuple[type, ...], source: str) -> Any:
    if key not in doc:
        raise ShrinkfoldError(f"{source}: printer profile lacks '{key}'")
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, kind):
        raise ShrinkfoldError(f"{source}: '{key}' has the wrong type ({type(value).__name__})")
    return value


def parse_profile(text: str, source: str) -> PrinterProfile:
    """Validate a profile's TOML text.

    Raises:
        ShrinkfoldError: naming the file and the key.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ShrinkfoldError(f"{source}: malformed TOML: {exc}") from None
    num = (int, float)

    def positive(key: str, kind: type | tuple[type, ...] = num) -> Any:
        value = _get(doc, key, kind, source)
        if not math.isfinite(value) or value <= 0:
            raise ShrinkfoldError(f"{source}: '{key}' must be > 0, got {value}")
        return value

    def lines(key: str) -> tuple[str, ...]:
        value = doc.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ShrinkfoldError(f"{source}: '{key}' must be a list of G-code strings")
        return tuple(value)

    orientation = _get(doc, "orientation", str, source)
    if orientation not in ORIENTATIONS:
        raise ShrinkfoldError(
            f"{source}: orientation {orientation!r}; allowed: {', '.join(ORIENTATIONS)}"
        )
    fade = _get(doc, "fade_layers", int, source) if "fade_layers" in doc else 0
    if fade < 0:
        raise ShrinkfoldError(f"{source}: 'fade_layers' must be >= 0")
    layer_gcode = lines("layer_gcode")
    for line in layer_gcode:
        try:
            line.format(z_mm=0.0, lift_mm=0.0)
        except (KeyError, IndexError, ValueError) as exc:
            raise ShrinkfoldError(
                f"{source}: layer_gcode line {line!r}: unknown placeholder {exc} "
                f"(allowed: {{z_mm}}, {{lift_mm}})"
            ) from None
    return PrinterProfile(
        name=str(doc.get("name", Path(source).stem)),
        description=str(doc.get("description", "")),
        display_pixels_x=positive("display_pixels_x", int),
        display_pixels_y=positive("display_pixels_y", int),
        pixel_pitch_um=float(positive("pixel_pitch_um")),
        orientation=orientation,
        layer_height_mm=float(positive("layer_height_mm")),
        exposure_s=float(positive("exposure_s")),
        first_exposure_s=float(positive("first_exposure_s")),
        fade_layers=fade,
        baud=positive("baud", int),
        material=str(doc.get("material", "")),
        layer_gcode=layer_gcode,
        start_gcode=lines("start_gcode"),
        end_gcode=lines("end_gcode"),
        lift_mm=float(doc.get("lift_mm", 0.0)),
        source=source,
    )


def shipped_profiles() -> list[str]:
    return sorted(p.stem for p in (templates_dir() / "printers").glob("*.toml"))


def load_profile(spec: str | Path | None = None) -> PrinterProfile:
    """A shipped profile by name or a TOML file.

    Raises:
        ShrinkfoldError: unknown name or invalid file.
    """
    spec = spec or DEFAULT_PRINTER
    path = Path(spec)
    shipped = templates_dir() / "printers" / f"{spec}.toml"
    if not path.suffix and shipped.is_file():
        path = shipped
    if not path.is_file():
        raise ShrinkfoldError(
            f"printer {str(spec)!r}: no such file or shipped profile "
            f"(shipped: {', '.join(shipped_profiles())})"
        )
    return parse_profile(path.read_text(encoding="utf-8"), str(path))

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

from shrinkfold.errors import ShrinkfoldError, warn_unknown
from shrinkfold.paths import templates_dir

DEFAULT_PRINTER: Final = "mipsl_1080p"
ORIENTATIONS: Final = ("landscape", "portrait")


#: Most pixels a profile's display may have per side: past a 16K panel (15360 x 8640), and a
#: mask of the largest allowed display still fits in memory.
MAX_DISPLAY_PIXELS = 16384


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
        layer_gcode: the motion cycle before each layer's exposure (lift, peel, lower), G-code
            lines with the placeholders of :data:`PLACEHOLDERS` substituted; one line must use
            ``{z_mm}`` (the cover must come back down to the layer).
        start_gcode, end_gcode: lines sent once before / after the job.
        lift_mm: how far the cover lifts above the layer between layers (mm).
        peel_s: dwell at the lifted height while the cover peels off the cured layer (s).
        settle_s: dwell after lowering, before the exposure, while the resin settles (s).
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
    peel_s: float = 0.0
    settle_s: float = 0.0

    @property
    def pitch_mm(self) -> float:
        return self.pixel_pitch_um / 1000.0

    @property
    def field_mm(self) -> tuple[float, float]:
        """The projected field (width x, height y) in mm."""
        return (self.display_pixels_x * self.pitch_mm, self.display_pixels_y * self.pitch_mm)

    def exposure_for(self, layer: int) -> float:
        """Exposure of a layer (s): first layer ``first_exposure_s``, then a linear fade over
        ``fade_layers`` layers down (or up) to ``exposure_s`` (PrusaSlicer's ``numFade``)."""
        if layer <= 0:
            return self.first_exposure_s
        if layer <= self.fade_layers:
            frac = layer / (self.fade_layers + 1)
            return self.first_exposure_s + (self.exposure_s - self.first_exposure_s) * frac
        return self.exposure_s

    def layer_count(self, thickness_mm: float, what: str = "the resin") -> int:
        """How many layers make ``thickness_mm``; no rounding: the layer height must divide it.

        Raises:
            ShrinkfoldError: the layer height does not divide the thickness (within 1e-6 of a
                layer), naming the nearest heights that do.
        """
        h = self.layer_height_mm
        n = thickness_mm / h
        count = round(n)
        if count < 1 or abs(n - count) > 1e-6:
            lo, hi = max(math.floor(n), 1), max(math.ceil(n), 1)
            options = sorted({thickness_mm / lo, thickness_mm / hi})
            raise ShrinkfoldError(
                f"{self.source}: layer_height_mm {h:g} does not divide {what} thickness "
                f"{thickness_mm:g} mm ({n:.3f} layers; shrinkfold does not round the resin "
                f"thickness): use a layer height of "
                + " or ".join(f"{x:.4g}" for x in options)
                + " mm"
            )
        return count

    def motion_cycle(self, layer: int) -> list[str]:
        """The G-code of one layer's motion cycle (lift, peel, lower, settle), placeholders
        substituted; the layer's top is ``(layer + 1) * layer_height_mm`` above the film."""
        z = (layer + 1) * self.layer_height_mm
        return [line.format(**placeholder_values(self, z)) for line in self.layer_gcode]


#: Placeholders a ``layer_gcode`` line may use.
PLACEHOLDERS: Final = ("z_mm", "lift_mm", "lift_z_mm", "peel_ms", "settle_ms")


def placeholder_values(profile: PrinterProfile, z_mm: float) -> dict[str, str]:
    """The placeholder values for a layer whose top is ``z_mm`` above the film (G-code text)."""
    return {
        "z_mm": f"{z_mm:.4f}",
        "lift_mm": f"{profile.lift_mm:.4f}",
        "lift_z_mm": f"{z_mm + profile.lift_mm:.4f}",
        "peel_ms": f"{round(profile.peel_s * 1000)}",
        "settle_ms": f"{round(profile.settle_s * 1000)}",
    }


#: The keys a profile may have (CONTRACT: printer profiles).
PROFILE_KEYS: Final = (
    "name",
    "description",
    "material",
    "display_pixels_x",
    "display_pixels_y",
    "pixel_pitch_um",
    "orientation",
    "layer_height_mm",
    "exposure_s",
    "first_exposure_s",
    "fade_layers",
    "baud",
    "lift_mm",
    "peel_s",
    "settle_s",
    "start_gcode",
    "layer_gcode",
    "end_gcode",
)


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

    def non_negative(key: str) -> float:
        value = _get(doc, key, num, source) if key in doc else 0.0
        if not math.isfinite(value) or value < 0:
            raise ShrinkfoldError(f"{source}: '{key}' must be >= 0, got {value}")
        return float(value)

    layer_gcode = lines("layer_gcode")
    dummy = dict.fromkeys(PLACEHOLDERS, "0")
    for line in layer_gcode:
        try:
            line.format(**dummy)
        except (KeyError, IndexError, ValueError) as exc:
            allowed = ", ".join("{" + p + "}" for p in PLACEHOLDERS)
            raise ShrinkfoldError(
                f"{source}: layer_gcode line {line!r}: unknown placeholder {exc} "
                f"(allowed: {allowed})"
            ) from None
    if layer_gcode and not any("{z_mm}" in line for line in layer_gcode):
        raise ShrinkfoldError(
            f"{source}: layer_gcode never moves to {{z_mm}}: the motion cycle (lift, peel, "
            f"lower) must bring the cover back down to the layer"
        )
    for key in ("layer_gcode", "start_gcode", "end_gcode"):
        for line in doc.get(key, []):
            if any(c in line for c in "\n\r*;") or not line.strip():
                raise ShrinkfoldError(
                    f"{source}: {key} line {line!r}: one G-code command per line, without "
                    f"'*', ';' or line breaks"
                )
    for key in ("display_pixels_x", "display_pixels_y"):
        pixels = positive(key, int)
        if pixels > MAX_DISPLAY_PIXELS:
            raise ShrinkfoldError(
                f"{source}: '{key}' is {pixels}, more than any projector has (at most "
                f"{MAX_DISPLAY_PIXELS}; a 16K panel has 15360)"
            )
    unknown = [key for key in doc if key not in PROFILE_KEYS]
    warn_unknown(source, unknown, "keys", f"misspelt? known: {', '.join(PROFILE_KEYS)}")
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
        lift_mm=non_negative("lift_mm"),
        source=source,
        peel_s=non_negative("peel_s"),
        settle_s=non_negative("settle_s"),
    )


def recorded_source(source: str) -> str:
    """A profile's source as a job records it: a file's absolute path (so a later ``masks OUT``
    run from another folder finds it again), anything else as it is."""
    path = Path(source)
    return str(path.resolve()) if path.is_file() else source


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


def larger_field_hint(size_mm: tuple[float, float], current: str) -> str:
    """ " (try --printer NAME)" for the shipped profile with the smallest field that holds a part
    of ``size_mm`` (w, h), other than ``current``; "" where none does."""
    fits = []
    for name in shipped_profiles():
        if name == current:
            continue
        fw, fh = load_profile(name).field_mm
        if size_mm[0] <= fw + 1e-9 and size_mm[1] <= fh + 1e-9:
            fits.append((fw * fh, name))
    return f" (try --printer {min(fits)[1]})" if fits else ""

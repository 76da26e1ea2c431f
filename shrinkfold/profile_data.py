"""Fig. 6 as data: the film's shrink vs temperature, from a calibration's ``[shrink_profile]``.

The table gives, at rising temperatures (degrees C), the fraction of the final shrink (the shrink
at the folding temperature, the calibration's ``temperature_c``) the film has reached::

    [shrink_profile]
    temperature_c = [23.0, 98.0, 100.0, 104.0, 108.0]
    fraction = [0.0, 0.0, 0.054, 0.423, 1.0]
    side_fraction = [0.0, 0.0, 0.054, 0.423, 1.0]   # optional; default: = fraction

``fraction`` scales the film's (and the resin's) shrink, ``side_fraction`` the film's side A/B
difference (Fig. 6 shows the two sides shrinking at different rates). The first row is room
temperature (fraction 0), the last the folding temperature (fraction 1); ``fraction`` never
falls. A calibration without the table heats linearly from room temperature to the folding
temperature (the simulator's behaviour before the profile existed).

The table is top-level (not ``[sim.profile]``) because every entry of ``[sim]`` must be a number.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from shrinkfold.calibration import Calibration
from shrinkfold.errors import ShrinkfoldError

TABLE = "shrink_profile"
#: Room temperature of a calibration without a profile, degrees C.
ROOM_TEMPERATURE_C = 23.0
#: The paper's oven temperature, for a calibration that names none, degrees C.
FOLDING_TEMPERATURE_C = 108.0


@dataclass(frozen=True)
class ShrinkProfile:
    """Fraction of the final shrink vs temperature (piecewise linear between the rows).

    Attributes:
        temperatures_c: strictly rising temperatures, degrees C; the first is room temperature,
            the last the folding temperature.
        fractions: fraction (0..1, never falling) of the final in-plane shrink at each temperature.
        side_fractions: fraction of the final side A/B difference at each temperature.
        source: where the rows come from (for messages and metrics.json).
    """

    temperatures_c: tuple[float, ...]
    fractions: tuple[float, ...]
    side_fractions: tuple[float, ...]
    source: str

    @property
    def room_c(self) -> float:
        """Room temperature (fraction 0), degrees C."""
        return self.temperatures_c[0]

    @property
    def folding_c(self) -> float:
        """Folding temperature (fraction 1), degrees C."""
        return self.temperatures_c[-1]

    @property
    def onset_c(self) -> float:
        """The highest temperature at which the film has not started to shrink, degrees C."""
        return max(t for t, f in zip(self.temperatures_c, self.fractions, strict=True) if f == 0)

    def fraction_at(self, temperature_c: float) -> float:
        """Fraction of the final shrink at ``temperature_c`` (clamped to the table's range)."""
        return _interp(temperature_c, self.temperatures_c, self.fractions)

    def side_fraction_at(self, temperature_c: float) -> float:
        """Fraction of the final side A/B difference at ``temperature_c``."""
        return _interp(temperature_c, self.temperatures_c, self.side_fractions)

    def ramp(self, steps: int) -> list[float]:
        """Temperatures (degrees C) of ``steps`` quasi-static heating steps: evenly spaced from
        the onset of the shrink (excluded) to the folding temperature (included)."""
        if steps < 1:
            raise ShrinkfoldError(f"heating ramp: needs at least one step, got {steps}")
        lo, hi = self.onset_c, self.folding_c
        return [lo + (hi - lo) * k / steps for k in range(1, steps + 1)]


def _interp(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    if x <= xs[0]:
        return ys[0]
    for k in range(1, len(xs)):
        if x <= xs[k]:
            return ys[k - 1] + (ys[k] - ys[k - 1]) * (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return ys[-1]


def linear_profile(folding_c: float, source: str) -> ShrinkProfile:
    """Room temperature to ``folding_c`` in a straight line (no ``[shrink_profile]`` table)."""
    return ShrinkProfile(
        temperatures_c=(ROOM_TEMPERATURE_C, folding_c),
        fractions=(0.0, 1.0),
        side_fractions=(0.0, 1.0),
        source=f"{source}: linear (no [{TABLE}] table)",
    )


def parse_shrink_profile(
    text: str, source: str, folding_c: float | None = None
) -> ShrinkProfile | None:
    """The ``[shrink_profile]`` table of calibration TOML ``text``; None when it has none.

    Args:
        text: the calibration file's text.
        source: the file's name for messages (``calibration 'default'``, a path).
        folding_c: the calibration's folding temperature (degrees C); the last row must be at it.

    Raises:
        ShrinkfoldError: one line naming ``source``, the table and the field.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ShrinkfoldError(f"{source}: malformed TOML: {exc}") from None
    if TABLE not in doc:
        return None
    where = f"{source}: [{TABLE}]"
    table = doc[TABLE]
    if not isinstance(table, dict):
        raise ShrinkfoldError(f"{where}: must be a table with temperature_c and fraction arrays")
    unknown = sorted(set(table) - {"temperature_c", "fraction", "side_fraction"})
    if unknown:
        raise ShrinkfoldError(
            f"{where}: unknown field '{unknown[0]}' (allowed: temperature_c, fraction, "
            f"side_fraction)"
        )
    temps = _column(table, "temperature_c", where)
    fracs = _column(table, "fraction", where)
    sides = _column(table, "side_fraction", where) if "side_fraction" in table else fracs
    if len(temps) < 2:
        raise ShrinkfoldError(
            f"{where}: 'temperature_c' needs at least two rows (room and folding temperature)"
        )
    for name, col in (("fraction", fracs), ("side_fraction", sides)):
        if len(col) != len(temps):
            raise ShrinkfoldError(
                f"{where}: '{name}' has {len(col)} values, 'temperature_c' has {len(temps)}"
            )
    for k in range(1, len(temps)):
        if temps[k] <= temps[k - 1]:
            raise ShrinkfoldError(
                f"{where}: 'temperature_c' must rise: {temps[k]:g} C after {temps[k - 1]:g} C"
            )
        if fracs[k] < fracs[k - 1]:
            raise ShrinkfoldError(
                f"{where}: 'fraction' must not fall: {fracs[k]:g} at {temps[k]:g} C after "
                f"{fracs[k - 1]:g} at {temps[k - 1]:g} C"
            )
    for name, col in (("fraction", fracs), ("side_fraction", sides)):
        if col[0] != 0.0 or col[-1] != 1.0:
            raise ShrinkfoldError(
                f"{where}: '{name}' must be 0 at room temperature (first row) and 1 at the "
                f"folding temperature (last row), got {col[0]:g} and {col[-1]:g}"
            )
    if any(not 0.0 <= f <= 1.0 for f in fracs):
        raise ShrinkfoldError(f"{where}: 'fraction' values must lie in [0, 1]")
    if any(s < 0.0 for s in sides):
        raise ShrinkfoldError(f"{where}: 'side_fraction' values must be >= 0")
    if folding_c is not None and math.isfinite(folding_c) and temps[-1] != folding_c:
        raise ShrinkfoldError(
            f"{where}: 'temperature_c' must end at the folding temperature "
            f"(temperature_c = {folding_c:g}), got {temps[-1]:g}"
        )
    return ShrinkProfile(tuple(temps), tuple(fracs), tuple(sides), source=f"{source} [{TABLE}]")


def _column(table: dict[str, Any], key: str, where: str) -> list[float]:
    if key not in table:
        raise ShrinkfoldError(f"{where}: field '{key}' is missing")
    values = table[key]
    if not isinstance(values, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values
    ):
        raise ShrinkfoldError(f"{where}: '{key}' must be an array of finite numbers")
    return [float(v) for v in values]


def shrink_profile(calibration: Calibration, source: str | None = None) -> ShrinkProfile:
    """The heating profile of ``calibration`` (its ``[shrink_profile]``, else a linear ramp).

    Raises:
        ShrinkfoldError: a malformed table (naming ``source``, default ``calibration 'NAME'``).
    """
    source = source or f"calibration '{calibration.name}'"
    folding = calibration.temperature_c
    profile = parse_shrink_profile(calibration.text, source, folding)
    if profile is not None:
        return profile
    return linear_profile(folding if math.isfinite(folding) else FOLDING_TEMPERATURE_C, source)


__all__ = [
    "FOLDING_TEMPERATURE_C",
    "ROOM_TEMPERATURE_C",
    "ShrinkProfile",
    "linear_profile",
    "parse_shrink_profile",
    "shrink_profile",
]

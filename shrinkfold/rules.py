"""Fixed rules of the method (CONTRACT and the paper), in one place.

Tolerances that are decisions of this code base, not of the paper, also live here.
"""

from __future__ import annotations

from typing import Final

#: A patch whose caliper phi (depth incl. thickness / chord) is below this is flat (paper Sec. 3.4,
#: the uncoated dual-axis coupon's reading; CONTRACT).
FLAT_PHI: Final = 0.044

#: Smallest printable feature of the MIP-SL process, mm (paper Sec. 3.4). Applies to bar widths,
#: cross widths and gaps between resin features.
MIN_FEATURE_MM: Final = 0.5

#: The inward/outward offset used to test the 0.5 mm rule geometrically: just under half of it, so a
#: feature of exactly 0.5 mm passes (mm).
FEATURE_PROBE_MM: Final = 0.5 * MIN_FEATURE_MM - 1e-4

#: Default clearance between neighbouring crosses: arm length is L minus this (CONTRACT), mm.
CROSS_CLEARANCE_MM: Final = 1.0

#: The same clearance for the discrete pattern families (docs/patterns.md): dashes stay within a
#: centred L - this along their bar, an island array within a centred (L - this) square.
PATTERN_CLEARANCE_MM: Final = CROSS_CLEARANCE_MM

#: Relative tolerance for CAD body volume against layout area x thickness (issue 2).
VOLUME_RTOL: Final = 1e-3

#: Patch centres must lie on the CONTRACT grid within this (mm).
GRID_TOL_MM: Final = 1e-6

#: Areas below this count as empty (mm^2).
AREA_EPS_MM2: Final = 1e-6

#: A patch the outline clips is still measured (metrics.json's ``patches``) when film covers at
#: least this share of its square: the caliper reads what film there is, and a cylinder whose
#: every patch loses a sliver to its outline would otherwise list none.
MEASURED_FILM_SHARE: Final = 0.9

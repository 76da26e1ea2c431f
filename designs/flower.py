"""The paper's double-sided flower (Fig. 2): a centre cap folding up, four petals curling down.

    top view (cut film, 10 mm patches)          side view through a petal:
            +-------+
            | = = = |  petal: one-axis "down"        petal          cap          petal
            | = = = |  (bars on top)                  \\    .-----------.    /
    +-------+-------+-------+                          \\ /   (up)        \\ /
    | = = = | \\ + / | = = = |  centre: dual-axis        |  cap radius      |  petals roll down
    | = = = | - + - | = = = |  "up" (cross on the      |  rho             |  to radius r_petal
    +-------+-------+-------+  bottom)
            | = = = |
            | = = = |          resin on both sides: resin_top.stl (petals)
            +-------+          and resin_bottom.stl (the centre cross)

The target is made from the cut film itself: a plus of a centre square and four petals, scaled
by the shrink R, folded onto a sphere of radius rho in the centre (azimuthal equidistant map, an
up-facing cup) and rolled, from the centre's rim onward, down about circles of radius r_petal
(each petal starts tangent to the cap, so the surface is smooth).

Defaults: rho = 20 mm gives the centre patch a dual-axis caliper phi of about 0.12 (crosses
about 2 mm wide, inside the printable 0.077-0.192 at 10 mm patches); r_petal = 6 mm gives each
petal a one-axis phi of about 0.26 (printable 0.226-0.313). The petals inherit the cap's gentle
bend along their axis, so they are slightly saddle-shaped and may carry ``saddle`` warnings.
The centre square and the petals are 9.4 mm wide and the petals reach 14.8 mm from the centre
(their domain narrows so that the folded petal keeps its width, see ``_outline``); the flattened
cut film reaches about 14.9 mm. The grid starts at the bounding box's corner, so its lines fall
near -4.9 and 5.1 mm, 0.25-0.45 mm clear of the petals' edges (about +-4.65 mm): the empty
corner patches hold no sliver of film, and a petal's bars (a third of a patch apart) stay inside
it. A petal curls through about 95 degrees; the cap's rim rises 13 degrees.
"""

from __future__ import annotations

import math

import numpy as np

from shrinkfold import Design, FilmSettings, load_calibration
from shrinkfold.surface.analytic import HeightField
from shrinkfold.surface.mesh import TriSurface


def _outline(s: float, length: float, rho: float, r_petal: float) -> np.ndarray:
    """The plus-shaped domain (target-size flat coordinates), counter-clockwise: a centre
    square of half-width ``s`` and four petals ``length`` long. A petal rolled down from the cap
    lies up to delta = r_petal (1 - cos(d / r_petal)) below it, where the cap's rim lines are
    (rho + delta) / rho longer; the petal's domain narrows by that factor so that its folded
    (and flattened) width stays 2 s."""
    d = np.linspace(0.0, length, 24)
    half = s / (1.0 + r_petal * (1.0 - np.cos(d / r_petal)) / rho)
    quarter = np.concatenate(
        [np.c_[s + d, -half], np.c_[s + d[::-1], half[::-1]]]
    )  # +x petal, lower edge out, upper edge back
    rings = []
    for k in range(4):
        c, sn = math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)
        rings.append(quarter @ np.array([[c, sn], [-sn, c]]))
    return np.asarray(np.concatenate(rings), dtype=np.float64)


def _fold(
    u: np.ndarray, v: np.ndarray, s: float, rho: float, r_petal: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat (u, v) at target size -> the folded flower: the cap for |u|, |v| <= s, and for the
    +x petal (u > s) the cap's rim point, its outward tangent and normal, rolled down."""

    def cap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = np.hypot(a, b)
        g = np.where(r > 1e-12, rho * np.sin(r / rho) / np.maximum(r, 1e-12), 1.0)
        return np.c_[a * g, b * g, rho * (1.0 - np.cos(r / rho))]

    out = cap(u, v)
    petal = u > s
    if petal.any():
        b = v[petal]
        d = u[petal] - s
        rim = cap(np.full_like(b, s), b)
        eps = 1e-4
        tangent = (cap(np.full_like(b, s + eps), b) - cap(np.full_like(b, s - eps), b)) / (2 * eps)
        along = cap(np.full_like(b, s), b + eps) - cap(np.full_like(b, s), b - eps)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        normal = np.cross(tangent, along)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)  # the cup's +z side
        roll = d / r_petal
        out[petal] = (
            rim
            + tangent * (r_petal * np.sin(roll))[:, None]
            - normal * (r_petal * (1.0 - np.cos(roll)))[:, None]
        )
    return out[:, 0], out[:, 1], out[:, 2]


def build(
    cap_radius_mm: float = 20.0,
    petal_radius_mm: float = 6.0,
    width_mm: float = 9.4,
    reach_mm: float = 14.8,
    patch_size_mm: float = 10.0,
    spacing_mm: float = 0.5,
) -> Design:
    """The flower.

    Args:
        cap_radius_mm: sphere radius rho of the centre cap (target, mm; centre of curvature up).
        petal_radius_mm: radius the petals roll down to (target, mm).
        width_mm: width of the centre square and of each petal on the cut film (mm).
        reach_mm: distance from the centre to a petal's tip on the cut film (mm).
        patch_size_mm: patch edge L on the cut film (mm).
        spacing_mm: triangulation spacing of the target (mm).
    """
    if not 0 < width_mm / 2 < reach_mm or cap_radius_mm <= 0 or petal_radius_mm <= 0:
        raise ValueError("need radii > 0 and 0 < width_mm / 2 < reach_mm")
    R = load_calibration().shrink_ratio
    s = R * width_mm / 2
    flat = HeightField(
        lambda x, y: np.zeros_like(x),
        _outline(s, R * reach_mm - s, cap_radius_mm, petal_radius_mm),
        spacing_mm,
    ).triangulate("flower")
    u, v = flat.vertices[:, 0], flat.vertices[:, 1]
    # each point in the frame of its quarter (petal +x, +y, -x, -y), folded, and turned back
    quarter = np.rint(np.arctan2(v, u) / (math.pi / 2)).astype(np.int64) % 4
    xyz = np.zeros_like(flat.vertices)
    for k in range(4):
        mine = quarter == k
        c, sn = round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))
        lu, lv = c * u[mine] + sn * v[mine], -sn * u[mine] + c * v[mine]  # turn by -k 90 deg
        x, y, z = _fold(lu, lv, s, cap_radius_mm, petal_radius_mm)
        xyz[mine] = np.c_[c * x - sn * y, sn * x + c * y, z]
    return Design(
        name="flower",
        patch_size_mm=patch_size_mm,
        film=FilmSettings(),
        target=TriSurface(xyz, flat.faces, "flower"),
        notes=f"double-sided flower: cap rho {cap_radius_mm:g} mm up, petals r "
        f"{petal_radius_mm:g} mm down, {width_mm:g} mm wide, reach {reach_mm:g} mm",
    )

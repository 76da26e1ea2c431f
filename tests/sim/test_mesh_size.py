"""The mesh-size estimate the memory check runs before building (sim/mesh.py estimate_size)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from shrinkfold.sim.mesh import build_mesh, estimate_size

from shrinkfold.codes import Codes, Patch, Pattern, Piece
from shrinkfold.layout import layout_from_codes


def grid(n: int, width: float, side: str, kind: str, outline_angle: float | None) -> Codes:
    patches = []
    for r in range(n):
        for c in range(n):
            axis = 0.0 if (r + c) % 2 == 0 else 90.0
            ptype = "dual_axis" if kind == "cross" else "one_axis"
            pattern = Pattern(kind, side, width)  # type: ignore[arg-type]
            centre = ((c + 0.5) * 10.0, (r + 0.5) * 10.0)
            patches.append(Patch(r, c, centre, ptype, axis, 0.2, "up", pattern=pattern))  # type: ignore[arg-type]
    outline = None
    if outline_angle is not None:  # a disc inscribed in the grid, or a turned square
        mid, radius = 5.0 * n, 5.0 * n - 0.5
        k = 64 if outline_angle == 0.0 else 4
        turn = math.radians(outline_angle)
        ring = tuple(
            (
                mid + radius * math.cos(turn + 2 * math.pi * i / k),
                mid + radius * math.sin(turn + 2 * math.pi * i / k),
            )
            for i in range(k)
        )
        outline = (Piece(ring),)
    return Codes(10.0, tuple(patches), outline=outline)


@settings(max_examples=12, deadline=None)
@given(
    n=st.integers(1, 3),
    width=st.sampled_from([0.5, 1.0, 2.5]),
    side=st.sampled_from(["bottom", "top"]),
    kind=st.sampled_from(["bars", "cross"]),
    outline_angle=st.sampled_from([None, 0.0, 20.0, 45.0]),
    h=st.sampled_from([0.5, 0.4, 0.25]),
    coverage=st.sampled_from(["area", "centre"]),
)
def test_estimate_is_an_upper_bound(
    n: int, width: float, side: str, kind: str, outline_angle: float | None, h: float,
    coverage: str,
) -> None:  # fmt: skip
    layout = layout_from_codes(grid(n, width, side, kind, outline_angle))
    mesh = build_mesh(layout, h, coverage=coverage)  # type: ignore[arg-type]
    vertices, elements = estimate_size(layout, h, 2)
    assert elements >= mesh.n_elements
    assert vertices >= mesh.n_vertices


def test_estimate_is_close_on_a_film_with_one_sided_bars() -> None:
    # the benchmark kind of film: the old bounding-box estimate counted resin on both sides
    # of every column (1.7x here); the area bound stays within 20 %
    layout = layout_from_codes(grid(3, 1.0, "bottom", "bars", None))
    mesh = build_mesh(layout, 0.5)
    _, elements = estimate_size(layout, 0.5, 2)
    assert mesh.n_elements <= elements <= 1.2 * mesh.n_elements

"""Simple rings: a ring of points in convex position is simple exactly when its order is the
circle's (turned or reversed); every other order crosses itself."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shrinkfold.codes import parse_codes
from shrinkfold.errors import ShrinkfoldError
from shrinkfold.rings import ring_crossing
from tests.conftest import codes_doc


def _circle(n: int, radius: float = 7.0) -> list[tuple[float, float]]:
    return [
        (radius * math.cos(2 * math.pi * k / n), radius * math.sin(2 * math.pi * k / n))
        for k in range(n)
    ]


def _is_circular(order: list[int]) -> bool:
    n = len(order)
    turns = {tuple((order[0] + d * k) % n for k in range(n)) for d in (1, -1)}
    return tuple(order) in turns


@given(st.integers(4, 12).flatmap(lambda n: st.permutations(list(range(n)))))
def test_points_in_convex_position_cross_unless_in_circle_order(order: list[int]) -> None:
    points = _circle(len(order))
    ring = [points[k] for k in order]
    assert (ring_crossing(ring) is None) == _is_circular(order)


def _crossings_by_every_pair(ring: list[tuple[float, float]]) -> set[tuple[int, int]]:
    """Every proper crossing, by testing all edge pairs (the reference for the sweep)."""

    def turn(p: tuple[float, float], q: tuple[float, float], r: tuple[float, float]) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    n, out = len(ring), set()
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            a, b, c, d = ring[i], ring[(i + 1) % n], ring[j], ring[(j + 1) % n]
            if turn(a, b, c) * turn(a, b, d) < 0 and turn(c, d, a) * turn(c, d, b) < 0:
                out.add((i, j))
    return out


@given(st.lists(st.tuples(st.integers(-20, 20), st.integers(-20, 20)), min_size=4, max_size=30))
def test_the_sweep_finds_the_first_crossing_of_every_pair(points: list[tuple[int, int]]) -> None:
    ring = [(float(x), float(y)) for x, y in points]
    every = _crossings_by_every_pair(ring)
    assert ring_crossing(ring) == (min(every) if every else None)


def test_a_crossing_is_found_on_a_long_ring_and_a_disk_is_simple() -> None:
    disk = _circle(3000, 20.0)
    assert ring_crossing(disk) is None
    disk[1000], disk[2000] = disk[2000], disk[1000]
    assert ring_crossing(disk) is not None


def test_touching_and_repeated_points_are_not_crossings() -> None:
    # an L shape with a repeated corner, and a square with a point on an edge
    assert ring_crossing([(0, 0), (2, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]) is None
    assert ring_crossing([(0, 0), (1, 0), (2, 0), (2, 2), (0, 2)]) is None


def test_a_bowtie_outline_is_one_line_naming_the_piece_and_edges() -> None:
    doc = codes_doc(outline=[{"outer": [[0, 0], [20, 0], [0, 10], [20, 10]]}])
    with pytest.raises(ShrinkfoldError) as caught:
        parse_codes(doc, "bow.json")
    assert str(caught.value) == (
        "bow.json: outline piece 0 outer: the ring crosses itself: its edge from point 1 to 2 "
        "crosses the one from point 3 to 0"
    )

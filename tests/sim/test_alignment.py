"""How the alignment's closest points follow a move (sim/metrics.py), the basis of the
realignment in the inverse design's distance rates."""

from __future__ import annotations

import numpy as np
import pytest
from shrinkfold.sim.metrics import _closest_point_stiffness

# two triangles of the unit square in z = 0, and a sliver of no area along x beside them
V = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [3, 0, 0], [4, 0, 0], [5, 0, 0]], dtype=float
)
F = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]], dtype=np.int64)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((0.6, 0.3, 0.5), np.diag([0.0, 0.0, 1.0])),  # over a face: slides in its plane
        ((0.5, -0.4, 0.3), np.diag([0.0, 1.0, 1.0])),  # beyond the edge y = 0: along it
        ((-0.3, -0.2, 0.4), np.eye(3)),  # beyond a corner: held
        ((4.2, 0.3, 0.2), np.diag([0.0, 1.0, 1.0])),  # the sliver: along its segment
        ((5.3, 0.2, 0.1), np.eye(3)),  # beyond the sliver's end: held
    ],
)
def test_closest_points_slide_on_faces_and_edges(
    point: tuple[float, ...], expected: np.ndarray
) -> None:
    closest, M = _closest_point_stiffness(V, F, np.array([point]))
    assert M[0] == pytest.approx(expected, abs=1e-9)
    # M is I - dc/dp: a small move changes the closest point by (I - M) dp
    step = np.array([1e-4, 2e-4, -1e-4])
    moved, _ = _closest_point_stiffness(V, F, np.array([point]) + step)
    assert moved[0] - closest[0] == pytest.approx((np.eye(3) - M[0]) @ step, abs=1e-10)

"""Whether a polygon ring crosses itself: outlines read from codes files must be simple rings."""

from __future__ import annotations

from collections.abc import Sequence

#: Rows of the edge-pair test taken at once (its (rows, n) temporaries stay near 50 MB).
_PAIR_BLOCK = 1_000_000


def ring_crossing(ring: Sequence[tuple[float, float]]) -> tuple[int, int] | None:
    """The first pair of edges (i, j), i < j, that cross each other, or None for a simple ring.

    Edge k runs from point k to point k + 1 (the last back to the first); edges that share a
    point are not compared. A crossing is a proper one: each edge has the other's ends strictly
    on opposite sides, beyond 1e-12 of the ring's size (touching or collinear edges pass).
    """
    import numpy as np

    a = np.asarray(ring, dtype=np.float64)
    n = len(a)
    if n < 4:
        return None
    b = np.roll(a, -1, axis=0)
    tol = 1e-12 * float(np.ptp(a, axis=0).max() or 1.0) ** 2

    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Sign of the turn p -> q -> r, 0 within the tolerance; broadcasts."""
        cross = (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )
        return np.where(np.abs(cross) <= tol, 0, np.sign(cross))

    rows = max(1, _PAIR_BLOCK // n)
    j = np.arange(n)
    for start in range(0, n, rows):
        i = np.arange(start, min(n, start + rows))[:, None]
        ai, bi = a[i], b[i]  # (k, 1, 2)
        s1 = side(ai, bi, a[None, :]) * side(ai, bi, b[None, :])
        s2 = side(a[None, :], b[None, :], ai) * side(a[None, :], b[None, :], bi)
        apart = (j[None, :] > i + 1) & ~((i == 0) & (j[None, :] == n - 1))
        hit = np.argwhere((s1 < 0) & (s2 < 0) & apart)
        if len(hit):
            return int(hit[0, 0] + start), int(hit[0, 1])
    return None
